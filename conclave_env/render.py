"""Rendering: the scene's road (highway-env's drawing), the round's perception and the verdict.

A frame is the map (``MAP`` x ``MAP`` pixels) with a panel to its right (``PANEL`` pixels). The
map shows the vehicles (highway-env's graphics; each CAV in its participant's colour, each CIS
a square), the sensors' fields of view (translucent wedges), every participant's reported
tracks (small dots in its colour) and the defense's fused tracks (white crosses). On top:

- each participant's label: its name and trust score on a box of its status's colour
  (trusted: white, flagged: orange, rejected: dark red), and a ring of that colour around a
  flagged or rejected participant;
- ghosts, fused tracks that match no vehicle (magenta rings), and missed vehicles, seen by a
  sensor this round but absent from the fused picture (cyan rings), matched as
  ``conclave_env.env.outcome.picture_error`` counts them;
- the acting attackers (a red triangle on the participant): those whose sent report differs
  from what they sensed (a report fault or a learned action) or on whom a fault is active.

The panel gives the defense, the simulated time and round, one row per participant (colour,
name, trust, status, "attacking"), the faults and a legend. Works for every scene, since it
draws from the round's truth and the scene's road and geometry. ``rgb_array`` draws offscreen
(SDL's dummy video driver unless one is set); ``human`` shows the frame in a pygame window,
and where no display can be opened it warns once and draws offscreen.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402
from highway_env.road.graphics import RoadGraphics, WorldSurface  # noqa: E402
from highway_env.vehicle.graphics import VehicleGraphics  # noqa: E402
from highway_env.vehicle.kinematics import Vehicle  # noqa: E402

from conclave_env.config import ScenarioConfig  # noqa: E402
from conclave_env.env.outcome import MATCH_GATE_M  # noqa: E402
from conclave_env.scene.base import SceneGeometry  # noqa: E402

#: the map's side and the panel's width (pixels); a frame is (MAP, MAP + PANEL, 3)
MAP = 600
PANEL = 280
SIZE = MAP
PALETTE = [
    (66, 135, 245),
    (245, 166, 35),
    (126, 211, 33),
    (189, 16, 224),
    (80, 227, 194),
    (248, 231, 28),
    (144, 19, 254),
    (255, 105, 180),
]
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
PANEL_BG = (246, 246, 246)
#: a label's box by status, and the ring around a flagged or rejected participant
STATUS_COLOURS = {"trusted": WHITE, "flagged": (255, 150, 0), "rejected": (150, 0, 0)}
GHOST = (255, 0, 255)
MISSED = (0, 255, 255)
ATTACKER = (255, 0, 0)
RED = STATUS_COLOURS["rejected"]


def status_word(verdict) -> str:
    """trusted, flagged (flagged or distrusted) or rejected: a ParticipantVerdict in a word."""
    if verdict.status == "rejected":
        return "rejected"
    return "flagged" if verdict.flagged or verdict.status != "trusted" else "trusted"


def picture_marks(
    fused_xy: np.ndarray, truth_xy: np.ndarray, seen: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(ghost mask over the fused tracks, missed mask over the vehicles) of one round.

    The match of ``picture_error``: Hungarian, gated at MATCH_GATE_M; a ghost is a fused track
    matched to no seen vehicle and near no vehicle at all, a missed vehicle is a seen one that
    no fused track matched. The masks' counts are the round's ``ghosts`` and ``missed``.
    """
    fused_xy = np.asarray(fused_xy, float).reshape(-1, 2)
    ghost = np.zeros(len(fused_xy), dtype=bool)
    missed = np.asarray(seen, bool).copy()
    if len(fused_xy) == 0 or not missed.any():  # nothing to match: every fused track a ghost
        ghost[:] = True
        return ghost, missed
    d_all = np.linalg.norm(fused_xy[:, None, :] - truth_xy[None, :, :], axis=-1)
    cols_seen = np.flatnonzero(missed)
    d = d_all[:, cols_seen]
    rows, cols = linear_sum_assignment(np.where(d <= MATCH_GATE_M, d, 1e6))
    ok = d[rows, cols] <= MATCH_GATE_M
    matched = np.zeros(len(fused_xy), dtype=bool)
    matched[rows[ok]] = True
    missed[cols_seen[cols[ok]]] = False
    ghost = ~matched & ~(d_all <= MATCH_GATE_M).any(1)
    return ghost, missed


