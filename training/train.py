"""Train learned attackers with stable-baselines3: one attacker, or several colluding ones.

``train_attacker`` writes into one folder (names in training/files.py): ``model.zip`` (the
final model), ``best_model.zip`` with ``best_model.json`` (the best periodic deterministic
evaluation), ``config.json`` (the run's configuration, beside the models), ``checkpoints/``
(periodic models), ``training.json`` (configuration, episode-reward curve, evaluations;
rewritten at every checkpoint), ``reward.png`` (the learning curve) and ``tensorboard/`` (SB3's
scalars plus env steps/s, caught fraction and damage). Every file is written atomically.

The environments are in training/envs.py, the callback in training/callbacks.py, evaluation
against the honest policy in training/evaluation.py.
"""

from __future__ import annotations

import functools
import math
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from agents.learned import SEARCH_ALGORITHMS
from conclave_env.errors import ConfigError
from training.callbacks import recorder
from training.curriculum import Curriculum, curriculum_callback, parse_curriculum
from training.envs import (
    DEFAULT_MAX_ROUNDS,
    ENV_ID,
    AttackStats,
    check_algorithm,
    check_target,
    collusion_vec_env,
    game_kwargs,
    gymnasium_vec_env,
    int_at_least,
    make_attacker_env,
    make_colluding_game,
    parse_attackers,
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
from training.threads import DEFAULT_TORCH_THREADS, torch_threads_set

VEC_KINDS = ("dummy", "subproc", "batched")
DEFAULT_TIMESTEPS = 20_000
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


def default_algo_kwargs(
    algorithm: str, timesteps: int, n_envs: int, given: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The algorithm's keyword arguments: ``given`` over this environment's defaults.

    PPO and A2C start with ``log_std_init`` INITIAL_LOG_STD, SAC with gSDE and an automatic
    entropy coefficient from 0.01 (``SAC_ENT_COEF``; see below).
    PPO collects rollouts of ``n_steps`` per environment and never stops inside one, so its
    default (2048) would overshoot a short run many times over: here ``n_steps`` is 512 rounds,
    and at most ``timesteps / n_envs``; the minibatch the largest factor of a rollout up to 64.
    ``n_envs`` counts VecEnv slots (games x attackers for colluding attackers).
    """
    kwargs = dict(given or {})
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    if algorithm in ("PPO", "A2C"):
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
    if algorithm == "PPO":
        per_env = max(2, math.ceil(timesteps / n_envs))
        kwargs.setdefault("n_steps", min(512, per_env))
        rollout = int(kwargs["n_steps"]) * n_envs
        factors = [d for d in range(2, min(64, rollout) + 1) if rollout % d == 0]
        kwargs.setdefault("batch_size", factors[-1] if factors else rollout)
    return kwargs


def _import_sb3():
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError(
            "algorithm", "training needs stable-baselines3: pip install 'conclave-env[train]'"
        ) from None
    return stable_baselines3


def _tensorboard_available() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def _versions(sb3) -> dict[str, str]:
    import torch

    import conclave_env

    return {
        "conclave_env": conclave_env.__version__,
        "stable_baselines3": sb3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
    }


def _build_vec_env(defense, attackers, bank, max_rounds, env_kwargs, n_envs, vec, seed):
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


def train_attacker(
    defense: Any = "conclave",
    attacker: str | Sequence[str] = "cav_1",
    algorithm: str = "PPO",
    timesteps: int = DEFAULT_TIMESTEPS,
    n_envs: int = 1,
    vec: str = "dummy",
    seed: int = 0,
    out: str | Path = Path("runs/attacker"),
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    progress: bool = True,
    algo_kwargs: Mapping[str, Any] | None = None,
    checkpoint_every: int | None = None,
    eval_every: int | None = None,
    eval_episodes: int = 2,
    tensorboard: bool = True,
    torch_threads: int = DEFAULT_TORCH_THREADS,
    resume: bool = False,
    curriculum: str | Curriculum | None = None,
    curriculum_timesteps: int | None = None,
    **env_kwargs: Any,
) -> Path:
    """Train a learned attacker against ``defense``; returns the path of ``out/model.zip``.

    ``attacker`` is one participant (``"cav_1"``) or several colluding ones (``"cav_1,cis_0"``
    or a list): then one shared policy plays each of them, each from its own observation
    (training/envs.py, CollusionVecEnv; ``n_envs`` games run in this process, ``vec`` is
    ignored). ``timesteps`` counts VecEnv steps over all slots (an algorithm may finish its
    last rollout past it; ``timesteps_done`` in training.json says how many ran). With one
    attacker, ``n_envs`` environments run in this process (``vec="dummy"``: SB3's DummyVecEnv;
    ``vec="batched"``: one ``AttackerVectorEnv``, Gymnasium's vector API, sharing one scene
    bank, the same episodes as "dummy") or in worker processes (``vec="subproc"``; call from
    under ``if __name__ == "__main__":``). Game ``i``'s
    first episode is seeded ``seed + i`` and later episodes continue its stream; the
    algorithm is seeded with ``seed``: the same arguments give the same model.
    ``algo_kwargs`` go to the SB3 algorithm (see ``default_algo_kwargs``);
    ``checkpoint_every`` (timesteps, default: a tenth of the run) sets the checkpoint period,
    ``eval_every`` (default: the checkpoint period; 0: never) the period of the deterministic
    evaluation on ``eval_episodes`` fixed episodes that keeps best_model.zip;
    ``tensorboard`` writes SB3's TensorBoard logs when the package is installed;
    ``torch_threads`` (default 1) caps torch's threads in this process; ``resume`` continues
    the model already in ``out`` (its timestep count, curve and checkpoints go on; the
    algorithm's own settings are the saved model's); ``curriculum`` (training/curriculum.py:
    ``"caught:0.1->1.0@0.8"`` or a Curriculum) moves the training envs' reward weights over
    ``curriculum_timesteps`` (default: the run's timesteps, a resumed run's earlier ones
    included), while every evaluation keeps the standard weights; ``env_kwargs`` go to
    the env (``faults``, ``others``, ``reward_weights``, ``agent_index``, ``scene``, or
    ScenarioConfig fields such as ``preset``).
    Bad input raises ConfigError naming the field, before anything is built or written.
    """
    algorithm = check_algorithm(algorithm)
    if algorithm in SEARCH_ALGORITHMS:
        raise ConfigError(
            "algorithm",
            f"{algorithm} is a policy search, not a stable-baselines3 algorithm: use "
            "training.search.search_attacker (conclave train --algorithm CEM)",
        )
    attackers = parse_attackers(attacker)
    timesteps = int_at_least("timesteps", timesteps, 1)
    n_envs = int_at_least("n_envs", n_envs, 1)
    if vec not in VEC_KINDS:
        raise ConfigError("vec", f"must be one of {VEC_KINDS}, got {vec!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    max_rounds = int_at_least("max_rounds", max_rounds, 1)
    if checkpoint_every is None:
        checkpoint_every = max(1, timesteps // 10)
    checkpoint_every = int_at_least("checkpoint_every", checkpoint_every, 1)
    eval_every = int_at_least(
        "eval_every", checkpoint_every if eval_every is None else eval_every, 0
    )
    eval_episodes = int_at_least("eval_episodes", eval_episodes, 1)
    torch_threads = int_at_least("torch_threads", torch_threads, 1)
    if algo_kwargs is not None and not isinstance(algo_kwargs, Mapping):
        raise ConfigError("algo_kwargs", f"must be a mapping, got {type(algo_kwargs).__name__}")
    if bank is not None and not Path(bank).is_dir():
        raise ConfigError("bank", f"no scene bank folder at {bank}")
    check_target(defense, attackers, env_kwargs)
    curriculum = parse_curriculum(curriculum, env_kwargs.get("reward_weights"))
    if curriculum_timesteps is not None:
        curriculum_timesteps = int_at_least("curriculum_timesteps", curriculum_timesteps, 1)
    slots = n_envs * len(attackers)
    algo_kwargs = default_algo_kwargs(algorithm, timesteps, slots, algo_kwargs)
    sb3 = _import_sb3()
    with torch_threads_set(torch_threads):  # this process's torch threads, restored after
        out = Path(out)
        vec_env = _build_vec_env(
            defense, attackers, bank, max_rounds, env_kwargs, n_envs, vec, seed
        )
        if progress:
            how = vec if len(attackers) == 1 else "colluding games in this process"
            print(
                f"{algorithm}: {n_envs} env(s) ({how}); torch: {torch_threads} thread(s) in "
                "this process",
                flush=True,
            )
        try:
            tb = str(out / TENSORBOARD_DIR) if tensorboard and _tensorboard_available() else None
            previous = _previous_run(out) if resume else None
            try:
                if previous is not None:
                    model = getattr(sb3, algorithm).load(
                        out / MODEL_FILE, env=vec_env, device="cpu", tensorboard_log=tb
                    )
                else:
                    model = getattr(sb3, algorithm)(
                        "MlpPolicy",
                        vec_env,
                        seed=seed,
                        device="cpu",
                        verbose=0,
                        tensorboard_log=tb,
                        **algo_kwargs,
                    )
            except TypeError as exc:
                raise ConfigError("algo_kwargs", f"not accepted by {algorithm}: {exc}") from None
            out.mkdir(parents=True, exist_ok=True)
            record = {
                "config": {
                    "env_id": ENV_ID if len(attackers) == 1 else "ColludingParallelEnv",
                    "defense": defense if isinstance(defense, str) else repr(defense),
                    "attacker": ",".join(attackers),
                    "attackers": list(attackers),
                    "policy": "shared",
                    "algorithm": algorithm,
                    "timesteps": timesteps,
                    "n_envs": n_envs,
                    "vec_slots": slots,
                    "vec": vec if len(attackers) == 1 else "collusion",
                    "seed": seed,
                    "bank": None if bank is None else str(Path(bank).resolve()),
                    "max_rounds": max_rounds,
                    "checkpoint_every": checkpoint_every,
                    "eval_every": eval_every,
                    "eval_episodes": eval_episodes,
                    "torch_threads": torch_threads,
                    "tensorboard": tb is not None,
                    "algo_kwargs": algo_kwargs,
                    "env_kwargs": dict(env_kwargs),
                    "curriculum": None if curriculum is None else curriculum.spec(),
                    "versions": _versions(sb3),
                },
                "status": "running",
                "episodes": [],
                "evaluations": [],
                "checkpoints": [],
            }
            if previous is not None:  # the curve goes on from the saved run
                for key in ("episodes", "evaluations", "checkpoints", "curriculum_steps"):
                    record[key] = list(previous.get(key, []))
                record["config"]["timesteps"] += previous["config"]["timesteps"]
            evaluate = None
            if eval_every:

                def evaluate(m) -> float:
                    policy = functools.partial(_predict, m)
                    stats = run_evaluation(
                        policy,
                        defense,
                        attackers,
                        eval_episodes,
                        seed + EVAL_SEED_OFFSET,
                        bank,
                        max_rounds,
                        env_kwargs,
                        with_honest=False,
                    )
                    return stats["learned"]["mean_reward"]

            callback = recorder(out, record, checkpoint_every, progress, evaluate, eval_every)
            callbacks = callback
            if curriculum is not None:
                from stable_baselines3.common.callbacks import CallbackList

                total = curriculum_timesteps or record["config"]["timesteps"]
                record["config"]["curriculum_timesteps"] = total
                callbacks = CallbackList([curriculum_callback(curriculum, total, record), callback])
            model.learn(
                total_timesteps=timesteps,
                callback=callbacks,
                progress_bar=False,
                tb_log_name="run",
                reset_num_timesteps=previous is None,
            )
            path = save_model_atomic(model, out / MODEL_FILE)
            record["model"] = MODEL_FILE
            callback.write(status="done")
            plot_rewards(
                record["episodes"],
                out / REWARD_PLOT,
                title=f"{algorithm} attacker {','.join(attackers)} vs "
                f"{record['config']['defense']}",
                evaluations=record["evaluations"],
            )
        finally:
            vec_env.close()
        return path


def _previous_run(out: Path) -> dict | None:
    """The saved run in ``out`` to resume (training.json beside model.zip), or None."""
    import json

    if not (out / MODEL_FILE).is_file():
        return None
    try:
        return json.loads((out / TRAINING_JSON).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError("resume", f"{out / TRAINING_JSON}: cannot read ({exc})") from None


def _predict(model, observation: np.ndarray) -> np.ndarray:
    action, _ = model.predict(observation, deterministic=True)
    return np.asarray(action, dtype=np.float32)
