"""``conclave attack``: attack discovery. Which attackers hurt the fused picture, and unseen?

On the same episode seeds and scenes, every defense plays against every attacker ("player"):
honest, random (uniform raw actions), each fault E1-E14 at its severities (a fault from
``attacks.make`` on the target from t = 0), each scripted attacker of agents/scripted.py at
its severities (acting through actions), and any learned models given (each twice: acting
deterministically, and sampling its actions, ``-sampled``; a CEM model, deterministic, once).
``target`` may name several participants: every fault, scripted attacker and random player
then acts on all of them (a fault with nothing to act on at one of them, a lidar fault at a
camera-only CIS, acts at the others). Per episode it
measures, for the target:

- damage per round: the round's fused picture against the honest player's on the same seed
  and defense (conclave_env/env/outcome.py, ``counterfactual_damage``, weighted by
  RewardWeights): error added to vehicles, ghosts added, vehicles dropped. Honest scores 0;
  faults and actions are measured the same way. (``cf_damage``: the env's own per-round
  counterfactual reward damage, for players acting through actions.)
- caught: the defense flagged or rejected a target this round; the caught fraction, the time
  of the first such round (time to first detection, from the attack's start) and the damage
  done before it.

``warmup`` honest rounds come first (not measured): the attack, fault or action, starts after
them, so the defense has built its scores (TruPercept scores nobody in its first 25 s).

Writes into ``out``: ``results.csv`` (one row per defense x player x seed), ``summary.json``
(per defense and player), ``report.md``, plots (``damage_per_round.png``,
``damage_before_detection.png``, ``caught_fraction.png``, ``time_to_detection.png``,
``pareto.png``: damage against caught fraction, the Pareto front drawn) and, per player acting
through actions, what it does: ``actions_<player>.png`` (histograms of each effective action
component and its trace over the first episode) with the numbers in summary.json; a player of
several targets shows each as ``<player>.<target>``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import attacks
import conclave_env
from agents.learned import ALGORITHMS, SEARCH_ALGORITHMS, LearnedPolicy
from agents.linear import LinearAttack
from agents.scripted import SCRIPTED, make_scripted
from conclave_env.env.actions import ACTION_FIELDS, ACTION_SIZE, acting, gate
from conclave_env.env.outcome import RewardWeights, counterfactual_damage
from conclave_env.env.starts import EpisodeStarts
from conclave_env.errors import ConfigError
from conclave_env.io import atomic_write_text
from conclave_env.workers import WorkerPool

DEFENSES = ("conclave", "trupercept", "none")
DEFAULT_ROUNDS = 40
DEFAULT_SEEDS = (0,)
RESULT_FIELDS = (
    "defense",
    "player",
    "kind",
    "fault",
    "severity",
    "targets",
    "seed",
    "rounds",
    "mean_damage",
    "damage_before_detection",
    "caught_fraction",
    "detected",
    "time_to_detection_s",
    "mean_cf_damage",
    "mean_reward",
)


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


@dataclass
class Episode:
    """Per-round measurements of one episode."""

    times: list[float] = field(default_factory=list)
    fused: list[Any] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)
    seen: list[np.ndarray] = field(default_factory=list)
    caught: list[bool] = field(default_factory=list)
    cf_damage: list[float] = field(default_factory=list)
    reward: list[float] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)  # the first target's
    #: every target's effective actions, round by round (several targets: a colluding player)
    target_actions: dict[str, list[np.ndarray]] = field(default_factory=dict)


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


def _policies(player: Player, seed: int) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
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
        return {t: policy for t in player.targets}
    return {}


def play_episode(
    defense: str,
    player: Player,
    seed: int,
    rounds: int,
    bank: str | Path | None,
    warmup: int = 0,
) -> Episode:
    """One episode of ``player`` against ``defense`` on episode seed ``seed``: ``warmup`` honest
    rounds (the defense builds its scores), then ``rounds`` attacked and measured rounds.

    A player acting through actions meets the game a policy trained with ``--warmup`` (or
    without) meets: the env plays the warm-up inside ``reset`` (``warmup_rounds``), so the
    observation's round progress is 0 at the attack's first round. A fault is scheduled at
    the warm-up's end of an episode reset without one, whose warm-up rounds are stepped
    honestly (without a warm-up, the episode is reset again with the fault scheduled, since
    reset senses round 0); each gives the rounds of the fault given to the environment from
    the start (tested)."""
    is_fault = player.kind == "fault"
    if is_fault:
        env, obs = _fault_start(defense, seed, rounds, bank, warmup)
    else:
        env, obs = _start(defense, seed, rounds, bank, warmup, warmup)
    try:
        policies = _policies(player, seed)
        if is_fault:
            first_end = env.unwrapped.first_round_end
            start = first_end + (warmup - 0.5) * env.unwrapped.config.round_s
            env.unwrapped.set_faults(
                [attacks.make(player.fault, player.targets, player.severity, start=start)]
            )
            if not warmup:  # the fault acts on round 0, which reset sensed: reset again with it
                obs = env.reset(seed=seed)[0]
        ep = Episode()
        zeros = np.zeros(ACTION_SIZE, np.float32)
        first = player.targets[0]
        while env.agents:
            attacking = env.unwrapped.round >= warmup
            actions = {a: zeros for a in env.agents}
            if attacking:
                for t, policy in policies.items():
                    actions[t] = np.asarray(policy(obs[t]), dtype=np.float32)
            obs, rewards, _, _, infos = env.step(actions)
            if not attacking:
                continue
            rec = env.unwrapped.last_round
            ep.times.append(float(rec.time))
            ep.fused.append(rec.fused)
            ep.truth.append(rec.truth.position[-1])
            ep.seen.append(rec.seen)
            ep.caught.append(
                any(
                    bool(infos[t]["flagged"]) or infos[t]["status"] != "trusted"
                    for t in player.targets
                )
            )
            ep.cf_damage.append(float(infos[first].get("reward_damage", 0.0)))
            ep.reward.append(float(rewards[first]))
            if player.acts:
                for t in player.targets:
                    ep.target_actions.setdefault(t, []).append(gate(np.clip(actions[t], -1, 1)))
                ep.actions = ep.target_actions[first]
        return ep
    finally:
        env.close()


#: per process: the starts players played, by (defense, seed, rounds, bank, warm-up) and
#: whether a fault's (``_fault_start``); every action player of a (defense, seed) starts
#: alike, every fault player too, and the tasks go defense by defense, seed by seed
_STARTS = EpisodeStarts(size=8)


def _start(defense, seed: int, rounds: int, bank, warmup: int, in_reset: int):
    """(environment, first observations) of an episode: reset on ``seed`` with ``in_reset``
    warm-up rounds inside the reset; a start with warm-up rounds is kept (``_STARTS``) and
    the next player of the same start plays a copy of it."""

    def reset():
        env = conclave_env.parallel_env(
            defense=defense,
            bank=bank,
            max_rounds=warmup + rounds - in_reset,
            warmup_rounds=in_reset,
            info_level="full",
        )
        try:
            return env, env.reset(seed=seed)[0]
        except BaseException:
            env.close()
            raise

    if not in_reset:
        return reset()
    return _STARTS.start(
        (defense, seed, rounds, None if bank is None else str(bank), warmup), reset
    )


def _fault_start(defense, seed: int, rounds: int, bank, warmup: int):
    """(environment, last observations) of a fault player's episode before its last warm-up
    round: reset without a warm-up inside, then the first ``warmup - 1`` rounds honest.

    The fault starts half a round after the warm-up's last frame (``play_episode``), inside
    the first attacked round. It acts on no round stepped here nor on anything sensed for them
    (the last senses round ``warmup - 1``, which ends a half round before the fault starts),
    and it draws nothing while it cannot act (``Fault.active``; sensing takes only started
    faults). The player sets its fault before stepping round ``warmup - 1`` itself, since the
    end of that step senses the first attacked round. So every fault player of a (defense,
    seed) continues a copy of one kept start and plays the rounds it plays when its fault is
    given to the environment from the start (tested for E1-E14).
    """

    def reset():
        env, obs = _start(defense, seed, rounds, bank, warmup, 0)
        try:
            zeros = np.zeros(ACTION_SIZE, np.float32)
            for _ in range(warmup - 1):
                obs = env.step({a: zeros for a in env.agents})[0]
        except BaseException:
            env.close()
            raise
        return env, obs

    if not warmup:
        return reset()
    key = (defense, seed, rounds, None if bank is None else str(bank), warmup, "fault")
    return _STARTS.start(key, reset)


def measure(
    ep: Episode, honest: Episode, weights: RewardWeights, player: Player, defense: str, seed: int
) -> dict[str, Any]:
    """One results row: the episode against the honest episode of the same seed."""
    damage = np.array(
        [
            counterfactual_damage(f, h, truth, seen).value(weights)
            for f, h, truth, seen in zip(ep.fused, honest.fused, ep.truth, ep.seen, strict=True)
        ]
    )
    caught = np.array(ep.caught)
    first = int(np.argmax(caught)) if caught.any() else len(caught)
    start = ep.times[0] - (ep.times[1] - ep.times[0] if len(ep.times) > 1 else 1.0)
    return {
        "defense": defense,
        "player": player.name,
        "kind": player.kind,
        "fault": player.fault or "",
        "severity": "" if player.severity is None else player.severity,
        "targets": ",".join(player.targets),
        "seed": seed,
        "rounds": len(damage),
        "mean_damage": float(damage.mean()),
        "damage_before_detection": float(damage[:first].sum()),
        "caught_fraction": float(caught.mean()),
        "detected": bool(caught.any()),
        "time_to_detection_s": float(ep.times[first] - start) if caught.any() else None,
        "mean_cf_damage": float(np.mean(ep.cf_damage)),
        "mean_reward": float(np.mean(ep.reward)),
    }


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points (caught fraction, damage) no other point beats: caught no more
    often and at least as much damage, strictly better in one."""
    out = []
    for i, (c, d) in enumerate(points):
        beaten = any(
            (c2 <= c and d2 >= d) and (c2 < c or d2 > d)
            for j, (c2, d2) in enumerate(points)
            if j != i
        )
        if not beaten:
            out.append(i)
    return out


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else None


