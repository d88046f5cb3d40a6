"""Equivalence pins: what seeded episodes return, per fault and per defense, on any CPU.

Speed work must keep every verdict, score, observation, reward and info of an episode. What an
episode returns is held in two parts, each the same on every x86-64 or arm64 CPU:

- **Verdicts, exactly.** Round by round, every participant's flag, status and reason, every
  termination and truncation, and every info that is not a float (round numbers, agreement
  words, ghost and missed counts, fault names, array shapes, whether a score is defined): a
  sha256 over them (``discrete``), and the rounds where a participant's verdict changes
  (``changes``, readable in a failure). None of these depends on a float's last bits: they are
  decided by thresholds that the seeded episodes on the test bank do not approach within float
  noise (``regen_equivalence.py --check`` replays them under other numpy SIMD levels and
  OpenBLAS kernels, and on the bank with its trajectories moved by 1e-12 relative, and finds
  them the same).
- **Floats, to a tolerance.** For every float the episode returns (per participant: rewards,
  trust scores, observations; over all participants: each info field), the sum and the sum of
  absolute values over the episode (``math.fsum``: exactly rounded, so independent of the order
  of summation). A test compares them with the stored values to ``RTOL`` of the absolute sum
  (plus ``ATOL``; ``SENSITIVE_RTOL`` for the few episodes that amplify a difference). numpy's
  SIMD kernels and OpenBLAS's per-CPU kernels change a float's last bits, and the fusion and
  trust filters carry such a difference on: each tolerance is a hundred times or more the
  largest difference measured (see their comments), and a change of behaviour moves these
  sums by far more.

Regenerate ``equivalence.json`` only for an intended change of behaviour:

    PYTHONPATH=. python tests/regression/regen_equivalence.py [BANK]
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

import attacks
import conclave_env

EQUIVALENCE = Path(__file__).with_name("equivalence.json")

ROUNDS = 70
#: live highway-env traffic (no bank): one shorter episode, for the live-scene fast paths
LIVE_ROUNDS = 12
SEED = 7
DEFENSES = ("conclave", "trupercept", "plain", "none")
#: the faults' middle severity step, on cav_1 (counts: the first cav_0..cav_{N-1}), from t = 0
CASES = ("fault-free", "actions") + tuple(f"E{i}" for i in range(1, 15))
LIVE = "live/conclave/E6"

#: the float sums' tolerance, relative to the sum of absolute values. Measured differences
#: (regen_equivalence.py --check): none under numpy's SSE-only loops (NPY_DISABLE_CPU_FEATURES=
#: X86_V3); below 1e-9 under OpenBLAS's Sandybridge and Prescott kernels; below 1e-8 with the
#: bank's trajectories moved by 1e-12 relative (some ten thousand times a CPU's rounding)
RTOL = 1e-6
#: the episodes whose fused tracks amplify a last-bit difference: under no trust or TruPercept,
#: E12 (packets dropped to some peers) and E13 (a peer's report replayed) make the fusion carry
#: a difference on for some 35 rounds, growing about twofold per round, before it fades. Their
#: sums move by up to 1.4e-6 between OpenBLAS kernels and 6.4e-5 with the bank moved by 1e-12
#: (by 1e-9, their ghost and missed counts change too): their floats are held to
#: ``SENSITIVE_RTOL``, their verdicts and counts exactly like every other episode's
SENSITIVE = ("none/E12", "none/E13", "trupercept/E12", "trupercept/E13")
SENSITIVE_RTOL = 1e-2
#: absolute floor for sums of values that are (nearly) all zero
ATOL = 1e-9


def case_faults(case: str) -> list:
    """The faults of one pinned case: none, or the catalogue fault at its middle severity."""
    if case in ("fault-free", "actions"):
        return []
    entry = attacks.CATALOGUE[case]
    severity = entry.steps[len(entry.steps) // 2]
    return [attacks.make(case, None if entry.severity_is_count else "cav_1", severity)]


def case_actions(env, case: str, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One round's actions of a pinned case: honest zeros, and for ``"actions"`` uniform random
    actions of cav_1 and cis_0 drawn from ``rng``."""
    actions = {}
    for a in env.agents:
        space = env.action_space(a)
        act = np.zeros(space.shape, np.float32)
        if case == "actions" and a in ("cav_1", "cis_0"):
            act = rng.uniform(space.low, space.high).astype(np.float32)
        actions[a] = act
    return actions


class _Record:
    """Accumulates one episode: a hash of its discrete values, sums of its floats."""

    def __init__(self) -> None:
        self.hash = hashlib.sha256()
        self.sums: dict[str, list[float]] = {}
        self.changes: dict[str, list] = {}
        self._last: dict[str, list] = {}

    def floats(self, key: str, values) -> None:
        arr = np.asarray(values, dtype=np.float64).ravel()
        finite = arr[np.isfinite(arr)]
        acc = self.sums.setdefault(key, [[], []])
        acc[0].append(math.fsum(finite.tolist()))
        acc[1].append(math.fsum(np.abs(finite).tolist()))

    def discrete(self, value) -> None:
        self.hash.update(json.dumps(value, sort_keys=True).encode())

    def verdict(self, rnd: int, name: str, state: list) -> None:
        if self._last.get(name) != state:
            self.changes.setdefault(name, []).append([rnd, *state])
            self._last[name] = state

    def result(self, rounds: int) -> dict:
        return {
            "rounds": rounds,
            "discrete": self.hash.hexdigest(),
            "changes": self.changes,
            "floats": {k: [math.fsum(s), math.fsum(a)] for k, (s, a) in sorted(self.sums.items())},
        }