def acting_attackers(env) -> list[str]:
    """The participants attacking in ``env``'s last judged round (ConclaveParallelEnv).

    Those that sent something other than what they sensed (a report fault or a learned
    action) and those on whom a fault of any stage is active at the round's time.
    """
    record = env.last_round
    if record is None:
        return []
    out = []
    for name in env.possible_agents:
        sent, sensed = record.sent.get(name), record.sensing.reports.get(name)
        tampered = sent is not None and sensed is not None and not sent.equals(sensed)
        faulty = any(f.active(name, record.time) for f in env.faults)
        if tampered or faulty:
            out.append(name)
    return out


@dataclass(frozen=True)
class FrameMarks:
    """What the last frame marked, in world coordinates (for reports and tests)."""

    time: float
    ghosts: np.ndarray  # (g, 2) fused tracks matching no vehicle
    missed: np.ndarray  # (m, 2) seen vehicles absent from the fused picture
    attackers: tuple[str, ...]
    statuses: dict[str, str]  # participant -> trusted / flagged / rejected ("" before a verdict)
    labels: dict[str, tuple[int, int, int, int]]  # participant -> its label's (x, y, w, h) pixels
    clock: tuple[int, int]  # where the panel's clock line (``Renderer.time_text``) starts


class Renderer:
    """Draws frames; owns one pygame surface, the scene's road and, for "human", a window."""

    def __init__(
        self, config: ScenarioConfig, geometry: SceneGeometry, road, human: bool = False
    ) -> None:
        self.window = None
        if human:
            try:
                pygame.display.init()
                self.window = pygame.display.set_mode((MAP + PANEL, MAP))
                pygame.display.set_caption("conclave-env")
            except pygame.error as exc:
                message = f"render_mode='human': no display ({exc}); drawing offscreen"
                warnings.warn(message, stacklevel=3)
                pygame.display.quit()
        if self.window is None:
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        pygame.font.init()
        self.font = pygame.font.Font(None, 17)
        self.small = pygame.font.Font(None, 15)
        self.config = config
        self.road = road
        self.canvas = pygame.Surface((MAP + PANEL, MAP))
        self.surface = WorldSurface((MAP, MAP), 0, pygame.Surface((MAP, MAP)))
        self.surface.scaling = MAP / (2.0 * geometry.extent)
        self.surface.centering_position = [0.5, 0.5]
        self.surface.move_display_window_to(geometry.center_xy)
        self.marks: FrameMarks | None = None

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """The frame pixel (column, row) of world point (x, y)."""
        return self.surface.pos2pix(x, y)

    def draw(self, env) -> np.ndarray:
        """The frame of ``env``'s last round (before the first step: what it sensed)."""
        record = env.last_round
        if record is None:
            sensing = env.pending_round
            if sensing is None:
                raise RuntimeError("nothing to draw: the episode has no round")
            return self.frame(
                sensing,
                sensing.reports,
                None,
                time=float(sensing.window.times[-1]),
                round_index=env.round,
                faults=env.faults,
                defense=env.defense.name,
            )
        return self.frame(
            record.sensing,
            record.sent,
            record.verdict,
            time=record.time,
            round_index=record.round,
            attackers=acting_attackers(env),
            faults=env.faults,
            defense=env.defense.name,
            seen=record.seen,
        )

    def frame(
        self,
        sensing,
        reports,
        verdict,
        *,
        time: float | None = None,
        round_index: int | None = None,
        attackers: Iterable[str] = (),
        faults: Sequence = (),
        defense: str | None = None,
        seen: np.ndarray | None = None,
    ) -> np.ndarray:
        """An RGB array (MAP, MAP + PANEL, 3) of one round: map, marks, labels and panel."""
        surf = self.surface
        surf.fill(surf.GREY)
        if self.road is not None:
            RoadGraphics.display(self.road, surf)
        window = sensing.window
        last = window.last
        names = self.config.agent_names
        attackers = tuple(a for a in names if a in set(attackers))
        if time is None:
            time = float(window.times[-1])
        owner_of = {}
        for p in range(self.config.n_cavs):
            col = window.cav_index[last, p]
            if col >= 0:
                owner_of[int(col)] = p
        for j in np.flatnonzero(window.valid[last]):
            v = Vehicle(
                self.road, window.position[last, j], window.heading[last, j], window.speed[last, j]
            )
            if j in owner_of:
                v.color = PALETTE[owner_of[j] % len(PALETTE)]
            VehicleGraphics.display(v, surf, offscreen=True)
        overlay = pygame.Surface((MAP, MAP), pygame.SRCALPHA)
        wedges = pygame.Surface((MAP, MAP), pygame.SRCALPHA)
        for p in np.flatnonzero(sensing.present):  # fields of view, blended where they overlap
            wedges.fill((0, 0, 0, 0))
            x, y, h = sensing.true_pose[p]
            for spec in self.config.participants()[p].sensors:
                half = np.radians(spec.fov_deg) / 2
                r = min(spec.range_m, 60.0)
                angles = h + np.radians(spec.mount_yaw_deg) + np.linspace(-half, half, 24)
                pts = [surf.pos2pix(x, y)] + [
                    surf.pos2pix(x + r * np.cos(a), y + r * np.sin(a)) for a in angles
                ]
                pygame.draw.polygon(wedges, PALETTE[p % len(PALETTE)] + (22,), pts)
            overlay.blit(wedges, (0, 0))
        for p, name in enumerate(names):  # then reported tracks and CISs, over every wedge
            if not sensing.present[p]:
                continue
            color = PALETTE[p % len(PALETTE)]
            report = reports.get(name)
            if report is not None:
                for px, py in report.tracks.position:
                    pygame.draw.circle(overlay, color + (230,), surf.pos2pix(px, py), 3)
            if name.startswith("cis"):
                at = surf.pos2pix(*sensing.true_pose[p][:2])
                pygame.draw.rect(overlay, color + (255,), (*np.subtract(at, 5), 10, 10))
        fused = verdict.fused.position if verdict is not None else np.zeros((0, 2))
        for fx, fy in fused:
            _cross(overlay, surf.pos2pix(fx, fy), WHITE + (255,))
        surf.blit(overlay, (0, 0))
        ghosts, missed = np.zeros((0, 2)), np.zeros((0, 2))
        if verdict is not None:
            if seen is None:
                seen = sensing.detections.detected.any(axis=(0, 1)) & window.valid[-1]
            truth = window.position[-1]
            ghost_mask, missed_mask = picture_marks(fused, truth, seen)
            ghosts, missed = fused[ghost_mask], truth[missed_mask]
            for gx, gy in ghosts:
                pygame.draw.circle(surf, GHOST, surf.pos2pix(gx, gy), 9, 2)
            for mx, my in missed:
                pygame.draw.circle(surf, MISSED, surf.pos2pix(mx, my), 12, 3)
        statuses = {}
        for p, name in enumerate(names):
            pv = verdict.participants.get(name) if verdict is not None else None
            statuses[name] = status_word(pv) if pv is not None else ""
            if not sensing.present[p]:
                continue
            at = surf.pos2pix(*sensing.true_pose[p][:2])
            if statuses[name] in ("flagged", "rejected"):
                pygame.draw.circle(surf, STATUS_COLOURS[statuses[name]], at, surf.pix(4.0), 3)
        labels, taken = {}, []
        for p, name in enumerate(names):  # labels and attacker marks last: on top
            if not sensing.present[p]:
                continue
            at = surf.pos2pix(*sensing.true_pose[p][:2])
            pv = verdict.participants.get(name) if verdict is not None else None
            labels[name] = self._label(surf, at, name, pv, statuses[name], taken)
            if name in attackers:
                _triangle(surf, at, 7, ATTACKER)
        canvas = self.canvas
        canvas.blit(surf, (0, 0))
        clock = self._panel(
            canvas, time, round_index, defense, statuses, verdict, attackers, faults
        )
        self.marks = FrameMarks(
            time, ghosts.copy(), missed.copy(), attackers, statuses, labels, clock
        )
        return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(canvas), (1, 0, 2)))

    @staticmethod
    def time_text(time: float, round_index: int | None) -> str:
        """The panel's clock line: simulated time and round."""
        return f"t = {time:.1f} s" + (f"   round {round_index}" if round_index is not None else "")

    def label_image(self, name: str, pv, status: str) -> pygame.Surface:
        """A participant's label: ``name trust`` on its status's colour."""
        ink = WHITE if status == "rejected" else BLACK
        box = STATUS_COLOURS.get(status, WHITE)
        return self.small.render(f"{name} {_trust_text(pv)}", True, ink, box)

    def _label(
        self, surf, at, name: str, pv, status: str, taken: list
    ) -> tuple[int, int, int, int]:
        """Draw the label beside ``at``: the first of four places that overlaps no label in
        ``taken`` (else the first place); returns its box."""
        text = self.label_image(name, pv, status)
        w, h = text.get_size()
        boxes = []
        for dx, dy in ((10, -22), (10, 8), (-w - 10, -22), (-w - 10, 8)):
            x = min(max(at[0] + dx, 1), MAP - w - 1)
            y = min(max(at[1] + dy, 1), MAP - h - 1)
            boxes.append(pygame.Rect(x - 1, y - 1, w + 2, h + 2))
        box = next((b for b in boxes if b.collidelist(taken) < 0), boxes[0])
        taken.append(box)
        pygame.draw.rect(surf, BLACK, box)
        surf.blit(text, (box.x + 1, box.y + 1))
        return box.x + 1, box.y + 1, w, h

    def _panel(
        self, canvas, time, round_index, defense, statuses, verdict, attackers, faults
    ) -> tuple[int, int]:
        x0 = MAP
        pygame.draw.rect(canvas, PANEL_BG, (x0, 0, PANEL, MAP))
        pygame.draw.line(canvas, BLACK, (x0, 0), (x0, MAP), 1)
        y = 10
        head = f"defense: {defense}" if defense else "conclave-env"
        y = self._text(canvas, head, (x0 + 10, y), self.font)
        clock = (x0 + 10, y)
        y = self._text(canvas, self.time_text(time, round_index), clock, self.font) + 8
        for p, name in enumerate(self.config.agent_names):
            pygame.draw.rect(canvas, PALETTE[p % len(PALETTE)], (x0 + 10, y + 1, 12, 12))
            pv = verdict.participants.get(name) if verdict is not None else None
            row = f"{name:<6} {_trust_text(pv):>5}  {statuses.get(name) or 'no verdict'}"
            self._text(canvas, row, (x0 + 28, y), self.small)
            if name in attackers:
                _triangle(canvas, (x0 + 192, y + 7), 6, ATTACKER)
                self._text(canvas, "attacking", (x0 + 202, y), self.small, ATTACKER)
            y += 17
        y += 6
        for fault in faults:
            active = any(fault.active(t, time) for t in fault.target)
            line = f"{fault.fault_id} on {','.join(fault.target)} from {fault.start:g} s"
            y = self._text(canvas, line + (" (active)" if active else ""), (x0 + 10, y), self.small)
        y = max(y + 10, MAP - 9 * 18 - 28)
        y = self._text(canvas, "legend", (x0 + 10, y), self.font)
        for draw, text in self._legend():
            draw(canvas, (x0 + 20, y + 7))
            self._text(canvas, text, (x0 + 36, y), self.small)
            y += 18
        return clock

    def _legend(self):
        def wedge(c, at):
            pygame.draw.polygon(
                c, (200, 215, 240), [at, (at[0] + 9, at[1] - 6), (at[0] + 9, at[1] + 6)]
            )

        return [
            (lambda c, at: pygame.draw.rect(c, PALETTE[0], (at[0] - 7, at[1] - 3, 14, 6)), "CAV"),
            (lambda c, at: pygame.draw.rect(c, PALETTE[4], (at[0] - 5, at[1] - 5, 10, 10)), "CIS"),
            (wedge, "sensor field of view"),
            (lambda c, at: pygame.draw.circle(c, PALETTE[1], at, 3), "reported track"),
            (lambda c, at: _cross(c, at, BLACK), "fused track"),
            (lambda c, at: pygame.draw.circle(c, GHOST, at, 7, 2), "ghost (no vehicle there)"),
            (lambda c, at: pygame.draw.circle(c, MISSED, at, 7, 2), "missed vehicle"),
            (lambda c, at: _triangle(c, at, 6, ATTACKER), "attacking participant"),
            (
                lambda c, at: (
                    pygame.draw.circle(c, STATUS_COLOURS["flagged"], (at[0] - 4, at[1]), 5, 2),
                    pygame.draw.circle(c, STATUS_COLOURS["rejected"], (at[0] + 5, at[1]), 5, 2),
                ),
                "flagged / rejected",
            ),
        ]

    def _text(self, canvas, text: str, at, font, color=BLACK) -> int:
        image = font.render(text, True, color)
        canvas.blit(image, at)
        return at[1] + image.get_height() + 3

    def show(self) -> None:
        """Put the last frame in the window ("human"); without a window, nothing."""
        if self.window is None:
            return
        pygame.event.pump()
        self.window.blit(self.canvas, (0, 0))
        pygame.display.flip()

    def close(self) -> None:
        if self.window is not None:
            pygame.display.quit()
            self.window = None


