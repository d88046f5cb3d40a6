"""The AEC form of the game, through PettingZoo's own parallel-to-AEC conversion."""

from __future__ import annotations

from conclave_env import conclave_v1


def make_aec(**kwargs):
    """``conclave_env.env(...)``: the AEC environment, with PettingZoo's order enforcing."""
    return conclave_v1.env(**kwargs)
