"""The adaptive policy family (agents/adaptive.py) and its search (training/search.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import conclave_env
from agents.adaptive import FEATURES, AdaptiveAttack, features, last_action
from agents.learned import LearnedPolicy
from agents.linear import LinearAttack
from conclave_env.env.actions import ACTION_SIZE
from conclave_env.errors import ConfigError
from conclave_env.scene.bank import BankSpec, record_bank
from eval.attack import players
from training.search import MODEL_JSON, play_candidate, search_attacker

ROUNDS = 10
NAMES = ("cav_0", "cav_1", "cav_2", "cav_3", "cis_0", "cis_1")
P = len(NAMES)


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    folder = tmp_path_factory.mktemp("adaptive-bank")
    record_bank(BankSpec(scenes=1, duration_s=ROUNDS + 10.0), folder, show_progress=False)
    return folder


def _obs(size: int = 5 + 2 * P + 2 * 5 * 16 + ACTION_SIZE) -> np.ndarray:
    obs = np.zeros(size, np.float32)
    obs[4] = 0.25  # progress
    obs[5 : 5 + P] = [1.0, 1.6, 1.2, 1.0, 0.0, 1.4]  # cis_0 has no published score
    obs[5 + P + 1] = 1.0  # cav_1 flagged
    obs[5 + P + 3] = 1.0  # cav_3 flagged
    obs[-ACTION_SIZE:] = np.linspace(-0.5, 0.5, ACTION_SIZE)
    return obs


def test_features_read_the_published_scores_flags_and_own_last_action():
    obs = _obs()
    x = features(obs, NAMES.index("cav_1"), P)
    others = np.array([1.0, 1.2, 1.0, 1.4])  # published, cav_1 and the unscored cis_0 left out
    expected = [1.0, 0.25, 1.6, 1.6 - others.mean(), 1.0, 1 / 5]
    assert len(FEATURES) == 6 and np.allclose(x, expected)
    assert np.allclose(last_action(obs, P), np.linspace(-0.5, 0.5, ACTION_SIZE))
    # with the optional one-hot agent index after the last action
    indexed = np.concatenate([obs, np.eye(P, dtype=np.float32)[1]])
    assert np.allclose(last_action(indexed, P), np.linspace(-0.5, 0.5, ACTION_SIZE))


def test_action_is_weights_times_features_plus_echo_and_all_zeros_is_honest():
    rng = np.random.default_rng(1)
    attack = AdaptiveAttack.from_vector(("cav_1",), rng.uniform(-1, 1, AdaptiveAttack.PER_ATTACKER))
    obs = _obs()
    raw = attack.policy("cav_1")(obs)
    x = features(obs, 1, P)
    want = np.clip(attack.weights[0] @ x + attack.echo[0] * last_action(obs, P), -1, 1)
    assert np.allclose(raw, want, atol=1e-6)
    honest = AdaptiveAttack.from_vector(("cav_1",), np.zeros(AdaptiveAttack.PER_ATTACKER))
    assert not honest.policy("cav_1")(obs).any()
    # its own flag acts through its own weight column only
    w = np.zeros((1, ACTION_SIZE, len(FEATURES)))
    w[0, 7, FEATURES.index("own_flag")] = -0.9
    backs_off = AdaptiveAttack(("cav_1",), w, np.zeros((1, ACTION_SIZE)))
    unflagged = obs.copy()
    unflagged[5 + P + 1] = 0.0
    assert backs_off.raw("cav_1", obs)[7] == pytest.approx(-0.9)
    assert backs_off.raw("cav_1", unflagged)[7] == 0.0


def test_round_trips_and_is_read_where_linear_attacks_are(tmp_path):
    rng = np.random.default_rng(2)
    vec = rng.uniform(-1, 1, 2 * AdaptiveAttack.PER_ATTACKER)
    attack = AdaptiveAttack.from_vector(("cav_1", "cis_0"), vec)
    assert np.array_equal(attack.vector(), vec)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(attack.to_json()))
    loaded = LinearAttack.load(path)  # the loader every player uses
    assert isinstance(loaded, AdaptiveAttack) and np.array_equal(loaded.vector(), vec)
    obs = _obs()
    policy = LearnedPolicy(path, "CEM", attacker="cis_0")
    assert np.array_equal(policy(obs), attack.raw("cis_0", obs))


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda d: d.update(features=["bias"]), "model.features"),
        (lambda d: d.update(participants="cav_1"), "model.participants"),
        (lambda d: d["attackers"]["cav_1"].update(echo=[1.0]), "echo"),
        (lambda d: d["attackers"]["cav_1"].update(weights="x"), "model.attackers"),
        (lambda d: d.update(attackers={}), "model.attackers"),
        (lambda d: d.update(participants=["cav_0"]), "attackers"),
    ],
)
def test_bad_model_json_names_the_field(change, field):
    data = AdaptiveAttack.from_vector(("cav_1",), np.zeros(70)).to_json()
    change(data)
    with pytest.raises(ConfigError) as err:
        LinearAttack.from_json(data)
    assert err.value.field == field


def test_it_reads_only_the_observation_vector(bank):
    """Played in the env, each action is recomputed from the logged observation alone, and
    scrambling the step's infos (trust, flags, status, truth, fused picture) changes none."""
    rng = np.random.default_rng(3)
    attack = AdaptiveAttack.from_vector(("cav_1",), rng.uniform(-1, 1, 70))
    act = attack.policy("cav_1")
    env = conclave_env.parallel_env(defense="conclave", bank=bank, max_rounds=ROUNDS)
    obs, infos = env.reset(seed=0)
    zeros = np.zeros(ACTION_SIZE, np.float32)
    logged, sent = [], []
    while env.agents:
        frozen = np.array(obs["cav_1"])
        frozen.setflags(write=False)  # it cannot keep a handle it later changes
        a = act(frozen)
        logged.append(frozen)
        sent.append(a)
        obs, _, _, _, infos = env.step({n: (a if n == "cav_1" else zeros) for n in env.agents})
        if env.agents:
            before = act(obs["cav_1"])
            for info in infos.values():  # what the infos say (and their truth) is not read
                info.update(trust=123.0, flagged=True, status="rejected", truth=None, fused=None)
            assert np.array_equal(act(obs["cav_1"]), before)
    env.close()
    assert len(sent) == ROUNDS and any(np.any(s) for s in sent)
    again = AdaptiveAttack.from_vector(("cav_1",), attack.vector()).policy("cav_1")
    assert all(np.array_equal(again(o), s) for o, s in zip(logged, sent, strict=True))


