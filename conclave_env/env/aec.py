"""The AEC form of the game, through PettingZoo's own parallel-to-AEC conversion."""

from __future__ import annotations

from pettingzoo.utils import conversions, wrappers

from conclave_env.env.parallel import ConclaveParallelEnv


def make_aec(**kwargs):
    """``conclave_env.env(...)``: the AEC environment, with PettingZoo's order enforcing."""
    aec = conversions.parallel_to_aec(ConclaveParallelEnv(**kwargs))
    return wrappers.OrderEnforcingWrapper(aec)