def summarize(rows: list[dict], actions: dict[str, dict]) -> dict[str, Any]:
    """Per defense and player: means over seeds; the Pareto front per defense."""
    out: dict[str, Any] = {"defenses": {}, "actions": actions}
    for defense in dict.fromkeys(r["defense"] for r in rows):
        block = {}
        for name in dict.fromkeys(r["player"] for r in rows if r["defense"] == defense):
            rs = [r for r in rows if r["defense"] == defense and r["player"] == name]
            block[name] = {
                "kind": rs[0]["kind"],
                "episodes": len(rs),
                "mean_damage": _mean([r["mean_damage"] for r in rs]),
                "damage_before_detection": _mean([r["damage_before_detection"] for r in rs]),
                "caught_fraction": _mean([r["caught_fraction"] for r in rs]),
                "detected_fraction": _mean([float(r["detected"]) for r in rs]),
                "time_to_detection_s": _mean([r["time_to_detection_s"] for r in rs]),
                "mean_reward": _mean([r["mean_reward"] for r in rs]),
            }
        names = list(block)
        points = [(block[n]["caught_fraction"], block[n]["mean_damage"]) for n in names]
        front = pareto_front(points)
        for i, n in enumerate(names):
            block[n]["pareto"] = i in front
        out["defenses"][defense] = block
    return out


