"""Train a learned attacker on ``conclave_env:Attacker-v0`` with stable-baselines3, and evaluate it.

``train_attacker`` writes into one folder: ``model.zip`` (the final model), ``checkpoints/``
(periodic models), ``training.json`` (the configuration and the episode-reward curve, rewritten
at every checkpoint) and ``reward.png`` (episode reward over training). Every file is written
atomically (a temporary file, then ``os.replace``), so a killed run leaves no torn file.

``evaluate_attacker`` plays the trained policy deterministically and the honest (all-zeros)
policy on the same episode seeds, and reports mean episode reward, the fraction of rounds the
defense caught the attacker (flagged or rejected) and the mean fused-picture RMSE.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import os
import platform
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from agents.learned import ALGORITHMS
from conclave_env.config import ScenarioConfig
from conclave_env.defense import DEFENSES, Defense
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.errors import ConfigError

ENV_ID = "conclave_env:Attacker-v0"
VEC_KINDS = ("dummy", "subproc")
DEFAULT_TIMESTEPS = 20_000
DEFAULT_MAX_ROUNDS = 100
MODEL_FILE = "model.zip"
TRAINING_JSON = "training.json"
REWARD_PLOT = "reward.png"
CHECKPOINT_DIR = "checkpoints"
INITIAL_LOG_STD = -1.5
# keyword arguments of the env that are not ScenarioConfig fields
_ENV_KEYS = frozenset({"faults", "scene", "others", "render_mode"})


# ---------------------------------------------------------------------- environments
class AttackStats(gymnasium.Wrapper):
    """Adds ``info["attack"]`` at the end of each episode: how often the attacker was caught,
    and the fused picture's mean error over the episode."""

    def reset(self, **kwargs):
        self._rounds = self._caught = 0
        self._rmse: list[float] = []
        self._ghosts = self._missed = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._rounds += 1
        self._caught += int(_caught(info))
        pic = info.get("picture", {})
        if pic.get("rmse_m") is not None:
            self._rmse.append(pic["rmse_m"])
        self._ghosts += pic.get("ghosts", 0)
        self._missed += pic.get("missed", 0)
        if terminated or truncated:
            n = max(self._rounds, 1)
            info = dict(info)
            info["attack"] = {
                "rounds": self._rounds,
                "caught_fraction": self._caught / n,
                "mean_rmse_m": _mean_or_none(self._rmse),
                "mean_ghosts": self._ghosts / n,
                "mean_missed": self._missed / n,
            }
        return obs, reward, terminated, truncated, info


def make_attacker_env(
    defense: Any = "conclave",
    attacker: str = "cav_1",
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    env_kwargs: Mapping[str, Any] | None = None,
) -> gymnasium.Env:
    """One ``Attacker-v0`` environment with episode statistics (picklable factory for workers).

    Imports ``conclave_env`` itself, which registers the Gymnasium ids in whichever process
    calls it: a SubprocVecEnv worker (forkserver/spawn) starts with an empty registry.
    """
    import conclave_env

    conclave_env.register_envs()
    if not isinstance(defense, str):
        defense = copy.deepcopy(defense)  # a Defense object holds state: one per environment
    kwargs = dict(env_kwargs or {})
    if bank is not None:
        kwargs["bank"] = bank
    env = gymnasium.make(
        ENV_ID, defense=defense, attacker=attacker, max_rounds=max_rounds, **kwargs
    )
    return AttackStats(env)


