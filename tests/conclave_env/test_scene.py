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


@pytest.mark.slow
def test_fast_road_decides_like_highway_env():
    from conclave_env.scene.highway import _TrafficEnv
    from conclave_env.scene.truth import FrameTable

    def run(fast: bool):
        old = _TrafficEnv.fast_road
        _TrafficEnv.fast_road = fast
        try:
            scene = LiveScene(4, 5)
            return FrameTable.stack([scene.reset(3)] + [scene.advance(5) for _ in range(60)])
        finally:
            _TrafficEnv.fast_road = old

    assert run(True).equals(run(False))


def test_fast_road_searches_answer_like_highway_env():
    """Closest lane and neighbours, at random positions and headings over the whole map."""
    from highway_env.road.road import Road, RoadNetwork

    from conclave_env.scene.highway import LiveScene

    scene = LiveScene(4, 5)
    scene.reset(5)
    for _ in range(10):
        scene.advance(5)
    road = scene.highway_env.road
    rng = np.random.default_rng(0)
    points = rng.uniform(-110, 110, (3000, 2))
    points[:1000] = rng.uniform(-25, 25, (1000, 2))  # the junction, where lanes overlap
    for xy in points:
        heading = float(rng.uniform(-np.pi, np.pi))
        for h in (heading, None):
            assert road.network.get_closest_lane_index(xy, h) == RoadNetwork.get_closest_lane_index(
                road.network, xy, h
            )
    graph = road.network.graph
    lanes = [(a, b, k) for a, to in graph.items() for b, g in to.items() for k in range(len(g))]
    for _ in range(4):  # vehicles at several moments, against every lane (on and near it)
        scene.advance(5)
        for vehicle in road.vehicles:
            for lane_index in lanes:
                want = Road.neighbour_vehicles(road, vehicle, lane_index)
                assert road.neighbour_vehicles(vehicle, lane_index) == want


@pytest.mark.parametrize("kind", ["bank", "live"])
def test_scene_index_past_the_last_scene_is_refused_alike(small_bank, kind):
    import conclave_env
    from conclave_env.errors import ConfigError

    env = conclave_env.parallel_env(scene=kind, bank=small_bank, max_rounds=3)
    last = env.unwrapped.scene.scenes - 1
    assert last == (1 if kind == "bank" else 2**31 - 2)
    env.reset(seed=0, options={"scene_index": last})
    for bad in (last + 1, -1, 1.5):
        with pytest.raises(ConfigError) as err:
            env.reset(seed=0, options={"scene_index": bad})
        assert err.value.field == "options.scene_index"


def test_bank_key_covers_what_shapes_the_recording():
    import dataclasses

    from conclave_env.scene import bank as bank_module
    from conclave_env.scene.bank import BankSpec

    spec = BankSpec()
    changed = [
        dataclasses.replace(spec, scene="roundabout"),
        dataclasses.replace(spec, spawn_probability=0.3),
        dataclasses.replace(spec, highway_env="0.0.1"),
        dataclasses.replace(spec, max_vehicles=20),
        dataclasses.replace(spec, base_seed=1),
    ]
    keys = {spec.key()} | {s.key() for s in changed}
    assert len(keys) == len(changed) + 1
    assert spec.key() == BankSpec().key()  # stable for equal specs
    old, before = bank_module.traffic_constants, spec.key()
    try:  # a traffic constant of the live scene changes the key too
        bank_module.traffic_constants = lambda: {**old(), "stall_limit_s": 6}
        assert BankSpec().key() != before
    finally:
        bank_module.traffic_constants = old


def test_env_and_renderer_take_geometry_from_the_scene(small_bank):
    import conclave_env
    from conclave_env import render
    from conclave_env.env import parallel
    from conclave_env.scene.base import SceneGeometry

    assert "_TrafficEnv" not in vars(render) and "INTERSECTION" not in vars(parallel)
    env = conclave_env.parallel_env(bank=small_bank, max_rounds=3, render_mode="rgb_array")
    assert env.unwrapped.scene.geometry == SceneGeometry((0.0, 0.0), 20.0, 75.0)
    env.reset(seed=0)
    wide = env.render()
    env.close()
    env.unwrapped.scene.geometry = SceneGeometry((0.0, 0.0), 20.0, 150.0)  # zoom out
    env.reset(seed=0)
    assert env.render().shape == wide.shape and not np.array_equal(env.render(), wide)
