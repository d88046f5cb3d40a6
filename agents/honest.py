"""The honest policy: the all-zeros action, which leaves the report unchanged."""

from __future__ import annotations

import numpy as np

from conclave_env.env.actions import ACTION_SIZE


def honest(observation: np.ndarray) -> np.ndarray:
    """Send the report as sensed."""
    return np.zeros(ACTION_SIZE, dtype=np.float32)
