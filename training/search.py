"""Policy search for attackers: the cross-entropy method over linear attacks (``--algorithm CEM``).

Why beside PPO and SAC: against CONClave the attacks that stay hidden longest are consistent
ones (a constant pose offset: the scripted E14), and a per-round Gaussian exploration seldom
plays the same perturbation for many rounds: PPO stays honest at 20,000 steps and is caught in
a fifth of the rounds at 100,000 (docs/results/attackers/README.md). A search over whole
open-loop attacks explores consistent attacks directly. The default family is agents/linear.py:
per attacker a raw action ``base + ramp * progress`` (20 numbers per attacker, one set per
colluding attacker), through the env's gate: a component acts only once its value leaves the
dead zone (|a| > 0.5). ``family`` names any registered family (agents/families.py: ``linear``,
``adaptive``, a plug-in's).

The method (Rubinstein's cross-entropy method, with the decaying extra noise of Szita and
Lorincz 2006 so the search does not collapse early):

- a diagonal Gaussian over the parameters starts at the honest policy (mean 0) with standard
  deviation ``init_std`` (0.3: a component of a first candidate acts with probability 10 %,
  so most candidates try one or two perturbations);
- each iteration draws ``population`` candidates from the main process's generator (seeded by
  ``seed``), the current mean as candidate 0, and plays every candidate on the same
  ``episodes`` training episodes (common random numbers: seeds ``TRAIN_SEED_BASE + 10,000 x
  seed + iteration x episodes + j``, apart from the report's 0-2 and the evaluations' 10^6);
- a candidate's score is the game's own return (the reward PPO maximizes: damage added over
  the honest counterfactual round minus the penalty while caught; with ``end_on_caught``
  the damage before detection), averaged over episodes and attackers;
- the ``elite`` best (ties by index) give the next mean and standard deviation, plus extra
  noise ``noise x init_std x (1 - iteration / iterations)``.

Candidates are played by ``workers`` processes; every draw happens in the main process and each
episode's result depends only on its candidate and seed, so 1 worker or many give the same run.
Files in ``out`` (written atomically after every iteration): ``model.json`` (the final mean),
``best_model.json`` (the mean of the iteration whose mean scored best), ``training.json``
(configuration and curve: per iteration the mean's score, the elite's and the population's,
rounds played and rounds per second), ``config.json``, ``reward.png`` (the curve) and
``tensorboard/`` (the same scalars, per rounds played, when TensorBoard is installed).
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.families import family_class
from agents.linear import LinearAttack
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.env.starts import EpisodeStarts
from conclave_env.errors import ConfigError
from conclave_env.workers import WorkerPool
from training.callbacks import BAR_FORMAT
from training.envs import (
    DEFAULT_MAX_ROUNDS,
    check_target,
    int_at_least,
    make_colluding_game,
    parse_attackers,
)
from training.evaluation import play_colluding
from training.files import (
    BEST_MODEL_FILE,
    CONFIG_JSON,
    REWARD_PLOT,
    TENSORBOARD_DIR,
    TRAINING_JSON,
    plot_search,
    write_json_atomic,
)

MODEL_JSON = "model.json"
BEST_MODEL_JSON = Path(BEST_MODEL_FILE).with_suffix(".json").name
TRAIN_SEED_BASE = 2_000_000
MAX_EPISODES = 10_000  # iterations x episodes per candidate: the run's seeds stay its own


def _number(field: str, value: Any, high: float, zero: bool = False) -> float:
    """A finite number in (0, high], or [0, high] with ``zero``; ConfigError naming ``field``."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and value <= high
    if not ok or not (value >= 0 if zero else value > 0):
        low = "[0" if zero else "(0"
        raise ConfigError(field, f"must be a number in {low}, {high}], got {value!r}")
    return float(value)


# ------------------------------------------------------------------- one candidate, one episode
#: per process: one game per configuration, reset for each episode, with the episode starts it
#: has played (``play_colluding``'s ``starts``: every candidate of an iteration plays the same
#: seeds, so each seed's warm-up is played once per process, not once per candidate)
_GAMES: dict[str, tuple[Any, EpisodeStarts]] = {}


