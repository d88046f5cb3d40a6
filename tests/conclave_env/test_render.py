"""What each rendered frame must show, checked on its pixels (render_mode="rgb_array")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pygame
import pytest

import attacks
import conclave_env
from conclave_env.defense.base import ParticipantVerdict
from conclave_env.env.outcome import picture_error
from conclave_env.render import (
    ATTACKER,
    GHOST,
    MAP,
    MISSED,
    PANEL,
    PANEL_BG,
    STATUS_COLOURS,
    FrameMarks,
    Renderer,
    picture_marks,
)


def colour_mask(frame: np.ndarray, colour) -> np.ndarray:
    return np.all(frame == np.array(colour, np.uint8), axis=-1)


def image_array(surface: pygame.Surface) -> np.ndarray:
    return np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2))


def crop(frame: np.ndarray, box) -> np.ndarray:
    x, y, w, h = box
    return frame[y : y + h, x : x + w]


def on_map(env, record, name: str) -> bool:
    """Whether participant ``name`` stands inside the drawn map (5 m from its edge)."""
    g = env.scene.geometry
    p = env.possible_agents.index(name)
    if not record.sensing.present[p]:
        return False
    return bool(np.all(np.abs(record.sensing.true_pose[p][:2] - g.center_xy) < g.extent - 5))


def play_until(env, condition, rounds: int) -> None:
    for _ in range(rounds):
        env.step({})
        if condition(env.last_round):
            return
    pytest.fail("the episode never reached the round the test needs")


def check_labels(renderer: Renderer, frame: np.ndarray, env) -> None:
    """Every present participant's label (name and trust on its status colour) is drawn."""
    marks = renderer.marks
    record = env.last_round
    present = [a for p, a in enumerate(env.possible_agents) if record.sensing.present[p]]
    assert set(marks.labels) == set(present)
    for name, box in marks.labels.items():
        pv = record.verdict.participants[name]
        expected = image_array(renderer.label_image(name, pv, marks.statuses[name]))
        assert np.array_equal(crop(frame, box), expected), name


def check_rings(renderer: Renderer, frame: np.ndarray, env, points, colour) -> int:
    """Each point inside the drawn map has a ring of ``colour`` around it; how many did."""
    g = env.scene.geometry
    pixels = colour_mask(frame[:, :MAP], colour)
    drawn = [xy for xy in points if np.all(np.abs(xy - g.center_xy) < g.extent - 5)]
    for xy in drawn:
        x, y = renderer.pixel(*xy)
        assert pixels[max(y - 13, 0) : y + 14, max(x - 13, 0) : x + 14].sum() >= 20, xy
    return len(drawn)


def check_clock(renderer: Renderer, frame: np.ndarray, env) -> None:
    """The panel's clock line reads the round's simulated time and index."""
    record = env.last_round
    text = renderer.font.render(renderer.time_text(record.time, record.round), True, (0, 0, 0))
    expected = pygame.Surface(text.get_size())
    expected.fill(PANEL_BG)
    expected.blit(text, (0, 0))
    x, y = renderer.marks.clock
    assert np.array_equal(crop(frame, (x, y, *text.get_size())), image_array(expected))


@pytest.fixture
def attacked(small_bank):
    fault = attacks.make("E6", target="cav_1", severity=1.0, start=0.0)  # a ghost every round
    env = conclave_env.parallel_env(
        defense="none", faults=[fault], bank=small_bank, max_rounds=30, render_mode="rgb_array"
    )
    env.reset(seed=0)
    on_map = env.possible_agents.index("cav_1")

    def inside(xy) -> bool:
        return bool(
            np.all(np.abs(xy - env.scene.geometry.center_xy) < env.scene.geometry.extent - 5)
        )

    def ready(record) -> bool:  # the attacker and a ghost inside the drawn map
        ghost, _ = picture_marks(record.fused.position, record.truth.position[-1], record.seen)
        ghosts = record.fused.position[ghost]
        return inside(record.sensing.true_pose[on_map][:2]) and any(inside(g) for g in ghosts)

    play_until(env, ready, 30)
    return env


def test_an_attacked_frame_marks_the_attacker_ghosts_labels_and_time(attacked):
    env = attacked
    frame = env.render()
    renderer = env._renderer
    marks = renderer.marks
    record = env.last_round
    assert frame.shape == (MAP, MAP + PANEL, 3) and frame.dtype == np.uint8
    assert isinstance(marks, FrameMarks) and marks.time == record.time
    # the acting attacker: its marker's colour at its position, nowhere else on the map
    assert marks.attackers == ("cav_1",)
    poses = {a: record.sensing.true_pose[p][:2] for p, a in enumerate(env.possible_agents)}
    cx, cy = renderer.pixel(*poses["cav_1"])
    assert tuple(frame[cy, cx]) == ATTACKER
    rows, cols = np.nonzero(colour_mask(frame[:, :MAP], ATTACKER))
    assert len(rows) > 20 and np.hypot(cols - cx, rows - cy).max() <= 10
    for a, xy in poses.items():
        if a != "cav_1":
            x, y = renderer.pixel(*xy)
            assert tuple(frame[y, x]) != ATTACKER, a
    # ghosts: as many as the round's error counts, each ringed in the ghost colour
    assert len(marks.ghosts) == record.error.ghosts > 0
    assert check_rings(renderer, frame, env, marks.ghosts, GHOST) >= 1
    assert len(marks.missed) == record.error.missed
    check_rings(renderer, frame, env, marks.missed, MISSED)
    check_labels(renderer, frame, env)
    check_clock(renderer, frame, env)
    # the panel: the attacker's row says so (its marker in the row, above the legend)
    panel = frame[:, MAP:]
    attacker_rows = np.nonzero(colour_mask(panel, ATTACKER))[0]
    assert attacker_rows.min() < MAP // 3