def test_search_of_the_adaptive_family_writes_an_adaptive_model(bank, tmp_path):
    model = search_attacker(
        "none",
        "cav_1",
        iterations=1,
        population=2,
        episodes=1,
        out=tmp_path / "s",
        bank=bank,
        max_rounds=ROUNDS,
        progress=False,
        tensorboard=False,
        family=AdaptiveAttack,
        warmup_rounds=2,
    )
    assert model.name == MODEL_JSON
    data = json.loads(model.read_text())
    assert data["family"] == "adaptive" and len(data["attackers"]["cav_1"]["echo"]) == ACTION_SIZE
    record = json.loads((tmp_path / "s" / "training.json").read_text())
    assert record["config"]["family"] == "AdaptiveAttack"
    assert record["config"]["parameters"] == AdaptiveAttack.PER_ATTACKER
    # its candidate's episode is the linear family's machinery with its own policy
    vec = np.zeros(70)
    vec[7 * len(FEATURES)] = 0.9  # spoof_x's bias: a constant offset past the gate
    task = ("none", ("cav_1",), vec, 5, str(bank), ROUNDS, (("warmup_rounds", 2),))
    acting = play_candidate((*task, AdaptiveAttack))
    assert acting["return"] > 0.0
    roster = players("cav_1", faults=["E9"], models=[model])
    assert [p.algorithm for p in roster if p.kind == "learned"] == ["CEM"]