def _game(defense: str, attackers: tuple[str, ...], bank, max_rounds: int, env_items: tuple):
    """The process's game of this configuration (built once; an episode is a pure function of
    candidate and seed, so a reused game plays it as a new one would, tested)."""
    key = json.dumps([defense, attackers, bank, max_rounds, env_items], default=repr)
    if key not in _GAMES:
        game = make_colluding_game(defense, attackers, bank, max_rounds, dict(env_items))
        _GAMES[key] = (game, EpisodeStarts())
    return _GAMES[key]


def _close_games() -> None:
    for game, starts in _GAMES.values():
        starts.clear()
        game.close()
    _GAMES.clear()


def play_candidate(task: tuple) -> dict[str, Any]:
    """Play one linear attack for one episode: its mean return per attacker and its tallies.

    ``task`` = (defense, attackers, parameter vector, episode seed, bank, max_rounds, env
    keyword items); a plain tuple so that worker processes can take it."""
    defense, attackers, vector, seed, bank, max_rounds, env_items, *family = task
    game, starts = _game(defense, tuple(attackers), bank, max_rounds, tuple(env_items))
    attack = (family[0] if family else LinearAttack).from_vector(attackers, vector)
    stats = play_colluding(game, {a: attack.policy(a) for a in attackers}, 1, int(seed), starts)
    return {
        "return": stats["mean_reward"],  # per attacker: their joint damage minus own penalty
        "rounds": stats["rounds"] // len(attackers),  # the game's rounds (pooled per attacker)
        "caught": stats["caught_fraction"] > 0,
        "damage_before_detection": stats["damage_before_detection"],
    }


