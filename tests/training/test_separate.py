"""One policy per colluding attacker, trained in turns (training/separate.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from conclave_env.errors import ConfigError  # noqa: E402
from training.files import MODEL_FILE, TRAINING_JSON  # noqa: E402
from training.separate import CurrentPolicy, evaluate_separately, train_separately  # noqa: E402

ROUNDS = 16
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}


@pytest.fixture(scope="module")
def bank(short_bank):
    return short_bank(ROUNDS + 5.0)


@pytest.mark.slow
def test_each_attacker_trains_its_own_model_in_turns(bank, tmp_path):
    out = tmp_path / "run"
    models = train_separately(
        defense="conclave",
        attackers="cav_1,cis_0",
        timesteps=128,
        turns=2,
        out=out,
        bank=bank,
        max_rounds=ROUNDS,
        progress=False,
        algo_kwargs=TINY,
        tensorboard=False,
    )
    assert set(models) == {"cav_1", "cis_0"}
    for name, path in models.items():
        assert path == out / name / MODEL_FILE and path.is_file()
        meta = json.loads((out / name / TRAINING_JSON).read_text())
        # two turns of 128 / (2 turns x 2 attackers) = 32 steps, the second resumed
        assert meta["timesteps_done"] == 64 and meta["config"]["timesteps"] == 64
        assert meta["status"] == "done" and meta["episodes"]
    run = json.loads((out / TRAINING_JSON).read_text())
    assert [(t["turn"], t["attacker"]) for t in run["turns"]] == [
        (0, "cav_1"),
        (0, "cis_0"),
        (1, "cav_1"),
        (1, "cis_0"),
    ]
    result = evaluate_separately(models, "conclave", episodes=1, bank=bank, max_rounds=ROUNDS)
    assert result["honest"]["mean_reward"] == 0.0  # the counterfactual: honest earns 0
    assert result["learned"]["rounds"] == 2 * ROUNDS  # both attackers, one episode


def test_partner_is_honest_until_it_has_a_model(tmp_path):
    policy = CurrentPolicy(tmp_path / "cis_0", "PPO", seed=0)
    obs = np.zeros(187, np.float32)
    assert not policy(obs).any()


def test_bad_arguments_are_named(bank, tmp_path):
    with pytest.raises(ConfigError, match="attackers"):
        train_separately(attackers="cav_1", out=tmp_path, bank=bank)
    with pytest.raises(ConfigError, match="turns"):
        train_separately(attackers="cav_1,cis_0", turns=0, out=tmp_path, bank=bank)
    with pytest.raises(ConfigError, match="others"):
        train_separately(attackers="cav_1,cis_0", out=tmp_path, bank=bank, others={})
    assert not any(tmp_path.iterdir())  # nothing written
