"""Continuous traffic: highway-env spawns and removes vehicles, CAVs persist and re-enter."""

from __future__ import annotations

import numpy as np
import pytest

from conclave_env.scene.bank import SceneBank
from conclave_env.scene.highway import LiveScene


def check_traffic(table, n_cavs: int, duration_s: float) -> None:
    present = table.ids >= 0
    assert present.sum(axis=1).min() > n_cavs  # never empty, never just the CAVs
    assert np.all(table.cav_ids >= 0)  # CAVs persist the whole time
    # highway-env's own vehicles come and go
    first = set(table.ids[0][present[0]].tolist())
    last = set(table.ids[-1][present[-1]].tolist())
    assert (last - first) and (first - last - set(range(n_cavs)))
    assert table.ids.max() > 2 * present.sum(axis=1).max()
    # every CAV crossed the junction and re-entered at least once in a long scene
    if duration_s >= 120:
        for slot in range(n_cavs):
            col = (table.ids == slot).argmax(axis=1)
            xy = table.position[np.arange(len(table)), col]
            step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
            jumps = step > 20  # driving moves ~2 m a frame; a re-entry jumps to another approach
            assert jumps.any(), f"cav {slot} never re-entered"


def test_bank_traffic_is_continuous(small_bank):
    bank = SceneBank(small_bank)
    for k in range(bank.spec.scenes):
        check_traffic(bank.scene(k), bank.spec.n_cavs, bank.spec.duration_s)


@pytest.mark.slow
def test_live_traffic_600s():
    scene = LiveScene(4, 5)
    frames = [scene.reset(11)] + [scene.advance(5) for _ in range(600)]
    from conclave_env.scene.truth import FrameTable

    check_traffic(FrameTable.stack(frames), 4, 600.0)


def test_fast_regulation_decides_like_highway_env():
    from conclave_env.scene.highway import _TrafficEnv
    from conclave_env.scene.truth import FrameTable

    def run(fast: bool):
        old = _TrafficEnv.fast_regulation
        _TrafficEnv.fast_regulation = fast
        try:
            scene = LiveScene(4, 5)
            return FrameTable.stack([scene.reset(3)] + [scene.advance(5) for _ in range(60)])
        finally:
            _TrafficEnv.fast_regulation = old

    assert run(True).equals(run(False))
