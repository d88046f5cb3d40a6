"""The documented trust options registered as defenses (conclave_env/defense/variants.py)."""

from __future__ import annotations

import pytest

import conclave_env
from conclave_env.defense import DEFENSES, make_defense
from tests.helpers import play

OPTIONS = {
    "trupercept-iou": ("match", "iou"),
    "trupercept-authors": ("missed", "authors"),
    "trupercept-original": ("rule", "original"),
}


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_trupercept_variants_set_their_option(name):
    field, value = OPTIONS[name]
    defense = make_defense(name)
    assert defense.name == name and getattr(defense.trust, field) == value
    assert not defense.authenticates and not defense.higher_is_worse


def test_conclave_nofloor_is_conclave_without_the_floor():
    plain, variant = make_defense("conclave"), make_defense("conclave-nofloor")
    assert variant.authenticates and variant.higher_is_worse
    assert plain.trust.floor_args[-1] is True and variant.trust.floor_args[-1] is False


@pytest.mark.parametrize("name", [n for n in DEFENSES if "-" in n])
def test_variants_run_in_the_env(small_bank, name):
    env = conclave_env.parallel_env(defense=name, bank=small_bank, max_rounds=3)
    env.reset(seed=0)
    play(env)
