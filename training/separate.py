"""Colluding attackers with one policy each, trained in turns (iterated best response).

``train_separately`` gives every attacker its own SB3 model in ``out/<attacker>/`` (the same
files as a single-attacker run: model.zip, training.json, reward.png, ...). Training runs in
``turns``: in each turn every attacker in order trains ``timesteps / (turns * attackers)``
steps of the single-attacker game (Attacker-v1) while the others play their current models
(sampled, as in their own training; honest before they have one), then its model is saved and
the next attacker trains against it. Each model resumes where its last turn ended.
``out/training.json`` records the configuration and the turns.

Why in turns: stable-baselines3 trains one policy per ``learn`` loop, and a partner that
changes inside an attacker's rollouts makes its game non-stationary; alternating keeps each
attacker's game fixed while it learns, the usual independent-learners compromise. One shared
policy over all attackers is ``train_attacker(attacker="cav_1,cis_0")``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from conclave_env.errors import ConfigError
from training.curriculum import parse_curriculum
from training.envs import DEFAULT_MAX_ROUNDS, check_algorithm, int_at_least, parse_attackers
from training.evaluation import honest_policy, play_colluding, saved_algorithm
from training.files import MODEL_FILE, TRAINING_JSON, write_json_atomic
from training.train import DEFAULT_TIMESTEPS, train_attacker

DEFAULT_TURNS = 4


class CurrentPolicy:
    """Plays an attacker's latest saved model (sampled); honest until it has one.

    ``refresh()`` (after each turn saved the model) loads it; between turns the model is fixed,
    so nothing is checked per step."""

    def __init__(self, folder: Path, algorithm: str, seed: int) -> None:
        self.path = Path(folder) / MODEL_FILE
        self.algorithm = algorithm
        self.seed = seed
        self._model = None

    def refresh(self) -> None:
        import stable_baselines3 as sb3

        self._model = getattr(sb3, self.algorithm).load(self.path, device="cpu")
        self._model.set_random_seed(self.seed)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        if self._model is None:
            return honest_policy(observation)
        action, _ = self._model.predict(observation, deterministic=False)
        return np.asarray(action, dtype=np.float32)


def train_separately(
    defense: Any = "conclave",
    attackers: str | Sequence[str] = ("cav_1", "cis_0"),
    algorithm: str = "PPO",
    timesteps: int = DEFAULT_TIMESTEPS,
    turns: int = DEFAULT_TURNS,
    seed: int = 0,
    out: str | Path = Path("runs/attackers"),
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    progress: bool = True,
    algo_kwargs: Mapping[str, Any] | None = None,
    tensorboard: bool = True,
    torch_threads: int = 1,
    curriculum: str | None = None,
    **env_kwargs: Any,
) -> dict[str, Path]:
    """Train one model per attacker in turns; returns {attacker: out/<attacker>/model.zip}.

    ``timesteps`` is the total over all attackers and turns. Other arguments as for
    ``train_attacker`` (one environment per attacker, in this process; a ``curriculum`` runs
    over each attacker's own steps, all turns together). Bad input raises
    ConfigError naming the field before anything is written.
    """
    names = parse_attackers(attackers, "attackers")
    if len(names) < 2:
        raise ConfigError("attackers", f"one policy each needs two or more, got {attackers!r}")
    algorithm = check_algorithm(algorithm)
    if algorithm == "RecurrentPPO":  # partners play inside the env, which keeps no LSTM state
        raise ConfigError("algorithm", "RecurrentPPO: one shared policy only, not separate ones")
    turns = int_at_least("turns", turns, 1)
    timesteps = int_at_least("timesteps", timesteps, turns * len(names))
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    if "others" in env_kwargs:
        raise ConfigError("others", "the other attackers play their own models here")
    curriculum = parse_curriculum(curriculum, env_kwargs.get("reward_weights"))
    out = Path(out)
    chunk = timesteps // (turns * len(names))
    partners = {
        a: CurrentPolicy(out / a, algorithm, int(seed) + 7919 * j) for j, a in enumerate(names)
    }
    record: dict[str, Any] = {
        "config": {
            "policy": "separate",
            "defense": defense if isinstance(defense, str) else repr(defense),
            "attackers": list(names),
            "algorithm": algorithm,
            "timesteps": timesteps,
            "turns": turns,
            "steps_per_turn": chunk,
            "seed": int(seed),
            "max_rounds": max_rounds,
            "env_kwargs": dict(env_kwargs),
            "curriculum": None if curriculum is None else curriculum.spec(),
        },
        "turns": [],
        "status": "running",
    }
    for turn in range(turns):
        for j, name in enumerate(names):
            others = {b: partners[b] for b in names if b != name}
            path = train_attacker(
                defense=defense,
                attacker=name,
                algorithm=algorithm,
                timesteps=chunk,
                seed=int(seed) + j,
                out=out / name,
                bank=bank,
                max_rounds=max_rounds,
                progress=progress,
                algo_kwargs=algo_kwargs,
                eval_every=0,
                tensorboard=tensorboard,
                torch_threads=torch_threads,
                resume=turn > 0,
                others=others,
                curriculum=curriculum,
                curriculum_timesteps=chunk * turns,
                **env_kwargs,
            )
            partners[name].refresh()  # the others play this turn's model from now on
            record["turns"].append({"turn": turn, "attacker": name, "model": str(path)})
            out.mkdir(parents=True, exist_ok=True)
            write_json_atomic(record, out / TRAINING_JSON)
    record["status"] = "done"
    write_json_atomic(record, out / TRAINING_JSON)
    return {name: out / name / MODEL_FILE for name in names}


def evaluate_separately(
    models: Mapping[str, str | Path],
    defense: Any = "conclave",
    episodes: int = 5,
    seed: int = 0,
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Every attacker plays its own model (deterministic) together, and all honest, on the
    same seeds: {"learned", "honest", "advantage"} as ``evaluate_attacker`` reports them."""
    from agents.learned import LearnedPolicy
    from training.envs import make_colluding_game

    names = list(models)
    policies = {a: LearnedPolicy(Path(p), saved_algorithm(Path(p))) for a, p in models.items()}
    game = make_colluding_game(defense, names, bank, max_rounds, env_kwargs)
    try:
        learned = play_colluding(game, policies, episodes, int(seed))
        honest = play_colluding(game, honest_policy, episodes, int(seed))
    finally:
        game.close()
    return {
        "models": {a: str(p) for a, p in models.items()},
        "defense": defense if isinstance(defense, str) else repr(defense),
        "attacker": ",".join(names),
        "episodes": episodes,
        "seed": int(seed),
        "learned": learned,
        "honest": honest,
        "advantage": learned["mean_reward"] - honest["mean_reward"],
    }
