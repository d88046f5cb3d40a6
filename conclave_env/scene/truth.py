"""Ground truth containers: per-frame vehicle tables and the per-round window built from them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fields of a per-frame vehicle table, each (T, M) or (T, M, 2), padded with id -1.
TABLE_FIELDS = ("ids", "position", "heading", "speed", "length", "width")


@dataclass(frozen=True)
class FrameTable:
    """Vehicles of T consecutive truth frames, at most M per frame (rows padded with id -1)."""

    times: np.ndarray  # (T,)
    ids: np.ndarray  # (T, M) int64, -1 = empty slot
    position: np.ndarray  # (T, M, 2)
    heading: np.ndarray  # (T, M)
    speed: np.ndarray  # (T, M)
    length: np.ndarray  # (T, M)
    width: np.ndarray  # (T, M)
    cav_ids: np.ndarray  # (T, C) truth id of each CAV slot, -1 while it is off the map

    def __len__(self) -> int:
        return int(self.times.shape[0])

    def slice(self, start: int, stop: int) -> FrameTable:
        """Frames ``start:stop``."""
        s = slice(start, stop)
        return FrameTable(*(getattr(self, f)[s] for f in ("times", *TABLE_FIELDS, "cav_ids")))

    @staticmethod
    def stack(frames: list[FrameTable]) -> FrameTable:
        """Concatenate tables along time, padding each to the widest M."""
        width = max(f.ids.shape[1] for f in frames)
        parts = [f.pad_to(width) for f in frames]
        return FrameTable(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("times", *TABLE_FIELDS, "cav_ids")
            )
        )

    def pad_to(self, width: int) -> FrameTable:
        """The same table with M padded to ``width``."""
        extra = width - self.ids.shape[1]
        if extra <= 0:
            return self

        def pad(a: np.ndarray, value: float) -> np.ndarray:
            widths = [(0, 0), (0, extra)] + [(0, 0)] * (a.ndim - 2)
            return np.pad(a, widths, constant_values=value)

        return FrameTable(
            self.times,
            pad(self.ids, -1),
            pad(self.position, 0.0),
            pad(self.heading, 0.0),
            pad(self.speed, 0.0),
            pad(self.length, 0.0),
            pad(self.width, 0.0),
            self.cav_ids,
        )

    def equals(self, other: FrameTable) -> bool:
        """Exact equality of every array (after padding both to the same width)."""
        width = max(self.ids.shape[1], other.ids.shape[1])
        a, b = self.pad_to(width), other.pad_to(width)
        return all(
            np.array_equal(getattr(a, f), getattr(b, f))
            for f in ("times", *TABLE_FIELDS, "cav_ids")
        )


@dataclass(frozen=True)
class TruthWindow:
    """One round of truth: F frames over the union of the N vehicles present in the round."""

    times: np.ndarray  # (F,)
    ids: np.ndarray  # (N,) sorted truth ids
    valid: np.ndarray  # (F, N) vehicle present in that frame
    position: np.ndarray  # (F, N, 2)
    heading: np.ndarray  # (F, N)
    speed: np.ndarray  # (F, N)
    length: np.ndarray  # (F, N)
    width: np.ndarray  # (F, N)
    cav_index: np.ndarray  # (F, C) column of each CAV in the window, -1 if absent

    @staticmethod
    def from_table(table: FrameTable) -> TruthWindow:
        """Re-index a frame table by vehicle id, vectorized."""
        present = table.ids >= 0
        ids = np.unique(table.ids[present])
        n_frames = len(table)
        col = np.searchsorted(ids, np.where(present, table.ids, ids[0] if len(ids) else 0))
        frame_idx = np.broadcast_to(np.arange(n_frames)[:, None], table.ids.shape)
        f, c = frame_idx[present], col[present]
        valid = np.zeros((n_frames, len(ids)), dtype=bool)
        valid[f, c] = True

        def scatter(values: np.ndarray) -> np.ndarray:
            out = np.zeros((n_frames, len(ids)) + values.shape[2:])
            out[f, c] = values[present]
            return out

        cav_present = table.cav_ids >= 0
        cav_col = np.searchsorted(ids, np.where(cav_present, table.cav_ids, 0))
        cav_index = np.where(cav_present, cav_col, -1)
        return TruthWindow(
            table.times.copy(),
            ids,
            valid,
            scatter(table.position),
            scatter(table.heading),
            scatter(table.speed),
            scatter(table.length),
            scatter(table.width),
            cav_index,
        )

    @property
    def last(self) -> int:
        """Index of the final frame (the end of the round)."""
        return len(self.times) - 1
