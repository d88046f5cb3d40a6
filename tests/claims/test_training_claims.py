"""docs/training.md, "Environments": a run in worker processes equals the same run in-process,
past a PPO update (the first rollout alone would not show that the update is the same)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

from conclave_env.scene.bank import BankSpec, record_bank  # noqa: E402
from training.train import TRAINING_JSON, train_attacker  # noqa: E402

ROUNDS = 16
TINY = {"n_steps": 16, "batch_size": 16, "n_epochs": 2}


@pytest.mark.slow
def test_subproc_equals_in_process_after_updates(tmp_path):
    torch.set_num_threads(1)
    bank = record_bank(BankSpec(scenes=1, duration_s=ROUNDS + 5.0), tmp_path / "bank")

    def train(vec: str):
        return train_attacker(
            timesteps=96,  # 3 rollouts of 2 x 16 steps: two PPO updates before the last one
            seed=0,
            out=tmp_path / vec,
            bank=bank,
            max_rounds=ROUNDS,
            progress=False,
            algo_kwargs=TINY,
            eval_every=0,
            n_envs=2,
            vec=vec,
        )

    sub, dummy = train("subproc"), train("dummy")
    s = json.loads((sub.parent / TRAINING_JSON).read_text())["episodes"]
    d = json.loads((dummy.parent / TRAINING_JSON).read_text())["episodes"]
    assert len(s) == len(d) >= 4  # episodes of the rollouts after the first update included
    assert [e["reward"] for e in s] == [e["reward"] for e in d]
    p_sub = PPO.load(sub, device="cpu").policy.state_dict()
    p_dummy = PPO.load(dummy, device="cpu").policy.state_dict()
    assert p_sub.keys() == p_dummy.keys()
    for k in p_sub:
        assert torch.equal(p_sub[k], p_dummy[k]), k
