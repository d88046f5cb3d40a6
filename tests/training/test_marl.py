"""The docs/marl.md snippets, as written there: SuperSuit + SB3 for colluding attackers."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from conclave_env.env.attacker import ColludingParallelEnv  # noqa: E402
from training.envs import supersuit_vec_env  # noqa: E402

ROUNDS = 10


def _train(bank, seed: int):
    game = functools.partial(
        ColludingParallelEnv,
        attackers="cav_1,cis_0",
        defense="none",
        bank=bank,
        max_rounds=ROUNDS,
        agent_index=True,
    )
    venv = VecMonitor(supersuit_vec_env(game, n_games=2))  # 2 games x 2 attackers = 4 slots
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=seed, device="cpu")
    model.learn(64)
    params = np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
    venv.close()
    return venv.num_envs, params


def test_supersuit_shared_policy_trains_with_a_seed_reproducibly(small_bank):
    n, first = _train(small_bank, seed=3)
    _, again = _train(small_bank, seed=3)
    _, other = _train(small_bank, seed=4)
    assert n == 4
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_rllib_example_trains_one_iteration(small_bank, tmp_path):
    """docs/marl.md's RLlib example (runs where ray[rllib] is installed: its own venv)."""
    pytest.importorskip("ray.rllib")
    from training import rllib_example

    out = tmp_path / "rllib"
    argv = ["--iterations", "1", "--bank", str(small_bank), "--max-rounds", "10"]
    assert rllib_example.main([*argv, "--batch", "50", "--out", str(out)]) == 0
    assert (out / "history.json").is_file() and (out / "checkpoint").is_dir()


def test_torchrl_wraps_the_colluding_game(small_bank):
    """docs/marl.md's TorchRL snippet: the specs check out and a rollout runs."""
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    env = PettingZooWrapper(
        env=ColludingParallelEnv(
            attackers="cav_1,cis_0",
            defense="conclave",
            max_rounds=ROUNDS,
            bank=small_bank,
        ),  # default infos: numeric, no NaN (out of the box)
        group_map={"attackers": ["cav_1", "cis_0"]},
    )
    check_env_specs(env)
    rollout = env.rollout(4)
    assert tuple(rollout["next", "attackers", "reward"].shape) == (4, 2, 1)
