"""conclave-env: a PettingZoo/Gymnasium adversarial environment for secure cooperative perception.

import conclave_env
env = conclave_env.parallel_env(defense="none", scene="bank")
observations, infos = env.reset(seed=0)
"""

from __future__ import annotations

import gymnasium

from conclave_env.config import ScenarioConfig
from conclave_env.env.aec import make_aec
from conclave_env.env.parallel import ConclaveParallelEnv
from conclave_env.errors import ActionError, ConclaveError, ConfigError, SceneError
from conclave_env.report import SensingReport, TrackSet

__version__ = "0.2.0"


def parallel_env(**kwargs) -> ConclaveParallelEnv:
    """The PettingZoo ParallelEnv (see ConclaveParallelEnv for the arguments)."""
    return ConclaveParallelEnv(**kwargs)


def env(**kwargs):
    """The PettingZoo AEC environment."""
    return make_aec(**kwargs)


#: The Gymnasium ids of the single-agent view: the namespaced id and the original one, which
#: ``gymnasium.make("conclave_env:Attacker-v1")`` reaches after importing this package.
GYM_IDS = ("conclave/Attacker-v1", "Attacker-v1")


def register_envs() -> None:
    """Register the Gymnasium ids (idempotent; runs on import, so subprocess workers have them)."""
    for env_id in GYM_IDS:
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="conclave_env.env.attacker:AttackerEnv",
                vector_entry_point="conclave_env.env.vector:make_vector_env",
                disable_env_checker=False,
            )


register_envs()

__all__ = [
    "ActionError",
    "ConclaveError",
    "ConclaveParallelEnv",
    "ConfigError",
    "SceneError",
    "ScenarioConfig",
    "SensingReport",
    "TrackSet",
    "env",
    "parallel_env",
    "register_envs",
]
