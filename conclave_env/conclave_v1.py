"""``conclave_v1``: the environment laid out as PettingZoo's own environments are.

    from conclave_env import conclave_v1
    env = conclave_v1.env(defense="conclave")           # AEC, with PettingZoo's order enforcing
    parallel = conclave_v1.parallel_env(max_cycles=100)  # ParallelEnv
    raw = conclave_v1.raw_env()                          # AEC without wrappers

Every keyword is ConclaveParallelEnv's (conclave_env/env/parallel.py).
"""

from __future__ import annotations

from pettingzoo.utils import conversions, wrappers

from conclave_env.env.parallel import ConclaveParallelEnv


def parallel_env(**kwargs) -> ConclaveParallelEnv:
    """The PettingZoo ParallelEnv."""
    return ConclaveParallelEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC environment without wrappers (PettingZoo's parallel-to-AEC conversion)."""
    return conversions.parallel_to_aec(ConclaveParallelEnv(**kwargs))


def env(**kwargs):
    """The AEC environment with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))