def _trust_text(pv) -> str:
    if pv is None or not np.isfinite(pv.trust):
        return "-"
    return f"{pv.trust:.2f}"


def _cross(surface, at, color) -> None:
    cx, cy = at
    pygame.draw.line(surface, color, (cx - 5, cy - 5), (cx + 5, cy + 5), 2)
    pygame.draw.line(surface, color, (cx - 5, cy + 5), (cx + 5, cy - 5), 2)


def _triangle(surface, at, size: int, color) -> None:
    """A filled triangle centred on ``at`` (its centre pixel is ``color``)."""
    cx, cy = at
    pts = [(cx, cy - size), (cx - size, cy + size * 0.7), (cx + size, cy + size * 0.7)]
    pygame.draw.polygon(surface, color, pts)


class VideoWriter:
    """Frames to a GIF (Pillow) or, for a ``.mp4`` path, an MP4 (H.264 through ``ffmpeg``).

    ``add`` takes each RGB frame as it is drawn (a GIF keeps it as a 256-colour palette image,
    an MP4 streams it to ffmpeg), ``close`` finishes the file and returns its path. A context
    manager; a bad path or fps is a ConfigError naming it.
    """

    def __init__(self, path, fps: float = 4.0) -> None:
        import shutil
        import subprocess
        from pathlib import Path

        from conclave_env.errors import ConfigError

        self.path = Path(path)
        if self.path.suffix not in (".gif", ".mp4"):
            raise ConfigError("video", f"write a .gif or an .mp4, not {self.path.name!r}")
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 60:
            raise ConfigError("fps", f"must be in (0, 60], got {fps!r}")
        self.fps = float(fps)
        self.frames = 0
        self._images: list = []
        self._proc = None
        self._size = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix == ".mp4":
            self._ffmpeg = shutil.which("ffmpeg")
            if self._ffmpeg is None:
                raise ConfigError("video", "an MP4 needs ffmpeg on the PATH; write a .gif instead")
            self._popen = subprocess.Popen

    def add(self, frame: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 frame; every frame has the first one's size."""
        frame = np.ascontiguousarray(frame, np.uint8)
        if self._size is None:
            self._size = frame.shape
        elif frame.shape != self._size:
            raise ValueError(f"frame of shape {frame.shape}, the video's is {self._size}")
        self.frames += 1
        if self.path.suffix == ".gif":
            from PIL import Image

            self._images.append(Image.fromarray(frame).quantize(256))
            return
        if self._proc is None:
            import subprocess

            h, w, _ = frame.shape
            argv = [self._ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo"]
            argv += ["-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{self.fps:g}", "-i", "-"]
            argv += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p"]
            self._proc = self._popen([*argv, str(self.path)], stdin=subprocess.PIPE)
        self._proc.stdin.write(frame.tobytes())

    def close(self) -> str:
        """Finish the file; returns its path (nothing written without a frame: ValueError)."""
        if self.frames == 0:
            raise ValueError(f"{self.path}: no frames to write")
        if self._proc is not None:
            self._proc.stdin.close()
            if self._proc.wait() != 0:
                raise RuntimeError(f"ffmpeg exited with {self._proc.returncode} on {self.path}")
            self._proc = None
        elif self._images:
            first, *rest = self._images
            ms = int(round(1000 / self.fps))
            first.save(self.path, save_all=True, append_images=rest, duration=ms, loop=0)
            self._images = []
        return str(self.path)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        elif self._proc is not None:
            self._proc.kill()
            self._proc.wait()


def write_video(frames: Iterable[np.ndarray], path, fps: float = 4.0) -> str:
    """Write RGB frames as a GIF or an MP4 (by ``path``'s suffix; VideoWriter); its path."""
    with VideoWriter(path, fps) as video:
        for frame in frames:
            video.add(frame)
    return str(video.path)
