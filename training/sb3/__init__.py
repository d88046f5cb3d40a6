"""The stable-baselines3 classes of training: callbacks and VecEnv adapters.

Each module here imports stable-baselines3 at its top and defines its classes at module level,
so they can be subclassed, pickled and read like any other class. Importing this package needs
no SB3; the rest of training imports these modules only where a run needs them, so
``import training`` works without the ``train`` extra.

- training/sb3/callbacks.py: TrainingRecorder (the run's record, checkpoints, best model)
- training/sb3/curriculum.py: CurriculumCallback (reward weights moving during training)
- training/sb3/vec_envs.py: CollusionVecEnv (colluding attackers, one shared policy) and
  GymnasiumVecEnv (a Gymnasium vector env behind SB3's VecEnv API)
"""