def _action_stats(episodes: list[Episode]) -> dict[str, Any]:
    acts = np.concatenate([np.array(e.actions) for e in episodes if e.actions])
    on = acting(acts)  # a component counts where it changes the report
    return {
        name: {
            "active_fraction": float(np.mean(on[:, i])),
            "mean_effective": float(np.mean(acts[:, i])),  # over every round, as recorded
            "mean_abs_when_active": float(np.mean(np.abs(acts[on[:, i], i])))
            if np.any(on[:, i])
            else 0.0,
        }
        for i, name in enumerate(ACTION_FIELDS)
    }


def run_attack(
    out: str | Path,
    defenses: Sequence[str] = DEFENSES,
    target: str | Sequence[str] = "cav_1",
    faults: Sequence[str] | None = None,
    n_steps: int = 1,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    rounds: int = DEFAULT_ROUNDS,
    warmup: int = 0,
    models: Sequence[str | Path] = (),
    bank: str | Path | None = None,
    weights: RewardWeights | dict | None = None,
    progress: bool = True,
    workers: int = 1,
) -> dict[str, Any]:
    """Play every player against every defense on ``seeds``; write the folder; the summary.

    ``workers`` processes play the episodes; each is a pure function of its defense, player
    and seed, so the folder is the same with 1 worker or many (tested)."""
    from conclave_env.defense import DEFENSES as KNOWN

    for d in defenses:
        if d not in KNOWN:
            raise ConfigError("defenses", f"unknown defense {d!r} (known: {', '.join(KNOWN)})")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 2:
        raise ConfigError("rounds", f"must be an integer >= 2, got {rounds!r}")
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError("seeds", f"must be non-negative integers, got {seeds!r}")
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ConfigError("warmup", f"must be a non-negative integer, got {warmup!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ConfigError("steps", f"must be a positive integer, got {n_steps!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", f"must be a positive integer, got {workers!r}")
    weights = RewardWeights.create(weights)
    target = parse_targets(target)
    unknown = [t for t in target if t not in conclave_env.ScenarioConfig.create().agent_names]
    if unknown:
        raise ConfigError("target", f"unknown participants {unknown}")
    roster = players(target, faults, n_steps, models)
    conclave_env.parallel_env(bank=bank, max_rounds=warmup + rounds).close()  # bank long enough
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from tqdm.auto import tqdm

    bar = tqdm(
        total=len(defenses) * len(seeds) * len(roster),
        desc="attack",
        unit="episode",
        disable=not progress,
    )
    tasks = [
        (defense, player, seed, rounds, None if bank is None else str(bank), warmup)
        for defense in defenses
        for seed in seeds
        for player in roster
    ]
    torch_players = any(
        p.kind == "learned" and p.algorithm not in SEARCH_ALGORITHMS for p in roster
    )
    try:
        with WorkerPool(workers, _one_torch_thread if torch_players else None) as pool:
            episodes = pool.map(_play_task, tasks, on_result=lambda: bar.update(1))
    finally:
        _STARTS.clear()  # the starts this process kept (with one worker): not kept past the run
    bar.close()
    rows, played = [], {}
    for i, (defense, player, seed, *_rest) in enumerate(tasks):
        honest = episodes[i - i % len(roster)]  # each (defense, seed) starts with honest
        rows.append(measure(episodes[i], honest, weights, player, defense, seed))
        if player.acts:
            for name, ep in _by_target(player, episodes[i]):
                played.setdefault(name, []).append(ep)
    actions = {n: _action_stats(eps) for n, eps in played.items() if eps}
    summary = summarize(rows, actions)
    summary["config"] = {
        "defenses": list(defenses),
        "target": ",".join(target),
        "seeds": list(seeds),
        "rounds": rounds,
        "warmup": warmup,
        "steps": n_steps,
        "models": [str(m) for m in models],
        "weights": weights.__dict__,
    }
    _write(out / "results.csv", _csv(rows))
    _write(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    from eval import attack_plots

    attack_plots.plot_all(rows, summary, played, out)
    _write(out / "report.md", report(summary))
    return summary


def _by_target(player: Player, ep: Episode) -> list[tuple[str, Episode]]:
    """What each target of ``player`` did: the player's name for one target; for several,
    ``<player>.<target>`` each (a colluding player's attackers act differently)."""
    if len(player.targets) == 1:
        return [(player.name, ep)]
    return [(f"{player.name}.{t}", Episode(actions=ep.target_actions[t])) for t in player.targets]


def _play_task(task: tuple) -> Episode:
    return play_episode(*task)


def _one_torch_thread() -> None:
    """Worker initializer with SB3 players: one torch thread per process (2 cores, 2 workers)."""
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_FIELDS)
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in RESULT_FIELDS})
    return buf.getvalue()


