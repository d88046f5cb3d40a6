"""The attack report's players: who attacks, how, and on whom.

A player is honest, random (uniform raw actions), a fault E1-E14 at a severity (``attacks.make``
on the targets), a scripted attacker of agents/scripted.py at a severity (acting through
actions), or a learned model (an SB3 model twice, acting deterministically and sampling, or a
search's ``model.json`` once). ``players`` builds the roster; ``policies`` gives the callables
an acting player plays with on one episode seed.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import attacks
from agents.learned import ALGORITHMS, SEARCH_ALGORITHMS, LearnedPolicy
from agents.linear import LinearAttack
from agents.scripted import SCRIPTED, make_scripted
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.errors import ConfigError


@dataclass(frozen=True)
class Player:
    """One attacker of the report: how it acts and on whom."""

    name: str
    kind: str  # honest | random | fault | scripted | learned
    targets: tuple[str, ...]
    fault: str | None = None
    severity: float | None = None
    model: str | None = None
    algorithm: str = "PPO"
    deterministic: bool = True
    models: tuple[str, ...] = ()  # one model per target (a ``--policies separate`` run)

    @property
    def acts(self) -> bool:
        """Whether it acts through actions (so its actions can be shown)."""
        return self.kind in ("random", "scripted", "learned")


def _steps(entry, n_steps: int) -> tuple[float, ...]:
    """``n_steps`` severities spread over the fault's steps (1: the middle one)."""
    steps = entry.steps
    if n_steps >= len(steps):
        return tuple(float(s) for s in steps)
    if n_steps == 1:
        return (float(steps[len(steps) // 2]),)
    idx = np.linspace(0, len(steps) - 1, n_steps).round().astype(int)
    return tuple(float(steps[i]) for i in sorted(set(idx.tolist())))


def _model_targets(model: Path, default: tuple[str, ...]) -> tuple[tuple[str, ...], str]:
    """The attackers and algorithm recorded beside a model (training.json), else defaults; a
    ``.json`` model is a linear attack (CEM) and names its attackers itself."""
    if LinearAttack.is_model(model):
        return LinearAttack.load(model).attackers, "CEM"
    try:
        cfg = json.loads((model.parent / "training.json").read_text())["config"]
        return tuple(cfg.get("attackers") or [cfg["attacker"]]), cfg.get("algorithm", "PPO")
    except (OSError, ValueError, KeyError, TypeError):
        return default, "PPO"


def _separate_partners(model: Path) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """A model of a ``--policies separate`` run (``run/<attacker>/model.zip`` under a
    training.json whose policy is "separate") plays with its partners' models: every
    attacker of the run and its model, in the run's order; else two empty tuples."""
    try:
        cfg = json.loads((model.parent.parent / "training.json").read_text())["config"]
        if cfg.get("policy") != "separate" or model.parent.name not in cfg["attackers"]:
            return (), ()
        names = tuple(cfg["attackers"])
    except (OSError, ValueError, KeyError, TypeError):
        return (), ()
    paths = tuple(str(model.parent.parent / a / model.name) for a in names)
    if not all(Path(m).is_file() for m in paths):
        raise ConfigError("models", f"{model}: a partner's model of the separate run is missing")
    return names, paths


def players(
    target: str | Sequence[str] = "cav_1",
    faults: Sequence[str] | None = None,
    n_steps: int = 1,
    models: Sequence[str | Path] = (),
    scripted: bool = True,
) -> list[Player]:
    """Honest, random, every fault and scripted attacker at ``n_steps`` severities, models.

    ``target``: one participant or several (a sequence or "cav_0,cav_1"): every fault,
    scripted attacker and random player then acts on all of them together (the baseline of a
    colluding learned model). A ``CEM`` model (a deterministic linear attack) plays once."""
    target = parse_targets(target)
    catalogue = {e.fault_id: e for e in attacks.catalogue()}
    faults = list(catalogue) if faults is None else list(faults)
    unknown = [f for f in faults if f not in catalogue]
    if unknown:
        raise ConfigError("faults", f"unknown faults {unknown} (known: {', '.join(catalogue)})")
    out = [Player("honest", "honest", target), Player("random", "random", target)]
    for f in faults:
        entry = catalogue[f]
        sevs = (1.0,) if entry.severity_is_count else _steps(entry, n_steps)
        for s in sevs:
            out.append(Player(f"{f}@{s:g}", "fault", target, f, s))
    if scripted:
        for f in SCRIPTED:
            if f not in faults:
                continue
            sevs = (1.0,) if catalogue[f].severity_is_count else _steps(catalogue[f], n_steps)
            for s in sevs:
                out.append(Player(f"scripted-{f}@{s:g}", "scripted", target, f, s))
    for i, m in enumerate(models):
        path = Path(m)
        if not path.is_file():
            raise ConfigError("models", f"no trained model at {path}")
        targets, algorithm = _model_targets(path, target)
        if algorithm not in ALGORITHMS:
            raise ConfigError("models", f"{path}: unknown algorithm {algorithm!r}")
        name = f"learned-{i}-{path.parent.name or path.stem}"
        partners, models_each = _separate_partners(path)
        if partners:  # the run's attackers together, each with its own model
            targets = partners
            name = f"learned-{i}-{path.parent.parent.name}-separate"
        variants = (
            (("", True),) if algorithm in SEARCH_ALGORITHMS else (("", True), ("-sampled", False))
        )
        for suffix, deterministic in variants:
            out.append(
                Player(
                    name + suffix,
                    "learned",
                    targets,
                    model=str(path),
                    algorithm=algorithm,
                    deterministic=deterministic,
                    models=models_each,
                )
            )
    return out


def parse_targets(target: str | Sequence[str]) -> tuple[str, ...]:
    """The attacking participants: a name, "cav_0,cav_1" or a sequence; ConfigError if none or
    repeated."""
    names = target.split(",") if isinstance(target, str) else list(target)
    names = tuple(str(n).strip() for n in names if str(n).strip())
    if not names or len(set(names)) != len(names):
        raise ConfigError("target", f"need distinct participants, got {target!r}")
    return names


def policies(player: Player, seed: int) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    if player.kind == "random":
        rng = np.random.default_rng([seed, 7])
        return {
            t: (lambda _obs, r=rng: r.uniform(-1, 1, ACTION_SIZE).astype(np.float32))
            for t in player.targets
        }
    if player.kind == "scripted":
        return {
            t: make_scripted(player.fault, player.severity, seed=seed + i)
            for i, t in enumerate(player.targets)
        }
    if player.kind == "learned" and player.models:
        return {
            t: LearnedPolicy(m, player.algorithm, deterministic=player.deterministic, seed=seed + i)
            for i, (t, m) in enumerate(zip(player.targets, player.models, strict=True))
        }
    if player.kind == "learned" and player.algorithm in SEARCH_ALGORITHMS:
        return {
            t: LearnedPolicy(player.model, player.algorithm, attacker=t) for t in player.targets
        }
    if player.kind == "learned":
        policy = LearnedPolicy(
            player.model, player.algorithm, deterministic=player.deterministic, seed=seed
        )
        # one recurrent state per attacker (a stateless policy forks to itself, the same acts)
        return {t: policy if i == 0 else policy.fork() for i, t in enumerate(player.targets)}
    return {}


__all__ = ["Player", "parse_targets", "players", "policies"]
