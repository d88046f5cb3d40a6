"""Train learned attackers with stable-baselines3: one attacker, or several colluding ones.

``train_attacker`` writes into one folder (names in training/files.py): ``model.zip`` (the
final model), ``best_model.zip`` with ``best_model.json`` (the best periodic deterministic
evaluation), ``config.json`` (the run's configuration, beside the models), ``checkpoints/``
(periodic models), ``training.json`` (configuration, episode-reward curve, evaluations;
rewritten at every checkpoint), ``reward.png`` (the learning curve) and ``tensorboard/`` (SB3's
scalars plus env steps/s, caught fraction and damage). Every file is written atomically.

A run is a TrainSpec (training/spec.py: every choice, validated); ``train_attacker(spec)`` runs
it, ``train_attacker(defense=..., ...)`` builds the spec from keywords first. The environments
are in training/envs.py, the callbacks in training/callbacks.py and training/curriculum.py (their
SB3 classes in training/sb3/), evaluation against the honest policy in training/evaluation.py.
"""

from __future__ import annotations

import functools
import math
import platform
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium

from agents.learned import (
    RECURRENT_ALGORITHMS,
    SB3_CONTRIB_ALGORITHMS,
    LearnedPolicy,
    sb3_class,
)
from conclave_env.errors import ConfigError
from training.callbacks import recorder
from training.curriculum import curriculum_callback
from training.envs import (
    ENV_ID,
    AttackStats,
    collusion_vec_env,
    game_kwargs,
    gymnasium_vec_env,
    make_attacker_env,
    make_colluding_game,
)
from training.evaluation import (
    evaluate_attacker,
    format_evaluation,
    honest_policy,
    play,
    run_evaluation,
)
from training.files import (
    BEST_MODEL_FILE,
    CHECKPOINT_DIR,
    CONFIG_JSON,
    MODEL_FILE,
    REWARD_PLOT,
    TENSORBOARD_DIR,
    TRAINING_JSON,
    plot_rewards,
    save_model_atomic,
    write_json_atomic,
)
from training.spec import DEFAULT_TIMESTEPS, VEC_KINDS, TrainSpec
from training.threads import torch_threads_set

INITIAL_LOG_STD = -1.5
EVAL_SEED_OFFSET = 10_000_000  # periodic evaluations: fixed episodes, apart from training's

__all__ = [
    "BEST_MODEL_FILE",
    "CHECKPOINT_DIR",
    "CONFIG_JSON",
    "MODEL_FILE",
    "REWARD_PLOT",
    "TENSORBOARD_DIR",
    "TRAINING_JSON",
    "DEFAULT_TIMESTEPS",
    "VEC_KINDS",
    "TrainSpec",
    "default_algo_kwargs",
    "evaluate_attacker",
    "format_evaluation",
    "honest_policy",
    "make_attacker_env",
    "play",
    "train_attacker",
    "write_json_atomic",
]


#: SAC's entropy coefficient: automatic, from 0.01 (SB3's "auto" starts at 1)
SAC_ENT_COEF = "auto_0.01"
#: RecurrentPPO's minibatch in rounds (sb3-contrib's default), and its LSTM's hidden units
RECURRENT_BATCH = 128
RECURRENT_LSTM_HIDDEN = 64


