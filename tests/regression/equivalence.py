"""Equivalence pins: digests of what seeded episodes return, per fault and per defense.

Speed work (issue 12) must keep every verdict, score, observation, reward and info bitwise
identical. ``episode_digest`` plays one seeded episode and hashes, round by round, the
observations' bytes, the rewards, terminations and truncations, every info (floats by their
``repr``, so one flipped bit changes the digest), and the defense's per-participant trust, flag,
status and reason. The pins in ``equivalence.json`` were recorded on the reference code before the
fast paths; regenerate them only for an intended change of behaviour:

    PYTHONPATH=. python tests/regression/regen_equivalence.py [BANK]
"""

from __future__ import annotations

import hashlib
import json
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


def _faults(case: str) -> list:
    if case in ("fault-free", "actions"):
        return []
    entry = attacks.CATALOGUE[case]
    severity = entry.steps[len(entry.steps) // 2]
    return [attacks.make(case, None if entry.severity_is_count else "cav_1", severity)]


def _jsonable(value):
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, np.ndarray):
        return [value.dtype.str, list(value.shape), value.tobytes().hex()]
    if isinstance(value, np.generic):
        return repr(value.item())
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def episode_digest(bank: Path | None, defense: str, case: str) -> str:
    """sha256 over one seeded episode's outputs (see the module docstring); no bank: live."""
    scene = (
        {"bank": bank, "max_rounds": ROUNDS}
        if bank
        else {"scene": "live", "max_rounds": LIVE_ROUNDS}
    )
    env = conclave_env.parallel_env(
        defense=defense, faults=_faults(case), info_level="full", **scene
    )
    rng = np.random.default_rng(SEED)
    h = hashlib.sha256()
    obs, infos = env.reset(seed=SEED)
    h.update(json.dumps(_jsonable([obs, infos]), sort_keys=True).encode())
    while env.agents:
        actions = {}
        for a in env.agents:
            space = env.action_space(a)
            act = np.zeros(space.shape, np.float32)
            if case == "actions" and a in ("cav_1", "cis_0"):
                act = rng.uniform(space.low, space.high).astype(np.float32)
            actions[a] = act
        obs, rewards, terms, truncs, infos = env.step(actions)
        verdict = env.unwrapped.last_round.verdict
        scores = {
            name: [repr(p.trust), p.flagged, p.status, p.reason]
            for name, p in sorted(verdict.participants.items())
        }
        h.update(
            json.dumps(
                _jsonable([obs, rewards, terms, truncs, infos, scores]), sort_keys=True
            ).encode()
        )
    env.close()
    return h.hexdigest()


def all_digests(bank: Path) -> dict[str, str]:
    """Every (defense, case) digest, keyed ``defense/case``."""
    digests = {f"{d}/{c}": episode_digest(bank, d, c) for d in DEFENSES for c in CASES}
    digests["live/conclave/E6"] = episode_digest(None, "conclave", "E6")
    return digests


def load() -> dict[str, str]:
    return json.loads(EQUIVALENCE.read_text())