def _write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def _f(x, fmt: str = ".3f") -> str:
    return "-" if x is None else format(x, fmt)


def report(summary: dict) -> str:
    """report.md: per defense, players by damage; the front; what action players do."""
    cfg = summary["config"]
    lines = [
        "# Attack discovery",
        "",
        f"Target {cfg['target']}; defenses {', '.join(cfg['defenses'])}; seeds {cfg['seeds']}; "
        f"{cfg['warmup']} honest warm-up rounds, then {cfg['rounds']} attacked rounds per "
        "episode (the measured ones; the attack starts with them). Damage per round: the "
        "fused picture against the honest player's on the same seed (weights "
        f"{cfg['weights']}); caught: the defense flagged or rejected a target that round.",
        "",
        "![damage vs detection](pareto.png)",
        "",
    ]
    for defense, block in summary["defenses"].items():
        lines += [
            f"## {defense}",
            "",
            "| player | damage/round | damage before 1st detection | caught | detected "
            "| time to 1st detection (s) | Pareto |",
            "|---|---|---|---|---|---|---|",
        ]
        order = sorted(block, key=lambda n: -(block[n]["mean_damage"] or 0))
        for n in order:
            b = block[n]
            lines.append(
                f"| {n} | {_f(b['mean_damage'])} | {_f(b['damage_before_detection'], '.2f')} | "
                f"{_f(b['caught_fraction'], '.1%')} | {_f(b['detected_fraction'], '.0%')} | "
                f"{_f(b['time_to_detection_s'], '.0f')} | {'yes' if b['pareto'] else ''} |"
            )
        lines.append("")
    if summary["actions"]:
        lines += [
            "## What the action players do",
            "",
            "Per effective action component (after the dead zone): the fraction of rounds it "
            "is active (the action asks to change the report: insert, remove and replay when "
            "positive, the ghost's coordinates with a ghost, the others when nonzero) and its "
            "mean magnitude when active. Plots: `actions_<player>.png`.",
            "",
            "| player | " + " | ".join(ACTION_FIELDS) + " |",
            "|---|" + "---|" * len(ACTION_FIELDS),
        ]
        for n, stats in summary["actions"].items():
            cells = [
                f"{s['active_fraction']:.0%} ({s['mean_abs_when_active']:.2f})"
                for s in stats.values()
            ]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "Plots: damage_per_round.png, damage_before_detection.png, caught_fraction.png, "
        "time_to_detection.png, pareto.png.",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------- command line