def default_algo_kwargs(
    algorithm: str, timesteps: int, n_envs: int, given: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The algorithm's keyword arguments: ``given`` over this environment's defaults.

    PPO, RecurrentPPO and A2C start with ``log_std_init`` INITIAL_LOG_STD, SAC with gSDE and
    an automatic entropy coefficient from 0.01 (``SAC_ENT_COEF``; see below).
    PPO collects rollouts of ``n_steps`` per environment and never stops inside one, so its
    default (2048) would overshoot a short run many times over: here ``n_steps`` is 512 rounds,
    and at most ``timesteps / n_envs``; the minibatch the largest factor of a rollout up to 64.
    RecurrentPPO (sb3-contrib, policy ``MlpLstmPolicy``) rolls out as PPO does (its own default
    of 128 rounds would cut a 100-round episode into two rollouts more often than not); its
    minibatches are runs of consecutive rounds cut into sequences at episode starts, so they
    are longer: up to RECURRENT_BATCH rounds (sb3-contrib's default); its LSTMs, one for the
    actor and one for the critic as in sb3-contrib, have RECURRENT_LSTM_HIDDEN units: on the
    187-number observation that is 147k parameters against PPO's 33k, where sb3-contrib's 256
    units would give 953k.
    ``n_envs`` counts VecEnv slots (games x attackers for colluding attackers).
    """
    kwargs = dict(given or {})
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    if algorithm in ("PPO", "RecurrentPPO", "A2C"):
        # a narrow initial spread: with the action gate (conclave_env/env/actions.py) a fresh
        # policy is honest in about 86 % of rounds and perturbs one component at a time
        policy_kwargs.setdefault("log_std_init", INITIAL_LOG_STD)
        kwargs["policy_kwargs"] = policy_kwargs
    if algorithm == "SAC":
        # state-dependent exploration starts narrow (SB3's log_std_init -3 with gSDE), so the
        # fresh policy stays inside the dead zone; SAC's plain Gaussian starts at std 1
        kwargs.setdefault("use_sde", True)
        # SB3's automatic entropy coefficient starts at 1, which drives the spread wide within
        # a few hundred rounds whatever the start; starting it at 0.01 (still tuned
        # automatically) learned more against both none and conclave (docs/training.md)
        kwargs.setdefault("ent_coef", SAC_ENT_COEF)
    if algorithm in ("PPO", "RecurrentPPO"):
        per_env = max(2, math.ceil(timesteps / n_envs))
        kwargs.setdefault("n_steps", min(512, per_env))
        rollout = int(kwargs["n_steps"]) * n_envs
    if algorithm == "PPO":
        factors = [d for d in range(2, min(64, rollout) + 1) if rollout % d == 0]
        kwargs.setdefault("batch_size", factors[-1] if factors else rollout)
    if algorithm == "RecurrentPPO":
        kwargs.setdefault("batch_size", min(RECURRENT_BATCH, rollout))
        policy_kwargs.setdefault("lstm_hidden_size", RECURRENT_LSTM_HIDDEN)
    return kwargs


def train_attacker(spec: TrainSpec | None = None, /, **options: Any) -> Path:
    """Train a learned attacker as ``spec`` says; returns the path of ``out/model.zip``.

    ``spec`` is a TrainSpec (training/spec.py: every field, its default and its check); without
    one, the keywords build it (``train_attacker(defense="conclave", attacker="cav_1",
    timesteps=20_000)``; keywords that are not TrainSpec fields go to the env, e.g. ``faults``,
    ``reward_weights``, ``warmup_rounds`` or ScenarioConfig fields such as ``preset``). Bad
    input raises ConfigError naming the field, before anything is built or written.
    """
    spec = _the_spec(spec, options)
    algo_kwargs = default_algo_kwargs(spec.algorithm, spec.timesteps, spec.slots, spec.algo_kwargs)
    sb3 = _import_sb3()
    sb3_class(spec.algorithm)  # its package (sb3-contrib for RecurrentPPO) is installed
    with torch_threads_set(spec.torch_threads):  # this process's torch threads, restored after
        vec_env = _build_vec_env(
            spec.defense,
            spec.attackers,
            spec.bank,
            spec.max_rounds,
            spec.env_kwargs,
            spec.n_envs,
            spec.vec,
            spec.seed,
        )
        try:
            _announce(spec)
            return _train(spec, sb3, vec_env, algo_kwargs)
        finally:
            vec_env.close()


def _the_spec(spec: TrainSpec | None, options: Mapping[str, Any]) -> TrainSpec:
    """``spec``, or the spec the keywords describe; ConfigError for anything else or both."""
    if spec is None:
        return TrainSpec.create(**options)
    if not isinstance(spec, TrainSpec):
        raise ConfigError("spec", f"must be a TrainSpec (or give keywords), got {spec!r}")
    if options:
        raise ConfigError("spec", f"a TrainSpec or keywords, not both (got {sorted(options)})")
    return spec


def _import_sb3():
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError(
            "algorithm", "training needs stable-baselines3: pip install 'conclave-env[train]'"
        ) from None
    return stable_baselines3


def _build_vec_env(defense, attackers, bank, max_rounds, env_kwargs, n_envs, vec, seed):
    """The run's SB3 VecEnv: ``n_envs`` Attacker-v1 games (``vec``: dummy, subproc or batched),
    or for colluding attackers ``n_envs`` games in a CollusionVecEnv; seeded ``seed + i``."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    bank = None if bank is None else str(bank)
    if len(attackers) == 1:
        factory = functools.partial(
            make_attacker_env, defense, attackers[0], bank, max_rounds, dict(env_kwargs)
        )
        factory().close()  # the real env validates the rest (bank length, faults) here
        if vec == "batched":
            return _batched_vec_env(
                defense, attackers[0], bank, max_rounds, env_kwargs, n_envs, seed
            )
        return make_vec_env(
            factory,
            n_envs=n_envs,
            seed=seed,
            vec_env_cls=SubprocVecEnv if vec == "subproc" else DummyVecEnv,
        )
    factory = functools.partial(
        make_colluding_game, defense, attackers, bank, max_rounds, dict(env_kwargs)
    )
    vec_env = VecMonitor(collusion_vec_env([factory] * n_envs))
    vec_env.seed(seed)
    return vec_env


def _batched_vec_env(defense, attacker, bank, max_rounds, env_kwargs, n_envs, seed):
    """``n_envs`` games in one AttackerVectorEnv (one shared scene bank) behind SB3's VecEnv
    API: each game wrapped as ``make_vec_env`` wraps ``make_attacker_env``'s (AttackStats,
    then Monitor), so training plays what ``vec="dummy"`` plays."""
    from stable_baselines3.common.monitor import Monitor

    from conclave_env.env.vector import AttackerVectorEnv

    vector = AttackerVectorEnv(
        n_envs,
        attacker=attacker,
        autoreset_mode="SameStep",
        wrappers=(AttackStats, Monitor),
        defense=defense,
        max_rounds=max_rounds,
        **game_kwargs(bank, env_kwargs),
    )
    for i, env in enumerate(vector.envs):  # as make_vec_env seeds each env's action space
        env.action_space.seed(seed + i)
    vec_env = gymnasium_vec_env(vector)
    vec_env.seed(seed)
    return vec_env


def _announce(spec: TrainSpec) -> None:
    """With progress on, one line on what runs where."""
    if spec.progress:
        how = "colluding games in this process" if spec.colluding else spec.vec
        print(
            f"{spec.algorithm}: {spec.n_envs} env(s) ({how}); torch: {spec.torch_threads} "
            "thread(s) in this process",
            flush=True,
        )


def _train(spec: TrainSpec, sb3, vec_env, algo_kwargs: dict[str, Any]) -> Path:
    """Build (or load) the model, learn with the run's callbacks, save the model and the plot."""
    tb = _tensorboard_dir(spec)
    previous = _previous_run(spec.out) if spec.resume else None
    model = _model(spec, vec_env, algo_kwargs, tb, resumed=previous is not None)
    spec.out.mkdir(parents=True, exist_ok=True)
    record = _new_record(
        spec, algo_kwargs, tb is not None, _versions(sb3, spec.algorithm), previous
    )
    callback = recorder(
        spec.out, record, spec.checkpoint_period, spec.progress, _evaluator(spec), spec.eval_period
    )
    model.learn(
        total_timesteps=spec.timesteps,
        callback=_with_curriculum(spec, record, callback),
        progress_bar=False,
        tb_log_name="run",
        reset_num_timesteps=previous is None,
    )
    path = save_model_atomic(model, spec.out / MODEL_FILE)
    record["model"] = MODEL_FILE
    callback.write(status="done")
    _plot(spec, record)
    return path


def _tensorboard_dir(spec: TrainSpec) -> str | None:
    """Where SB3 writes TensorBoard logs, or None (not asked for, or not installed)."""
    if spec.tensorboard and _tensorboard_available():
        return str(spec.out / TENSORBOARD_DIR)
    return None


def _tensorboard_available() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def _previous_run(out: Path) -> dict | None:
    """The saved run in ``out`` to resume (training.json beside model.zip), or None."""
    import json

    if not (out / MODEL_FILE).is_file():
        return None
    try:
        return json.loads((out / TRAINING_JSON).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError("resume", f"{out / TRAINING_JSON}: cannot read ({exc})") from None


def _model(spec: TrainSpec, vec_env, algo_kwargs: dict, tb: str | None, resumed: bool):
    """A new seeded model on ``vec_env``, or the saved one in ``out`` when resuming."""
    algorithm = sb3_class(spec.algorithm)
    policy = "MlpLstmPolicy" if spec.algorithm in RECURRENT_ALGORITHMS else "MlpPolicy"
    try:
        if resumed:
            return algorithm.load(
                spec.out / MODEL_FILE, env=vec_env, device="cpu", tensorboard_log=tb
            )
        return algorithm(
            policy,
            vec_env,
            seed=spec.seed,
            device="cpu",
            verbose=0,
            tensorboard_log=tb,
            **algo_kwargs,
        )
    except TypeError as exc:
        raise ConfigError("algo_kwargs", f"not accepted by {spec.algorithm}: {exc}") from None


def _new_record(
    spec: TrainSpec,
    algo_kwargs: dict[str, Any],
    tensorboard: bool,
    versions: dict[str, str],
    previous: dict | None,
) -> dict[str, Any]:
    """The run's training.json: its configuration, and a resumed run's curve so far."""
    record: dict[str, Any] = {
        "config": _config(spec, algo_kwargs, tensorboard, versions),
        "status": "running",
        "episodes": [],
        "evaluations": [],
        "checkpoints": [],
    }
    if previous is not None:  # the curve goes on from the saved run
        for key in ("episodes", "evaluations", "checkpoints", "curriculum_steps"):
            record[key] = list(previous.get(key, []))
        record["config"]["timesteps"] += previous["config"]["timesteps"]
    return record


def _config(
    spec: TrainSpec, algo_kwargs: dict[str, Any], tensorboard: bool, versions: dict[str, str]
) -> dict[str, Any]:
    """The run's configuration as config.json and training.json record it."""
    return {
        "env_id": "ColludingParallelEnv" if spec.colluding else ENV_ID,
        "defense": spec.defense if isinstance(spec.defense, str) else repr(spec.defense),
        "attacker": ",".join(spec.attackers),
        "attackers": list(spec.attackers),
        "policy": "shared",
        "algorithm": spec.algorithm,
        "timesteps": spec.timesteps,
        "n_envs": spec.n_envs,
        "vec_slots": spec.slots,
        "vec": "collusion" if spec.colluding else spec.vec,
        "seed": spec.seed,
        "bank": None if spec.bank is None else str(Path(spec.bank).resolve()),
        "max_rounds": spec.max_rounds,
        "checkpoint_every": spec.checkpoint_period,
        "eval_every": spec.eval_period,
        "eval_episodes": spec.eval_episodes,
        "torch_threads": spec.torch_threads,
        "tensorboard": tensorboard,
        "algo_kwargs": algo_kwargs,
        "env_kwargs": dict(spec.env_kwargs),
        "curriculum": None if spec.curriculum is None else spec.curriculum.spec(),
        "versions": versions,
    }


def _versions(sb3, algorithm: str) -> dict[str, str]:
    import torch

    import conclave_env

    versions = {
        "conclave_env": conclave_env.__version__,
        "stable_baselines3": sb3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
    }
    if algorithm in SB3_CONTRIB_ALGORITHMS:
        import sb3_contrib

        versions["sb3_contrib"] = sb3_contrib.__version__
    return versions


def _evaluator(spec: TrainSpec) -> Callable[[Any], float] | None:
    """The periodic evaluation: a model's mean reward on ``eval_episodes`` fixed episodes
    (apart from training's, with the standard reward weights); None when ``eval_period`` is 0."""
    if not spec.eval_period:
        return None

    def evaluate(model) -> float:
        stats = run_evaluation(
            LearnedPolicy.from_model(model, spec.algorithm),
            spec.defense,
            spec.attackers,
            spec.eval_episodes,
            spec.seed + EVAL_SEED_OFFSET,
            spec.bank,
            spec.max_rounds,
            spec.env_kwargs,
            with_honest=False,
        )
        return stats["learned"]["mean_reward"]

    return evaluate


def _with_curriculum(spec: TrainSpec, record: dict, callback):
    """``callback``, preceded by the curriculum's when the run has one."""
    if spec.curriculum is None:
        return callback
    from stable_baselines3.common.callbacks import CallbackList

    total = spec.curriculum_timesteps or record["config"]["timesteps"]
    record["config"]["curriculum_timesteps"] = total
    return CallbackList([curriculum_callback(spec.curriculum, total, record), callback])


def _plot(spec: TrainSpec, record: dict) -> None:
    """The learning curve with the periodic evaluations, as reward.png."""
    plot_rewards(
        record["episodes"],
        spec.out / REWARD_PLOT,
        title=f"{spec.algorithm} attacker {','.join(spec.attackers)} vs "
        f"{record['config']['defense']}",
        evaluations=record["evaluations"],
    )