# ------------------------------------------------------------------------------ the search
def search_attacker(
    defense: str = "conclave",
    attacker: str | Sequence[str] = "cav_1",
    iterations: int = 12,
    population: int = 24,
    elite: int | None = None,
    episodes: int = 2,
    init_std: float = 0.3,
    noise: float = 0.2,
    seed: int = 0,
    out: str | Path = "runs/cem",
    bank: str | Path | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    workers: int = 1,
    progress: bool = True,
    tensorboard: bool = True,
    family: str | type = "linear",
    **env_kwargs: Any,
) -> Path:
    """Search an attack of ``family`` by the cross-entropy method; returns model.json's path.

    ``env_kwargs`` go to the game (``warmup_rounds``, ``end_on_caught``, ``reward_weights``,
    ...). ``tensorboard``: the curve's scalars also as TensorBoard logs in ``out/tensorboard``
    (when the package is installed). ``family``: the policy family searched, a registered
    name (agents/families.py) or a family class. The module docstring says what and how."""
    if not isinstance(defense, str):
        raise ConfigError("defense", "the search plays a defense by its registered name")
    family = family_class(family)
    attackers = parse_attackers(attacker)
    check_target(defense, attackers, env_kwargs)
    iterations = int_at_least("iterations", iterations, 1)
    population = int_at_least("population", population, 2)
    elite = max(1, population // 4) if elite is None else elite
    elite = int_at_least("elite", elite, 1)
    if elite >= population:
        raise ConfigError("elite", f"must be smaller than the population ({population})")
    episodes = int_at_least("episodes", episodes, 1)
    if iterations * episodes > MAX_EPISODES:
        raise ConfigError(
            "episodes", f"iterations x episodes must be at most {MAX_EPISODES} (its own seeds)"
        )
    init_std = _number("init_std", init_std, 2.0)
    noise = _number("noise", noise, 10.0, zero=True)
    workers = int_at_least("workers", workers, 1)
    max_rounds = int_at_least("max_rounds", max_rounds, 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    bank_s = None if bank is None else str(bank)
    env_items = tuple(sorted(env_kwargs.items()))
    _game(defense, attackers, bank_s, max_rounds, env_items)  # the game's own checks, first
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dim = len(attackers) * getattr(family, "PER_ATTACKER", 2 * ACTION_SIZE)  # agents/adaptive.py
    config = {
        "algorithm": "CEM",
        "defense": defense,
        "attacker": ",".join(attackers),
        "attackers": list(attackers),
        "iterations": iterations,
        "population": population,
        "elite": elite,
        "episodes": episodes,
        "init_std": init_std,
        "noise": noise,
        "seed": seed,
        "max_rounds": max_rounds,
        "bank": bank_s,
        "workers": workers,
        "parameters": dim,
        "family": getattr(family, "__name__", str(family)),
        "env_kwargs": dict(env_kwargs),
    }
    write_json_atomic(config, out / CONFIG_JSON)
    rng = np.random.default_rng(seed)
    mean, std = np.zeros(dim), np.full(dim, init_std)
    curve: list[dict] = []
    best: dict | None = None
    rounds_done, wall = 0, 0.0
    from tqdm.auto import tqdm

    # one tick per candidate episode, so the time left (tqdm's ETA) moves within an iteration
    bar = tqdm(
        total=iterations * population * episodes,
        desc=f"CEM {config['attacker']} vs {defense}",
        unit="episode",
        disable=not progress,
        dynamic_ncols=True,
        bar_format=BAR_FORMAT,
    )
    board = _board(out, tensorboard)
    # workers end with the search, even when it is killed, and keep their games between maps
    pool = WorkerPool(workers)
    try:
        for it in range(iterations):
            cands = mean + std * rng.standard_normal((population, dim))
            cands[0] = mean
            cands = np.clip(cands, -1.0, 1.0)
            seeds = [TRAIN_SEED_BASE + 10_000 * seed + it * episodes + j for j in range(episodes)]
            tasks = [
                (defense, attackers, c, s, bank_s, max_rounds, env_items, family)
                for c in cands
                for s in seeds
            ]
            t0 = time.perf_counter()
            results = pool.map(play_candidate, tasks, on_result=lambda: bar.update(1))
            wall += time.perf_counter() - t0
            per = np.array([r["return"] for r in results]).reshape(population, episodes)
            before = np.array([r["damage_before_detection"] for r in results])
            scores = per.mean(axis=1)
            rounds_done += sum(r["rounds"] for r in results)
            order = np.argsort(-scores, kind="stable")[:elite]
            entry = {
                "iteration": it,
                "timesteps": rounds_done,
                "mean_policy_score": float(scores[0]),
                "elite_score": float(scores[order].mean()),
                "population_score": float(scores.mean()),
                "best_candidate_score": float(scores[order[0]]),
                "mean_policy_damage_before_detection": float(before[:episodes].mean()),
                "caught_episodes": float(np.mean([r["caught"] for r in results])),
                "std": float(std.mean()),
                "rounds_per_s": rounds_done / wall if wall > 0 else None,
            }
            curve.append(entry)
            if board is not None:
                for key, value in entry.items():
                    if key not in ("iteration", "timesteps") and value is not None:
                        board.add_scalar(f"search/{key}", value, rounds_done)
                board.flush()
            if best is None or scores[0] > best["score"]:
                best = {"iteration": it, "score": float(scores[0])}
                write_json_atomic(
                    {
                        **family.from_vector(attackers, cands[0]).to_json(),
                        "score": best["score"],
                        "iteration": it,
                    },
                    out / BEST_MODEL_JSON,
                )
            elite_c = cands[order]
            mean = elite_c.mean(axis=0)
            extra = noise * init_std * (1.0 - (it + 1) / iterations)
            std = np.sqrt(elite_c.var(axis=0) + extra**2)
            write_json_atomic(family.from_vector(attackers, mean).to_json(), out / MODEL_JSON)
            _write_record(out, config, curve, best, rounds_done, wall)
            bar.set_postfix(
                iteration=f"{it + 1}/{iterations}",
                mean=f"{scores[0]:.2f}",
                elite=f"{entry['elite_score']:.2f}",
            )
    finally:
        pool.close()
        bar.close()
        _close_games()
        if board is not None:
            board.close()
    return out / MODEL_JSON


def _board(out: Path, wanted: bool):
    """A TensorBoard writer into ``out/tensorboard``, or None (not wanted, or not installed)."""
    if not wanted:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(out / TENSORBOARD_DIR))


def _write_record(
    out: Path,
    config: Mapping[str, Any],
    curve: list[dict],
    best: dict | None,
    rounds_done: int,
    wall: float,
) -> None:
    write_json_atomic(
        {
            "config": dict(config),
            "timesteps_done": rounds_done,
            "steps_per_s": round(rounds_done / wall, 1) if wall > 0 else None,
            "iterations": curve,
            "best": best,
        },
        out / TRAINING_JSON,
    )
    plot_search(
        curve, out / REWARD_PLOT, f"CEM attacker {config['attacker']} vs {config['defense']}"
    )