def test_an_honest_frame_marks_no_attacker_and_has_a_legend(small_bank):
    env = conclave_env.parallel_env(
        defense="conclave", bank=small_bank, max_rounds=5, render_mode="rgb_array"
    )
    env.reset(seed=0)
    before = env.render()  # before the first verdict: no label has a status yet
    assert before.shape == (MAP, MAP + PANEL, 3)
    env.step({})
    frame = env.render()
    renderer = env._renderer
    assert renderer.marks.attackers == ()
    assert not colour_mask(frame[:, :MAP], ATTACKER).any()
    panel = frame[:, MAP:]
    # the legend's symbols (low in the panel) in their colours; no attacker row above it
    legend_top = MAP // 2
    for colour in (ATTACKER, GHOST, MISSED, STATUS_COLOURS["flagged"], STATUS_COLOURS["rejected"]):
        found = np.nonzero(colour_mask(panel, colour))[0]
        assert len(found) and found.min() >= legend_top, colour
    assert (panel[legend_top:] != PANEL_BG).any(axis=-1).sum() > 1000  # the legend's text
    check_labels(renderer, frame, env)
    check_clock(renderer, frame, env)
    env.step({})
    later = env.render()
    assert not np.array_equal(
        crop(later, (*renderer.marks.clock, 150, 14)), crop(frame, (*renderer.marks.clock, 150, 14))
    )


def test_flagged_and_rejected_participants_are_ringed_and_labelled(small_bank):
    fault = attacks.make("E11", target="cav_2", severity=1, start=0.0)  # an expired token
    env = conclave_env.parallel_env(
        defense="conclave", faults=[fault], bank=small_bank, max_rounds=40, render_mode="rgb_array"
    )
    env.reset(seed=0)
    play_until(
        env,
        lambda r: r.verdict.participants["cav_2"].status == "rejected" and on_map(env, r, "cav_2"),
        40,
    )
    record = env.last_round
    other = next(a for a in env.possible_agents if a != "cav_2" and on_map(env, record, a))
    renderer = Renderer(env.config, env.scene.geometry, env.scene.road())
    # the defense's verdict, with another participant flagged too (a flag takes a long run)
    participants = dict(record.verdict.participants)
    participants[other] = ParticipantVerdict(0.12, True, "distrusted", "test")
    verdict = replace(record.verdict, participants=participants)
    frame = renderer.frame(record.sensing, record.sent, verdict, seen=record.seen)
    marks = renderer.marks
    assert marks.statuses["cav_2"] == "rejected" and marks.statuses[other] == "flagged"
    assert {marks.statuses[a] for a in env.possible_agents if a not in ("cav_2", other)} == {
        "trusted"
    }
    for name, status in (("cav_2", "rejected"), (other, "flagged")):
        p = env.possible_agents.index(name)
        x, y = renderer.pixel(*record.sensing.true_pose[p][:2])
        ring = renderer.surface.pix(4.0)
        near = colour_mask(frame, STATUS_COLOURS[status])[
            max(y - ring - 2, 0) : y + ring + 3, max(x - ring - 2, 0) : x + ring + 3
        ]
        assert near.sum() >= 20, name  # the ring around it
        label = crop(frame, marks.labels[name])
        assert colour_mask(label, STATUS_COLOURS[status]).mean() > 0.4  # the label's box
        pv = verdict.participants[name]
        assert np.array_equal(label, image_array(renderer.label_image(name, pv, status)))


def test_missed_vehicles_are_ringed(small_bank):
    """Every participant removes tracks (E5 at 1.0): seen vehicles go missing, each ringed."""
    everyone = ["cav_0", "cav_1", "cav_2", "cav_3", "cis_0", "cis_1"]
    fault = attacks.make("E5", target=everyone, severity=1.0, start=0.0)
    env = conclave_env.parallel_env(
        defense="none", faults=[fault], bank=small_bank, max_rounds=20, render_mode="rgb_array"
    )
    env.reset(seed=0)
    g = env.scene.geometry

    def missed_on_map(record) -> bool:
        _, missed = picture_marks(record.fused.position, record.truth.position[-1], record.seen)
        xy = record.truth.position[-1][missed]
        return bool(np.all(np.abs(xy - g.center_xy) < g.extent - 5, axis=1).any())

    play_until(env, missed_on_map, 20)
    frame = env.render()
    marks, record = env._renderer.marks, env.last_round
    assert len(marks.missed) == record.error.missed > 0
    assert check_rings(env._renderer, frame, env, marks.missed, MISSED) >= 1
    assert set(marks.attackers) == set(everyone)


def test_picture_marks_count_what_picture_error_counts():
    from conclave_env.defense.base import FusedTracks

    rng = np.random.default_rng(0)
    for _ in range(200):
        truth = rng.uniform(-30, 30, (rng.integers(0, 8), 2))
        seen = rng.random(len(truth)) < 0.7
        near = truth[rng.random(len(truth)) < 0.6]
        noise = rng.normal(0, 2.5, near.shape)
        fused_xy = np.concatenate([near + noise, rng.uniform(-30, 30, (rng.integers(0, 3), 2))])
        fused = FusedTracks(fused_xy, np.zeros((len(fused_xy), 2, 2)), np.zeros_like(fused_xy))
        error = picture_error(fused, truth, seen)
        ghost, missed = picture_marks(fused_xy, truth, seen)
        assert (ghost.sum(), missed.sum()) == (error.ghosts, error.missed)
        assert not (missed & ~seen).any()
