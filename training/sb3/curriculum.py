"""CurriculumCallback: the SB3 callback that moves the reward weights during training.

training/curriculum.py holds the schedule (Curriculum) and builds this callback
(``curriculum_callback``); this module needs stable-baselines3.
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from training.curriculum import Curriculum, weights_dict


class CurriculumCallback(BaseCallback):
    """Sets the envs' reward weights at every rollout start; logs them to TensorBoard.

    The weights follow ``curriculum`` over ``total_timesteps`` (the run's, counted from
    timestep 0, so a resumed run continues the schedule). With ``record`` (the run's
    training.json dict) every change is appended to ``record["curriculum_steps"]``."""

    def __init__(
        self, curriculum: Curriculum, total_timesteps: int, record: dict | None = None
    ) -> None:
        super().__init__(verbose=0)
        self.curriculum = curriculum
        self.total_timesteps = total_timesteps
        self.record = record
        self.current: dict[str, float] | None = None

    def apply(self) -> dict[str, float]:
        """Send the weights of the current timestep to the envs if they changed; return them."""
        progress = self.num_timesteps / max(self.total_timesteps, 1)
        weights = weights_dict(self.curriculum.weights(progress))
        # 4 decimals: SAC starts a rollout every step; the envs hear only of real changes
        weights = {k: round(v, 4) for k, v in weights.items()}
        if weights != self.current:
            self.training_env.env_method("set_reward_weights", weights)
            self.current = weights
            if self.record is not None:
                self.record.setdefault("curriculum_steps", []).append(
                    {"timesteps": int(self.num_timesteps), **weights}
                )
        for ramp in self.curriculum.ramps:
            self.logger.record(f"curriculum/{ramp.field}", weights[ramp.field])
        return weights

    def _on_training_start(self) -> None:
        self.apply()

    def _on_rollout_start(self) -> None:
        self.apply()

    def _on_step(self) -> bool:
        return True