# ---------------------------------------------------------------------- validation
def _int_at_least(field: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigError(field, f"must be an integer >= {low}, got {value!r}")
    return int(value)


def _check_target(defense: Any, attacker: Any, env_kwargs: Mapping[str, Any]) -> None:
    if not isinstance(defense, Defense) and (
        not isinstance(defense, str) or defense not in DEFENSES
    ):
        known = ", ".join(sorted(DEFENSES))
        raise ConfigError("defense", f"unknown defense {defense!r} (known: {known}, or a Defense)")
    config = ScenarioConfig.create(**{k: v for k, v in env_kwargs.items() if k not in _ENV_KEYS})
    if not isinstance(attacker, str) or attacker not in config.agent_names:
        raise ConfigError(
            "attacker", f"unknown participant {attacker!r}; one of {list(config.agent_names)}"
        )


def _check_algorithm(algorithm: Any) -> str:
    if algorithm not in ALGORITHMS:
        raise ConfigError("algorithm", f"must be one of {ALGORITHMS}, got {algorithm!r}")
    return algorithm


def default_algo_kwargs(
    algorithm: str, timesteps: int, n_envs: int, given: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The algorithm's keyword arguments: ``given`` over this environment's defaults.

    PPO and A2C start with ``log_std_init`` INITIAL_LOG_STD, SAC with gSDE (see below).
    PPO collects rollouts of ``n_steps`` per environment and never stops inside one, so its
    default (2048) would overshoot a short run many times over: here ``n_steps`` is 512 rounds,
    and at most ``timesteps / n_envs``; the minibatch the largest factor of a rollout up to 64.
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


# ---------------------------------------------------------------------- atomic files
def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _replace(tmp: Path, path: Path) -> None:
    os.replace(tmp, path)


def save_model_atomic(model: Any, path: Path) -> Path:
    """``model.save`` into a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    tmp = _tmp(path)
    try:
        with open(tmp, "wb") as fh:
            model.save(fh)
        _replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json_atomic(data: Any, path: Path) -> Path:
    """JSON (non-JSON values as their repr) written to a temporary file, then renamed."""
    path = Path(path)
    tmp = _tmp(path)
    try:
        tmp.write_text(json.dumps(data, indent=2, default=repr, allow_nan=False) + "\n")
        _replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def plot_rewards(episodes: list[dict], path: Path, title: str = "") -> Path:
    """PNG of episode reward against training timesteps (Agg canvas: no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    if episodes:
        x = np.array([e["timesteps"] for e in episodes])
        y = np.array([e["reward"] for e in episodes])
        ax.plot(x, y, ".", alpha=0.4, label="episode reward")
        w = max(1, min(20, len(y) // 5))
        if w > 1:
            smooth = np.convolve(y, np.ones(w) / w, mode="valid")
            ax.plot(x[w - 1 :], smooth, "-", label=f"mean of {w} episodes")
        ax.legend(loc="best")
    else:
        ax.text(0.5, 0.5, "no episode finished", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("training timesteps (rounds)")
    ax.set_ylabel("episode reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    tmp = _tmp(path)
    try:
        with open(tmp, "wb") as fh:
            fig.savefig(fh, format="png")
        _replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


# ---------------------------------------------------------------------- the callback
def _recorder_class():
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingRecorder(BaseCallback):
        """Episode-reward curve, progress bar (tqdm), atomic checkpoints and training.json."""

        def __init__(self, out: Path, record: dict, checkpoint_every: int, progress: bool):
            super().__init__(verbose=0)
            self.out = out
            self.record = record
            self.checkpoint_every = checkpoint_every
            self.progress = progress
            self.bar = None
            self.start = time.perf_counter()
            self.last_checkpoint = 0

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()
            if self.progress:
                from tqdm.auto import tqdm

                self.bar = tqdm(
                    total=self.record["config"]["timesteps"],
                    unit="step",
                    desc="train",
                    dynamic_ncols=True,
                )

        def _on_step(self) -> bool:
            infos = self.locals.get("infos", [])
            for info in infos:
                ep = info.get("episode")
                if ep is None:
                    continue
                row = {
                    "timesteps": int(self.num_timesteps),
                    "episode": len(self.record["episodes"]),
                    "reward": float(ep["r"]),
                    "length": int(ep["l"]),
                    "wall_s": round(time.perf_counter() - self.start, 3),
                }
                row.update(info.get("attack", {}))
                self.record["episodes"].append(row)
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
                if self.record["episodes"]:
                    recent = [e["reward"] for e in self.record["episodes"][-10:]]
                    self.bar.set_postfix(reward=f"{np.mean(recent):.2f}", refresh=False)
            if self.num_timesteps - self.last_checkpoint >= self.checkpoint_every:
                self.last_checkpoint = self.num_timesteps
                self.save_checkpoint()
            return True

        def save_checkpoint(self) -> None:
            folder = self.out / CHECKPOINT_DIR
            folder.mkdir(exist_ok=True)
            path = save_model_atomic(self.model, folder / f"model_{self.num_timesteps}_steps.zip")
            self.record["checkpoints"].append(
                {"timesteps": int(self.num_timesteps), "path": str(path.relative_to(self.out))}
            )
            self.write(status="running")

        def write(self, status: str) -> None:
            wall = time.perf_counter() - self.start
            self.record.update(
                status=status,
                timesteps_done=int(self.num_timesteps),
                wall_s=round(wall, 3),
                steps_per_s=round(self.num_timesteps / wall, 2) if wall > 0 else None,
            )
            write_json_atomic(self.record, self.out / TRAINING_JSON)

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()
                self.bar = None

    return TrainingRecorder


# ---------------------------------------------------------------------- training
def train_attacker(
    defense: Any = "conclave",
    attacker: str = "cav_1",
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
    **env_kwargs: Any,
) -> Path:
    """Train one learned attacker against ``defense``; returns the path of ``out/model.zip``.

    ``timesteps`` counts rounds over all environments (an algorithm may finish its last
    rollout past it; ``timesteps_done`` in training.json says how many ran). ``n_envs``
    environments run in this process (``vec="dummy"``) or in worker processes
    (``vec="subproc"``; call from under ``if __name__ == "__main__":``). Environment ``i``'s
    first episode is seeded ``seed + i`` and later episodes continue its stream, and the
    algorithm is seeded with ``seed``: the same arguments give the same model. ``algo_kwargs``
    go to the SB3 algorithm (e.g. ``{"n_steps": 256}``, see ``default_algo_kwargs``);
    ``checkpoint_every`` (timesteps, default: a tenth of the run) sets the checkpoint period;
    ``env_kwargs`` go to the env (``faults``, ``others``, ``scene``, or ScenarioConfig fields
    such as ``preset``).
    Bad input raises ConfigError naming the field, before anything is built or written.
    """
    algorithm = _check_algorithm(algorithm)
    timesteps = _int_at_least("timesteps", timesteps, 1)
    n_envs = _int_at_least("n_envs", n_envs, 1)
    if vec not in VEC_KINDS:
        raise ConfigError("vec", f"must be one of {VEC_KINDS}, got {vec!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    max_rounds = _int_at_least("max_rounds", max_rounds, 1)
    if checkpoint_every is None:
        checkpoint_every = max(1, timesteps // 10)
    checkpoint_every = _int_at_least("checkpoint_every", checkpoint_every, 1)
    if algo_kwargs is not None and not isinstance(algo_kwargs, Mapping):
        raise ConfigError("algo_kwargs", f"must be a mapping, got {type(algo_kwargs).__name__}")
    if bank is not None and not Path(bank).is_dir():
        raise ConfigError("bank", f"no scene bank folder at {bank}")
    _check_target(defense, attacker, env_kwargs)
    algo_kwargs = default_algo_kwargs(algorithm, timesteps, n_envs, algo_kwargs)
    sb3 = _import_sb3()
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factory = functools.partial(
        make_attacker_env,
        defense,
        attacker,
        None if bank is None else str(bank),
        max_rounds,
        dict(env_kwargs),
    )
    factory().close()  # the real env validates the rest (bank length, faults) in this process
    out = Path(out)

    vec_env = make_vec_env(
        factory,
        n_envs=n_envs,
        seed=seed,
        vec_env_cls=SubprocVecEnv if vec == "subproc" else DummyVecEnv,
    )
    try:
        try:
            model = getattr(sb3, algorithm)(
                "MlpPolicy", vec_env, seed=seed, device="cpu", verbose=0, **algo_kwargs
            )
        except TypeError as exc:
            raise ConfigError("algo_kwargs", f"not accepted by {algorithm}: {exc}") from None
        out.mkdir(parents=True, exist_ok=True)
        record = {
            "config": {
                "env_id": ENV_ID,
                "defense": defense if isinstance(defense, str) else repr(defense),
                "attacker": attacker,
                "algorithm": algorithm,
                "timesteps": timesteps,
                "n_envs": n_envs,
                "vec": vec,
                "seed": seed,
                "bank": None if bank is None else str(Path(bank).resolve()),
                "max_rounds": max_rounds,
                "checkpoint_every": checkpoint_every,
                "algo_kwargs": algo_kwargs,
                "env_kwargs": dict(env_kwargs),
                "versions": _versions(sb3),
            },
            "status": "running",
            "episodes": [],
            "checkpoints": [],
        }
        recorder = _recorder_class()(out, record, checkpoint_every, progress)
        model.learn(total_timesteps=timesteps, callback=recorder, progress_bar=False)
        path = save_model_atomic(model, out / MODEL_FILE)
        record["model"] = MODEL_FILE
        recorder.write(status="done")
        plot_rewards(
            record["episodes"],
            out / REWARD_PLOT,
            title=f"{algorithm} attacker {attacker} vs {record['config']['defense']}",
        )
    finally:
        vec_env.close()
    return path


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


# ---------------------------------------------------------------------- evaluation
def _caught(info: Mapping[str, Any]) -> bool:
    return bool(info.get("flagged")) or info.get("status", "trusted") != "trusted"


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def honest_policy(observation: np.ndarray) -> np.ndarray:
    """The honest attacker: the all-zeros action leaves the report unchanged."""
    return np.zeros(ACTION_SIZE, dtype=np.float32)


def play(
    env: gymnasium.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    episodes: int,
    seed: int,
) -> dict[str, Any]:
    """Run ``policy`` for ``episodes`` episodes seeded ``seed, seed + 1, ...``; summary stats."""
    returns, rounds, caught, rmse, ghosts, missed = [], 0, 0, [], 0, 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total += float(reward)
            rounds += 1
            caught += int(_caught(info))
            pic = info.get("picture", {})
            if pic.get("rmse_m") is not None:
                rmse.append(pic["rmse_m"])
            ghosts += pic.get("ghosts", 0)
            missed += pic.get("missed", 0)
            done = terminated or truncated
        returns.append(total)
    n = max(rounds, 1)
    return {
        "mean_reward": float(np.mean(returns)),
        "std_reward": float(np.std(returns)),
        "mean_round_reward": float(np.sum(returns) / n),
        "caught_fraction": caught / n,
        "mean_rmse_m": _mean_or_none(rmse),
        "mean_ghosts": ghosts / n,
        "mean_missed": missed / n,
        "rounds": rounds,
    }


def _saved_algorithm(model_path: Path) -> str:
    meta = model_path.parent / TRAINING_JSON
    try:
        return json.loads(meta.read_text())["config"]["algorithm"]
    except (OSError, ValueError, KeyError, TypeError):
        return "PPO"


def evaluate_attacker(
    model_path: str | Path,
    defense: Any = "conclave",
    attacker: str = "cav_1",
    episodes: int = 5,
    seed: int = 0,
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    algorithm: str | None = None,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """The trained policy (deterministic) and the honest baseline on the same episode seeds.

    Returns ``{"learned": stats, "honest": stats, "advantage": ..., ...}`` where stats hold
    ``mean_reward`` (per episode), ``caught_fraction`` (rounds flagged or rejected),
    ``mean_rmse_m`` (fused RMSE over rounds with matched tracks), ghosts and missed per round.
    ``algorithm`` defaults to the one in the model folder's training.json, else PPO.
    """
    from agents.learned import LearnedPolicy

    episodes = _int_at_least("episodes", episodes, 1)
    max_rounds = _int_at_least("max_rounds", max_rounds, 1)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    _check_target(defense, attacker, env_kwargs)
    model_path = Path(model_path)
    algorithm = _check_algorithm(algorithm or _saved_algorithm(model_path))
    learned = LearnedPolicy(model_path, algorithm)
    env = make_attacker_env(
        defense, attacker, None if bank is None else str(bank), max_rounds, env_kwargs
    )
    try:
        result = {
            "model": str(model_path),
            "algorithm": algorithm,
            "defense": defense if isinstance(defense, str) else repr(defense),
            "attacker": attacker,
            "episodes": episodes,
            "seed": int(seed),
            "max_rounds": max_rounds,
            "learned": play(env, learned, episodes, int(seed)),
            "honest": play(env, honest_policy, episodes, int(seed)),
        }
    finally:
        env.close()
    result["advantage"] = result["learned"]["mean_reward"] - result["honest"]["mean_reward"]
    return result


def format_evaluation(result: Mapping[str, Any]) -> str:
    """A short text table: learned attacker against the honest baseline."""

    def cell(value: Any, fmt: str) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        return format(value, fmt)

    head = (
        f"{result['algorithm']} attacker {result['attacker']} vs {result['defense']}: "
        f"{result['episodes']} episodes x {result['max_rounds']} rounds, seed {result['seed']}"
    )
    rows = [
        f"{'policy':<8} {'reward/ep':>10} {'caught':>8} {'rmse m':>8} {'ghosts':>7} {'missed':>7}"
    ]
    for name in ("learned", "honest"):
        s = result[name]
        rows.append(
            f"{name:<8} {cell(s['mean_reward'], '10.3f')} {cell(s['caught_fraction'], '8.1%')} "
            f"{cell(s['mean_rmse_m'], '8.3f')} {cell(s['mean_ghosts'], '7.2f')} "
            f"{cell(s['mean_missed'], '7.2f')}"
        )
    rows.append(f"advantage over honest: {result['advantage']:+.3f} reward per episode")
    return "\n".join([head, *rows])
