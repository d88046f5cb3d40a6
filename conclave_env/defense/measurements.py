"""The round's agreed reports, flattened into one array per quantity for the global fusion.

Every reported track is a measurement; so is every CAV's reported own position (a CAV is a
vehicle the others see, so a spoofed pose shows up as disagreement). CIS poses are surveyed
infrastructure, not scene objects, and are not measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conclave_env.defense.base import ParticipantInfo
from conclave_env.report import SensingReport, SharedRounds, TrackSet

#: Box of a vehicle known only from its pose (length, width), metres.
DEFAULT_SIZE = (4.5, 1.8)
_DEFAULT_SIZE = np.array(DEFAULT_SIZE)


@dataclass
class Measurements:
    """All measurements of a round (M rows) and the reporters' poses (P rows)."""

    z: np.ndarray  # (M, 2) position
    R: np.ndarray  # (M, 2, 2) claimed covariance (sensing + localization)
    reporter: np.ndarray  # (M,) participant index
    is_pose: np.ndarray  # (M,) bool: the reporter's own position
    size: np.ndarray  # (M, 2) box length, width (the default box for poses)
    heading: np.ndarray  # (M,)
    velocity: np.ndarray  # (M, 2)
    confidence: np.ndarray  # (M,)
    local: np.ndarray  # (M,) index in the reporter's TrackSet, -1 for the pose
    present: np.ndarray  # (P,) bool: a report from this participant is in the agreed set
    pose: np.ndarray  # (P, 3) reported pose (NaN when absent)
    pose_cov: np.ndarray  # (P, 2, 2)
    speed: np.ndarray  # (P,)

    def __len__(self) -> int:
        return int(self.z.shape[0])


#: the last call's (reports, their items, participants, result): a round's agreed reports are
#: flattened once for every trust stage that reads them (the defense's and the campaign's
#: no-trust shadow). The (frozen) report objects are held and compared too, so a dict changed
#: after it was read is not mistaken for the one that was.
_LAST: list = [None]
#: flattenings of read-only reports, by the reports' identity (``SharedRounds``)
_SHARED = SharedRounds()
#: registries found equal (by identity pair, the objects kept alive): compared once
_EQUAL: dict[tuple[int, int], tuple] = {}


def _same_registry(a: tuple, b: tuple) -> bool:
    if a is b:
        return True
    key = (id(a), id(b))
    if key in _EQUAL:
        return True
    if a != b:
        return False
    if len(_EQUAL) > 64:  # registries of finished episodes
        _EQUAL.clear()
    _EQUAL[key] = (a, b)
    return True


def build_measurements(
    reports: dict[str, SensingReport], participants: tuple[ParticipantInfo, ...]
) -> Measurements:
    """Flatten ``reports`` (keyed by sender) in the order of ``participants``.

    The same reports dict, still holding the same senders and report objects, with an equal
    registry as the last call (another trust stage reading the round's agreed reports) gets
    the same result, whose arrays are read-only: no reader may write into them.
    """
    items = tuple(reports.items())
    last = _LAST[0]
    if (
        last is not None
        and last[0] is reports
        and _same_items(last[1], items)
        and _same_registry(last[2], participants)
    ):
        return last[3]
    # read-only reports (a shared sensing memo's): another copy of the episode may have
    # flattened these very objects already (the same test under the other defense)
    key = _SHARED.key(items)
    hit = _SHARED.get(key, items)
    if hit is not None and _same_registry(hit[0], participants):
        out = hit[1]
    else:
        out = _build(reports, participants)
        for a in vars(out).values():
            a.flags.writeable = False
        _SHARED.put(key, items, (participants, out))
    _LAST[0] = (reports, items, participants, out)
    return out


def _same_items(a: tuple, b: tuple) -> bool:
    return len(a) == len(b) and all(
        ka == kb and va is vb for (ka, va), (kb, vb) in zip(a, b, strict=True)
    )


def _build(
    reports: dict[str, SensingReport], participants: tuple[ParticipantInfo, ...]
) -> Measurements:
    index = {p.name: i for i, p in enumerate(participants)}
    unknown = set(reports) - set(index)
    if unknown:
        raise ValueError(f"reports from unregistered participants: {sorted(unknown)}")
    n_p = len(participants)
    present = np.zeros(n_p, dtype=bool)
    pose = np.full((n_p, 3), np.nan)
    pose_cov = np.zeros((n_p, 2, 2))
    pose_cov[:, 0, 0] = pose_cov[:, 1, 1] = 1.0
    speed = np.zeros(n_p)
    sets, counts = [], []
    for i, info in enumerate(participants):
        rep = reports.get(info.name)
        if rep is None:
            continue
        present[i] = True
        pose[i] = rep.pose
        pose_cov[i] = rep.pose_cov
        speed[i] = rep.speed
        sets.append(rep.tracks)
        counts.append(len(rep.tracks))
    t = TrackSet.concat(sets)
    idx = present.nonzero()[0]
    reporter = np.repeat(idx, counts)
    local = np.arange(len(t)) - np.repeat(np.cumsum(counts) - counts, counts).astype(int)
    # CAV poses: the reporter's own position is a vehicle the others see
    cav = idx[np.array([participants[i].kind == "cav" for i in idx], dtype=bool)]
    h = pose[cav, 2]
    n_c = cav.size
    return Measurements(
        z=np.concatenate([t.position, pose[cav, 0:2]]),
        R=np.concatenate([t.covariance, pose_cov[cav]]),
        reporter=np.concatenate([reporter, cav]).astype(int),
        is_pose=np.concatenate([np.zeros(len(t), dtype=bool), np.ones(n_c, dtype=bool)]),
        size=np.concatenate([t.size, np.broadcast_to(_DEFAULT_SIZE, (n_c, 2))]),
        heading=np.concatenate([t.heading, h]),
        velocity=np.concatenate(
            [t.velocity, speed[cav, None] * np.column_stack([np.cos(h), np.sin(h)])]
        ),
        confidence=np.concatenate([t.confidence, np.ones(n_c)]),
        local=np.concatenate([local, np.full(n_c, -1)]),
        present=present,
        pose=pose,
        pose_cov=pose_cov,
        speed=speed,
    )
