"""Adaptive attack policies: a linear map from what the defense publishes to the raw action.

The open-loop family (agents/linear.py) reads only the round progress, so an attack that backs
off when its own trust score rises, or stops while it is flagged, lies outside it. Every
agent's observation holds what the defense publishes about every participant: its trust score
and whether it is flagged or rejected (conclave_env/env/observation.py), and the agent's own
last effective action. An ``AdaptiveAttack`` reads, for each attacker, six features from its
observation vector alone:

| feature | observation entries |
|---|---|
| 1 (bias) | |
| round progress | index 4 |
| own score | index 5 + i (i: the attacker's place among the participants) |
| own score minus the mean of the others' published scores | 5 : 5+P (zeros left out) |
| own flag | index 5 + P + i |
| fraction of the others flagged | 5+P : 5+2P |

and sends ``clip(weights @ features + echo * last_action, -1, 1)``: ``weights`` (10 x 6) and
``echo`` (10, how much of each of its own last effective action components it repeats), 70
numbers per attacker. All zeros is the honest policy, so a search started at zero starts
honest, and the env's dead-zone gate applies as for every policy. The policy keeps no state:
its action is a function of the observation vector (tested), so it sees nothing the
observation does not hold (no infos, no ground truth).

Saved as JSON (``model.json``, the search's file): ``{"algorithm": "CEM", "family":
"adaptive", "fields": [...], "features": [...], "participants": [...], "attackers": {name:
{"weights": [[...] x 10], "echo": [...]}}}``. ``LinearAttack.load`` reads it too (it hands a
file of this family to ``AdaptiveAttack.from_json``), so the campaign, attack discovery and
the evaluation play it as they play a linear attack.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from agents.families import register_family
from conclave_env.config import ScenarioConfig
from conclave_env.env.actions import ACTION_FIELDS, ACTION_SIZE
from conclave_env.env.observation import TRACK_FEATURES
from conclave_env.errors import ConfigError

FAMILY = "adaptive"
FEATURES = ("bias", "progress", "own_score", "score_vs_fleet", "own_flag", "others_flagged")
N_FEATURES = len(FEATURES)
PROGRESS_INDEX = 4
TRUST_START = 5


def default_participants() -> tuple[str, ...]:
    """The default scenario's participants, in the observation's order."""
    return tuple(ScenarioConfig.create().agent_names)


def features(observation: np.ndarray, index: int, n_participants: int) -> np.ndarray:
    """The six features of the participant at ``index`` from its observation vector alone."""
    obs = np.asarray(observation, dtype=np.float64)
    p = n_participants
    scores = obs[TRUST_START : TRUST_START + p]
    flags = obs[TRUST_START + p : TRUST_START + 2 * p]
    others = np.delete(np.arange(p), index)
    published = others[scores[others] != 0.0]  # 0: the defense publishes no score for it
    own = scores[index]
    relative = own - float(scores[published].mean()) if len(published) and own != 0.0 else 0.0
    return np.array(
        [
            1.0,
            obs[PROGRESS_INDEX],
            own,
            relative,
            flags[index],
            float(flags[others].mean()) if len(others) else 0.0,
        ]
    )


def last_action(observation: np.ndarray, n_participants: int) -> np.ndarray:
    """The agent's own last effective action, found from the vector's length (the optional
    one-hot agent index follows it)."""
    obs = np.asarray(observation, dtype=np.float64)
    rest = len(obs) - TRUST_START - 2 * n_participants - ACTION_SIZE
    end = len(obs) if rest % (2 * TRACK_FEATURES) == 0 else len(obs) - n_participants
    return obs[end - ACTION_SIZE : end]


@register_family(FAMILY)
@dataclass(frozen=True)
class AdaptiveAttack:
    """Per attacker: raw action ``weights @ features(obs) + echo * last_action(obs)``."""

    attackers: tuple[str, ...]
    weights: np.ndarray  # (A, 10, 6)
    echo: np.ndarray  # (A, 10)
    participants: tuple[str, ...] = field(default_factory=default_participants)

    #: parameters per attacker (the search's vector holds this many per attacker)
    PER_ATTACKER = ACTION_SIZE * N_FEATURES + ACTION_SIZE

    def __post_init__(self) -> None:
        a = len(self.attackers)
        for name, shape in (("weights", (a, ACTION_SIZE, N_FEATURES)), ("echo", (a, ACTION_SIZE))):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape or not np.isfinite(value).all():
                raise ConfigError(name, f"must be finite, shape {shape}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "participants", tuple(self.participants))
        missing = [x for x in self.attackers if x not in self.participants]
        if missing:
            raise ConfigError("attackers", f"{missing} are not among {self.participants}")

    @staticmethod
    def from_vector(attackers: Sequence[str], vector: np.ndarray) -> AdaptiveAttack:
        """From a flat parameter vector: per attacker, the weights row by row, then echo."""
        n = len(attackers)
        v = np.asarray(vector, dtype=np.float64).reshape(n, AdaptiveAttack.PER_ATTACKER)
        w = v[:, : ACTION_SIZE * N_FEATURES].reshape(n, ACTION_SIZE, N_FEATURES)
        return AdaptiveAttack(tuple(attackers), w, v[:, ACTION_SIZE * N_FEATURES :])

    def vector(self) -> np.ndarray:
        """The flat parameter vector (the inverse of ``from_vector``)."""
        n = len(self.attackers)
        return np.concatenate([self.weights.reshape(n, -1), self.echo], axis=1).reshape(-1)

    def raw(self, attacker: str, observation: np.ndarray) -> np.ndarray:
        """The raw action of ``attacker`` given its observation vector (float32)."""
        i = self.attackers.index(attacker)
        p = len(self.participants)
        x = features(observation, self.participants.index(attacker), p)
        out = self.weights[i] @ x + self.echo[i] * last_action(observation, p)
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def policy(self, attacker: str):
        """``policy(observation) -> raw action`` for one attacker."""
        if attacker not in self.attackers:
            raise ConfigError("attacker", f"{attacker!r} is not in the policy {self.attackers}")

        def act(observation: np.ndarray) -> np.ndarray:
            return self.raw(attacker, observation)

        return act

    def to_json(self) -> dict:
        """The JSON form saved as ``model.json``."""
        return {
            "algorithm": "CEM",
            "family": FAMILY,
            "fields": list(ACTION_FIELDS),
            "features": list(FEATURES),
            "participants": list(self.participants),
            "attackers": {
                a: {"weights": self.weights[i].tolist(), "echo": self.echo[i].tolist()}
                for i, a in enumerate(self.attackers)
            },
        }

    @staticmethod
    def from_json(data: Mapping) -> AdaptiveAttack:
        """Parse the JSON form; ConfigError naming what is wrong."""
        if not isinstance(data, Mapping) or data.get("family") != FAMILY:
            raise ConfigError("model", "not an adaptive attack")
        if data.get("fields") != list(ACTION_FIELDS):
            raise ConfigError("model.fields", "not this action schema")
        if data.get("features") != list(FEATURES):
            raise ConfigError("model.features", f"must be {list(FEATURES)}")
        participants = data.get("participants")
        if not isinstance(participants, list) or not all(isinstance(p, str) for p in participants):
            raise ConfigError("model.participants", "must list the participants' names")
        entries = data.get("attackers")
        if not isinstance(entries, Mapping) or not entries:
            raise ConfigError("model.attackers", "must map attacker names to parameters")
        try:
            w = np.array([[list(map(float, r)) for r in e["weights"]] for e in entries.values()])
            echo = np.array([list(map(float, e["echo"])) for e in entries.values()])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError("model.attackers", f"unreadable parameters: {exc}") from None
        return AdaptiveAttack(tuple(entries), w, echo, tuple(participants))


__all__ = ["FAMILY", "FEATURES", "AdaptiveAttack", "features", "last_action"]
