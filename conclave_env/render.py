"""Rendering: the scene's road (highway-env's drawing) plus the round's perception.

Drawn with pygame (highway-env's own road and vehicle graphics): sensor fields of view
(translucent wedges), each participant's reported tracks (small dots in its colour), the
defense's fused tracks (white crosses), and flagged or rejected participants outlined in red.
Works for every scene, since it draws from the round's truth and the scene's road and geometry.
``rgb_array`` draws offscreen (SDL's dummy video driver unless one is set); ``human`` shows the
frame in a pygame window, and where no display can be opened it warns once and draws offscreen.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402
from highway_env.road.graphics import RoadGraphics, WorldSurface  # noqa: E402
from highway_env.vehicle.graphics import VehicleGraphics  # noqa: E402
from highway_env.vehicle.kinematics import Vehicle  # noqa: E402

from conclave_env.config import ScenarioConfig  # noqa: E402
from conclave_env.scene.base import SceneGeometry  # noqa: E402

SIZE = 600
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
RED = (230, 30, 30)


class Renderer:
    """Draws frames; owns one pygame surface, the scene's road and, for "human", a window."""

    def __init__(
        self, config: ScenarioConfig, geometry: SceneGeometry, road, human: bool = False
    ) -> None:
        self.window = None
        if human:
            try:
                pygame.display.init()
                self.window = pygame.display.set_mode((SIZE, SIZE))
                pygame.display.set_caption("conclave-env")
            except pygame.error as exc:
                message = f"render_mode='human': no display ({exc}); drawing offscreen"
                warnings.warn(message, stacklevel=3)
                pygame.display.quit()
        if self.window is None:
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        pygame.init()
        self.config = config
        self.road = road
        self.surface = WorldSurface((SIZE, SIZE), 0, pygame.Surface((SIZE, SIZE)))
        self.surface.scaling = SIZE / (2.0 * geometry.extent)
        self.surface.centering_position = [0.5, 0.5]
        self.surface.move_display_window_to(geometry.center_xy)

    def frame(self, sensing, reports, verdict) -> np.ndarray:
        """An RGB array (H, W, 3) of the last round."""
        surf = self.surface
        surf.fill(surf.GREY)
        if self.road is not None:
            RoadGraphics.display(self.road, surf)
        window = sensing.window
        last = window.last
        names = self.config.agent_names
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
        overlay = pygame.Surface((SIZE, SIZE), pygame.SRCALPHA)
        for p, name in enumerate(names):
            if not sensing.present[p]:
                continue
            color = PALETTE[p % len(PALETTE)]
            x, y, h = sensing.true_pose[p]
            for spec in self.config.participants()[p].sensors:
                half = np.radians(spec.fov_deg) / 2
                r = min(spec.range_m, 60.0)
                angles = h + np.radians(spec.mount_yaw_deg) + np.linspace(-half, half, 24)
                pts = [surf.pos2pix(x, y)] + [
                    surf.pos2pix(x + r * np.cos(a), y + r * np.sin(a)) for a in angles
                ]
                pygame.draw.polygon(overlay, color + (28,), pts)
            report = reports.get(name)
            if report is not None:
                for px, py in report.tracks.position:
                    pygame.draw.circle(overlay, color + (230,), surf.pos2pix(px, py), 3)
            if verdict is not None:
                pv = verdict.participants[name]
                if pv.flagged or pv.status != "trusted":
                    pygame.draw.circle(overlay, RED + (255,), surf.pos2pix(x, y), surf.pix(4.0), 3)
            if name.startswith("cis"):
                pygame.draw.rect(
                    overlay, color + (255,), (*np.subtract(surf.pos2pix(x, y), 5), 10, 10)
                )
        if verdict is not None:
            for fx, fy in verdict.fused.position:
                cx, cy = surf.pos2pix(fx, fy)
                pygame.draw.line(
                    overlay, (255, 255, 255, 255), (cx - 5, cy - 5), (cx + 5, cy + 5), 2
                )
                pygame.draw.line(
                    overlay, (255, 255, 255, 255), (cx - 5, cy + 5), (cx + 5, cy - 5), 2
                )
        surf.blit(overlay, (0, 0))
        return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(surf), (1, 0, 2)))

    def show(self) -> None:
        """Put the last frame in the window ("human"); without a window, nothing."""
        if self.window is None:
            return
        pygame.event.pump()
        self.window.blit(self.surface, (0, 0))
        pygame.display.flip()

    def close(self) -> None:
        if self.window is not None:
            pygame.display.quit()
            self.window = None