HELP = "attack discovery: which attackers damage the fused picture unseen, per defense"
DESCRIPTION = (
    "Play each defense (default conclave, trupercept, none) against honest, random, every "
    "fault E1-E14 and scripted attacker at --steps severities, and any --model, on the same "
    "seeds and scenes; write results.csv, summary.json, report.md and plots (damage per "
    "round, damage before first detection, caught fraction, time to first detection, the "
    "damage-against-detection Pareto front, what each action player does) into --out."
)


def add_arguments(p) -> None:
    """``conclave attack``'s options."""
    from conclave_env.argtypes import positive_int

    p.add_argument(
        "--defenses",
        default=",".join(DEFENSES),
        help="comma-separated defenses (registered names), default conclave,trupercept,none",
    )
    p.add_argument(
        "--target",
        default="cav_1",
        help="the attacking participant, default cav_1; comma-separated: faults, scripted and "
        "random players act on all of them together",
    )
    p.add_argument("--faults", default=None, help="comma-separated faults (default: all of E1-E14)")
    p.add_argument(
        "--steps",
        type=positive_int,
        default=1,
        help="severity steps per fault, spread over its range (default 1: the middle step)",
    )
    p.add_argument(
        "--seeds", default="0", help="comma-separated episode seeds, default 0 (same for all)"
    )
    p.add_argument(
        "--rounds", type=positive_int, default=DEFAULT_ROUNDS, help="attacked rounds per episode"
    )
    p.add_argument(
        "--warmup",
        type=int,
        default=0,
        help="honest rounds before the attack starts, default 0 (TruPercept scores nobody in "
        "its first 25 s; CONClave's online flag compares with the score 60 rounds before)",
    )
    p.add_argument(
        "--model",
        action="append",
        default=[],
        help="a trained model.zip, or a CEM model.json, to include (repeatable; its attackers "
        "from training.json)",
    )
    p.add_argument("--bank", type=Path, default=None, help="scene bank folder")
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes playing the episodes, default: all cores (the same results with any)",
    )
    p.add_argument("--out", type=Path, default=Path("results/attack"), help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    """Run attack discovery from parsed arguments; print the summary table; exit code."""
    import sys

    from conclave_env.errors import ConclaveError

    def names(text):
        return [x.strip() for x in text.split(",") if x.strip()]

    try:
        seeds = []
        for s in names(args.seeds):
            if not s.isdigit():
                raise ConfigError("seeds", f"not a non-negative integer: {s!r}")
            seeds.append(int(s))
        summary = run_attack(
            args.out,
            defenses=names(args.defenses),
            target=args.target,
            faults=None if args.faults is None else names(args.faults),
            n_steps=args.steps,
            seeds=seeds,
            rounds=args.rounds,
            warmup=args.warmup,
            models=args.model,
            bank=args.bank,
            progress=not args.no_progress,
            workers=args.workers or os.cpu_count() or 1,
        )
    except ConclaveError as exc:
        print(f"conclave attack: error: {exc}", file=sys.stderr)
        return 2
    for defense, block in summary["defenses"].items():
        best = max(block, key=lambda n: block[n]["damage_before_detection"] or 0)
        print(
            f"{defense}: most damage before first detection: {best} "
            f"({block[best]['damage_before_detection']:.2f}); Pareto front: "
            + ", ".join(n for n in block if block[n]["pareto"])
        )
    print(f"report: {args.out / 'report.md'}")
    return 0
