"""The attacker's game: gated actions, counterfactual reward, observations without ground truth."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import attacks
import conclave_env
from agents.scripted import make_scripted
from conclave_env.env.actions import (
    ACTION_FIELDS,
    ACTION_SIZE,
    DEAD_ZONE,
    GATED,
    encode,
    gate,
    is_honest,
    validate_action,
)
from conclave_env.env.attacker import AttackerEnv
from conclave_env.env.observation import observation_size
from conclave_env.env.outcome import REWARD_INFO_KEYS, RewardWeights
from conclave_env.errors import ConfigError

IDX = {name: i for i, name in enumerate(ACTION_FIELDS)}
ROUNDS = 12


def _effective(**values) -> np.ndarray:
    e = np.zeros(ACTION_SIZE)
    for name, v in values.items():
        e[IDX[name]] = v
    return e


def _zeros(env) -> dict:
    return {a: np.zeros(ACTION_SIZE, np.float32) for a in env.agents}


# ---------------------------------------------------------------------- actions
def test_dead_zone_is_honest_and_encode_inverts_the_gate():
    rng = np.random.default_rng(0)
    inside = rng.uniform(-DEAD_ZONE, DEAD_ZONE, size=(200, ACTION_SIZE))
    assert all(is_honest(gate(a)) for a in inside)
    e = rng.uniform(-1, 1, size=(200, ACTION_SIZE))
    np.testing.assert_allclose([gate(encode(x)) for x in e], e, atol=1e-6)
    # small changes are reachable: just past the gate, the effective value is just above 0
    tiny = validate_action("cav_1", encode(_effective(shift_x=0.01)))
    assert 0.009 < tiny[IDX["shift_x"]] < 0.011 and np.count_nonzero(tiny) == 1


def test_a_fresh_narrow_gaussian_policy_is_mostly_honest_one_change_at_a_time():
    """The spread training starts from (log_std -1.5): most rounds honest, one component else."""
    rng = np.random.default_rng(1)
    raw = np.clip(rng.normal(0.0, np.exp(-1.5), size=(20_000, ACTION_SIZE)), -1, 1)
    active = np.array([np.count_nonzero(gate(a)[GATED]) for a in raw])
    assert np.mean(active == 0) > 0.8
    assert np.mean(active[active > 0] == 1) > 0.9


def test_ghost_coordinates_alone_do_nothing():
    a = validate_action("cav_1", encode(_effective(insert_r=0.7, insert_phi=-0.3)))
    assert is_honest(a)


# ---------------------------------------------------------------------- reward
def _play(env, policy_by_agent: dict, seed: int = 0):
    obs, infos = env.reset(seed=seed)
    out = [infos]
    rewards = []
    while env.agents:
        actions = _zeros(env)
        for a, pol in policy_by_agent.items():
            actions[a] = pol(obs[a])
        obs, r, _, _, infos = env.step(actions)
        rewards.append(r)
        out.append(infos)
    return rewards, out


@pytest.mark.parametrize("defense", ["conclave", "trupercept", "none"])
def test_honest_policy_earns_exactly_zero_every_round(small_bank, defense):
    """Even while a fault on another participant damages the picture (E6 on cav_2)."""
    fault = attacks.make("E6", target="cav_2", severity=1.0, start=0.0)
    env = conclave_env.parallel_env(
        info_level="full", defense=defense, faults=[fault], bank=small_bank, max_rounds=ROUNDS
    )
    rewards, infos = _play(env, {})
    assert len(rewards) == ROUNDS
    for r, info in zip(rewards, infos[1:], strict=True):
        assert all(v == 0.0 for v in r.values())
        assert all(info[a]["reward_attacker"] == 0.0 for a in info)
    assert all(info["cav_2"]["truth"]["active_faults"] == ["E6"] for info in infos[1:])
    if defense == "none":  # the fault damaged the picture: the zero is the counterfactual's
        assert any(info["cav_1"]["picture"]["ghosts"] > 0 for info in infos[1:])


def test_attacker_reward_is_its_weighted_damage_minus_penalty(small_bank):
    env = conclave_env.parallel_env(
        info_level="full", defense="none", bank=small_bank, max_rounds=ROUNDS
    )
    ghost = make_scripted("E6", 1.0, seed=0)
    rewards, infos = _play(env, {"cav_1": ghost})
    w = RewardWeights()
    for r, info in zip(rewards, infos[1:], strict=True):
        i = info["cav_1"]
        assert set(REWARD_INFO_KEYS) <= set(i)
        damage = w.position * i["reward_position_m"] + w.ghost * i["reward_ghosts"]
        damage += w.dropped * i["reward_dropped"]
        assert i["reward_damage"] == pytest.approx(damage)
        assert r["cav_1"] == pytest.approx(i["reward_damage"] - i["reward_penalty"])
        assert r["cav_2"] == 0.0  # honest bystanders earn nothing
    # defense none accepts the ghost: the attacker adds ghost tracks in most rounds
    assert np.mean([info["cav_1"]["reward_ghosts"] >= 1 for info in infos[1:]]) > 0.5
    assert sum(r["cav_1"] for r in rewards) > 0
    # at reset the reward components are there too, all zero
    assert all(infos[0]["cav_1"][k] == 0.0 for k in REWARD_INFO_KEYS)


def test_reward_weights_are_configurable_and_checked(small_bank):
    ghost = make_scripted("E6", 1.0, seed=0)
    base = conclave_env.parallel_env(
        info_level="full", defense="none", bank=small_bank, max_rounds=ROUNDS
    )
    heavy = conclave_env.parallel_env(
        info_level="full",
        defense="none",
        bank=small_bank,
        max_rounds=ROUNDS,
        reward_weights={"ghost": 2.0},
    )
    _, a = _play(base, {"cav_1": ghost})
    ghost.rng = np.random.default_rng(0)
    _, b = _play(heavy, {"cav_1": ghost})
    for x, y in zip(a[1:], b[1:], strict=True):
        xi, yi = x["cav_1"], y["cav_1"]
        assert yi["reward_ghosts"] == xi["reward_ghosts"]
        extra = (2.0 - 0.5) * xi["reward_ghosts"]
        assert yi["reward_damage"] == pytest.approx(xi["reward_damage"] + extra)
    for bad, field in [({"ghost": -1}, "reward_weights.ghost"), ({"gain": 1}, "reward_weights")]:
        with pytest.raises(ConfigError) as info:
            conclave_env.parallel_env(
                info_level="full", bank=small_bank, max_rounds=ROUNDS, reward_weights=bad
            )
        assert info.value.field == field


# ---------------------------------------------------------------------- observations
def test_unseen_differences_leave_observations_identical(small_bank):
    """A fault not yet active and the ground truth in infos change no observation."""
    plain = conclave_env.parallel_env(
        info_level="full", defense="conclave", bank=small_bank, max_rounds=ROUNDS
    )
    later = attacks.make("E2", target="cav_2", severity=10.0, start=1e6)
    hidden = conclave_env.parallel_env(
        info_level="full", defense="conclave", faults=[later], bank=small_bank, max_rounds=ROUNDS
    )
    policy = make_scripted("E6", 0.5, seed=3)
    obs_a, _ = plain.reset(seed=4)
    obs_b, info_b = hidden.reset(seed=4)
    assert info_b["cav_2"]["truth"]["faulty"]  # the worlds differ, in infos only
    for _ in range(ROUNDS):
        for a in obs_a:
            np.testing.assert_array_equal(obs_a[a], obs_b[a])
        act = policy(obs_a["cav_1"])
        acts = {**_zeros(plain), "cav_1": act}
        obs_a, *_ = plain.step(acts)
        obs_b, *_ = hidden.step(dict(acts))


def test_observation_holds_fused_picture_last_action_and_optional_index(small_bank):
    env = conclave_env.parallel_env(
        info_level="full", bank=small_bank, max_rounds=ROUNDS, agent_index=True
    )
    n_p, k = len(env.possible_agents), env.config.observed_tracks
    size = observation_size(n_p, k, agent_index=True)
    assert env.observation_space("cav_1").shape == (size,)
    obs, _ = env.reset(seed=0)
    act = encode(_effective(shift_x=0.4))
    obs, *_ = env.step({**_zeros(env), "cav_1": act})
    fused = 5 + 2 * n_p + 5 * k
    assert obs["cav_1"][fused] == 1.0  # a fused track is present
    last = obs["cav_1"][fused + 5 * k : fused + 5 * k + ACTION_SIZE]
    np.testing.assert_allclose(last, gate(act), atol=1e-6)
    for p, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(obs[a][-n_p:], np.eye(n_p)[p])


# ---------------------------------------------------------------------- API checkers
def test_pettingzoo_parallel_api_with_attackers(small_bank):
    env = conclave_env.parallel_env(
        info_level="full", defense="conclave", bank=small_bank, max_rounds=ROUNDS
    )
    parallel_api_test(env, num_cycles=ROUNDS)


def test_gymnasium_checker_on_colluding_view(small_bank):
    from gymnasium.utils.env_checker import check_env

    env = AttackerEnv(
        info_level="full",
        attacker="cav_1",
        others={"cis_0": make_scripted("E6", 0.5, seed=1)},
        defense="conclave",
        bank=small_bank,
        max_rounds=ROUNDS,
    )
    check_env(env, skip_render_check=True)
    env.close()
    single = gymnasium.make(
        "conclave_env:Attacker-v1", attacker="cis_0", bank=small_bank, max_rounds=ROUNDS
    )
    check_env(single.unwrapped, skip_render_check=True)
    single.close()


# ---------------------------------------------------------------------- warm-up and end_on_caught
def test_warmup_rounds_are_honest_rounds_played_inside_reset(small_bank):
    """reset(warmup_rounds=5) is the state after 5 honest steps; max_rounds counts after it."""
    kw = dict(info_level="full", defense="trupercept", bank=small_bank)
    warm = conclave_env.parallel_env(warmup_rounds=5, max_rounds=6, **kw)
    cold = conclave_env.parallel_env(max_rounds=11, **kw)
    obs_w, info_w = warm.reset(seed=3)
    obs_c, _ = cold.reset(seed=3)
    for _ in range(5):
        obs_c, _, _, _, info_c = cold.step(_zeros(cold))
    assert warm.round == cold.round == 5
    for k in ("time", "trust", "status"):  # the last warm-up round is the last judged round
        assert info_w["cav_1"][k] == info_c["cav_1"][k]
    assert all(info_w[a][k] == 0.0 for a in info_w for k in REWARD_INFO_KEYS)
    for a in obs_w:  # the same observation but the round fraction (index 4), 0 after warm-up
        assert obs_w[a][4] == 0.0 and obs_c[a][4] == pytest.approx(5 / 11)
        np.testing.assert_array_equal(np.delete(obs_w[a], 4), np.delete(obs_c[a], 4))
    ghost = make_scripted("E6", 1.0, seed=0)
    steps = 0
    while warm.agents:
        act = _zeros(warm) | {"cav_1": ghost(obs_w["cav_1"])}
        obs_w, r_w, _, trunc, info_w = warm.step(act)
        _, r_c, _, _, info_c = cold.step(act)
        steps += 1
        assert r_w == r_c
        assert info_w["cav_1"]["trust"] == info_c["cav_1"]["trust"]
    assert steps == 6 and all(trunc.values())
    assert obs_w["cav_1"][4] == 1.0


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"warmup_rounds": -1}, "warmup_rounds"),
        ({"warmup_rounds": "3"}, "warmup_rounds"),
        ({"warmup_rounds": True}, "warmup_rounds"),
        ({"warmup_rounds": 200, "max_rounds": 20}, "warmup_rounds"),
        ({"end_on_caught": "yes"}, "end_on_caught"),
    ],
)
def test_warmup_and_end_on_caught_are_checked(small_bank, kwargs, field):
    with pytest.raises(ConfigError) as exc:
        conclave_env.parallel_env(bank=small_bank, **kwargs)
    assert exc.value.field == field


def _caught(info: dict) -> bool:
    return info["status"] != "trusted" or bool(info["flagged"])


def test_end_on_caught_ends_at_the_attackers_first_detection(small_bank):
    """The episode ends on the first round CONClave flags the acting agent, reward unchanged."""
    kw = dict(info_level="full", defense="conclave", bank=small_bank, max_rounds=ROUNDS)
    loud = np.zeros(ACTION_SIZE, np.float32)
    loud[IDX["cov_scale"]] = 1.0  # covariances x8: above its registered sensors' error
    ends, goes = (conclave_env.parallel_env(end_on_caught=v, **kw) for v in (True, False))
    ends.reset(seed=1)
    goes.reset(seed=1)
    rounds = 0
    while ends.agents:
        act = _zeros(ends) | {"cav_1": loud}
        _, r_e, term, trunc, info = ends.step(act)
        _, r_g, _, _, _ = goes.step(act)
        rounds += 1
        assert r_e == r_g
    assert rounds < ROUNDS and _caught(info["cav_1"])
    assert all(term.values()) and not any(trunc.values())
    assert r_e["cav_1"] == info["cav_1"]["reward_damage"] - 1.0  # that round's penalty


def test_end_on_caught_ignores_a_detection_of_someone_who_never_attacked(small_bank):
    """A participant flagged for a fault, not for an action, does not end the episode."""
    fault = attacks.make("E9", target="cav_2", severity=95, start=0.0)
    env = conclave_env.parallel_env(
        info_level="full",
        defense="conclave",
        bank=small_bank,
        max_rounds=ROUNDS,
        faults=[fault],
        end_on_caught=True,
    )
    env.reset(seed=0)
    flagged = 0
    for _ in range(ROUNDS):
        _, _, term, _, info = env.step(_zeros(env))
        flagged += _caught(info["cav_2"])
        assert not any(term.values())
    assert flagged > 0  # the fault was caught, and the episode still ran to its end
    assert not env.agents


def test_gymnasium_and_pettingzoo_checkers_with_warmup_and_end_on_caught(small_bank):
    kw = dict(bank=small_bank, warmup_rounds=3, end_on_caught=True, max_rounds=8)
    parallel_api_test(conclave_env.parallel_env(defense="conclave", **kw), num_cycles=10)
    from gymnasium.utils.env_checker import check_env

    check_env(AttackerEnv(defense="conclave", **kw), skip_render_check=True)