def _float_class(x: float) -> str:
    return "f" if math.isfinite(x) else repr(x)


def _walk(rec: _Record, key: str, value):
    """Floats of ``value`` into ``rec`` under ``key``; returns its discrete skeleton."""
    if isinstance(value, dict):
        return {str(k): _walk(rec, f"{key}/{k}", v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_walk(rec, f"{key}[]", v) for v in value]
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            rec.floats(key, value)
            nonfinite = (~np.isfinite(value)).sum()
            return [value.dtype.str, list(value.shape), int(nonfinite)]
        return [value.dtype.str, list(value.shape), value.tolist()]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        rec.floats(key, value)
        return _float_class(value)
    return value


def episode_record(bank: Path | None, defense: str, case: str) -> dict:
    """One seeded episode's verdicts and float sums (see the module docstring); no bank: live."""
    scene = (
        {"bank": bank, "max_rounds": ROUNDS}
        if bank
        else {"scene": "live", "max_rounds": LIVE_ROUNDS}
    )
    env = conclave_env.parallel_env(
        defense=defense, faults=case_faults(case), info_level="full", **scene
    )
    rng = np.random.default_rng(SEED)
    rec = _Record()
    obs, infos = env.reset(seed=SEED)
    rec.discrete([_walk(rec, f"obs/{a}", o) for a, o in sorted(obs.items())])
    rec.discrete(_walk(rec, "info", list(infos.values())))
    rounds = 0
    while env.agents:
        actions = case_actions(env, case, rng)
        obs, rewards, terms, truncs, infos = env.step(actions)
        verdict = env.unwrapped.last_round.verdict
        step = [sorted(terms.items()), sorted(truncs.items())]
        for a in sorted(obs):
            step.append(_walk(rec, f"obs/{a}", obs[a]))
            step.append(_walk(rec, f"reward/{a}", float(rewards[a])))
        step.append(_walk(rec, "info", [infos[a] for a in sorted(infos)]))
        for name, p in sorted(verdict.participants.items()):
            state = [bool(p.flagged), p.status, p.reason]
            step.append([name, _walk(rec, f"trust/{name}", float(p.trust)), *state])
            rec.verdict(rounds, name, state)
        rec.discrete(step)
        rounds += 1
    env.close()
    return rec.result(rounds)


def all_records(bank: Path) -> dict[str, dict]:
    """Every (defense, case) record, keyed ``defense/case``, and the live episode's."""
    out = {f"{d}/{c}": episode_record(bank, d, c) for d in DEFENSES for c in CASES}
    out[LIVE] = episode_record(None, "conclave", "E6")
    return out


def rtol_of(key: str) -> float:
    """The float tolerance of episode ``key`` (``defense/case``)."""
    return SENSITIVE_RTOL if key in SENSITIVE else RTOL


def mismatches(got: dict, want: dict, rtol: float = RTOL, atol: float = ATOL) -> list[str]:
    """What differs between two records: every discrete part exactly, floats to the tolerance."""
    out = [
        f"{part}: {want.get(part)!r} -> {got.get(part)!r}"
        for part in ("rounds", "discrete", "changes")
        if got.get(part) != want.get(part)
    ]
    gf, wf = got["floats"], want["floats"]
    if sorted(gf) != sorted(wf):
        out.append(f"float keys: {sorted(set(gf) ^ set(wf))}")
    for key in sorted(set(gf) & set(wf)):
        (gs, ga), (ws, wa) = gf[key], wf[key]
        bound = rtol * max(wa, ga) + atol
        if abs(gs - ws) > bound or abs(ga - wa) > bound:
            out.append(f"{key}: sum {ws!r} -> {gs!r}, |sum| {wa!r} -> {ga!r}")
    return out


def noise(got: dict, want: dict) -> float:
    """The largest float difference between two records, relative to the absolute sums."""
    worst = 0.0
    for key, (ws, wa) in want["floats"].items():
        gs, ga = got["floats"][key]
        scale = max(wa, ga)
        if scale > 0:
            worst = max(worst, abs(gs - ws) / scale, abs(ga - wa) / scale)
    return worst


def load() -> dict[str, dict]:
    return json.loads(EQUIVALENCE.read_text())


def save(records: dict[str, dict]) -> None:
    """One line per record, so a regenerated file's diff shows which episodes changed."""
    lines = [
        f" {json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in sorted(records.items())
    ]
    EQUIVALENCE.write_text("{\n" + ",\n".join(lines) + "\n}\n")
