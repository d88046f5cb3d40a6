"""TrainSpec: each field checked on construction, one documented line each, the keyword form of
train_attacker building the same spec, and the SB3 classes at module level (imported only where
a run needs them)."""

from __future__ import annotations

import ast
import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conclave_env.errors import ConfigError
from training.curriculum import Curriculum
from training.spec import DEFAULT_TIMESTEPS, TrainSpec

ROOT = Path(__file__).resolve().parents[2]


def test_defaults_and_normal_forms(tmp_path):
    spec = TrainSpec()
    assert spec.attacker == ("cav_1",) and spec.timesteps == DEFAULT_TIMESTEPS
    assert spec.checkpoint_period == DEFAULT_TIMESTEPS // 10 == spec.eval_period
    assert spec.out == Path("runs/attacker") and spec.env_kwargs == {}
    spec = TrainSpec(
        attacker="cav_1, cis_0",
        timesteps=50,
        n_envs=2,
        out=str(tmp_path),
        checkpoint_every=7,
        eval_every=0,
        curriculum="caught:0.1->1.0@0.8",
    )
    assert spec.attackers == ("cav_1", "cis_0") and spec.colluding and spec.slots == 4
    assert spec.checkpoint_period == 7 and spec.eval_period == 0
    assert spec.out == tmp_path and isinstance(spec.curriculum, Curriculum)
    assert TrainSpec(timesteps=5).checkpoint_period == 1  # never 0
    assert TrainSpec(timesteps=100, checkpoint_every=30).eval_period == 30


def test_create_sends_the_other_keywords_to_the_env():
    spec = TrainSpec.create(seed=4, warmup_rounds=30, end_on_caught=True)
    assert spec.seed == 4 and spec.env_kwargs == {"warmup_rounds": 30, "end_on_caught": True}
    # a curriculum's other weights start from the env's reward weights
    spec = TrainSpec.create(curriculum="caught:0->1", reward_weights={"ghost": 0.3})
    assert spec.curriculum.weights(0.0).ghost == 0.3


def test_frozen_and_replace_checks_again():
    spec = TrainSpec()
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.seed = 3  # type: ignore[misc]
    assert dataclasses.replace(spec, seed=3).seed == 3
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(spec, n_envs=0)
    assert err.value.field == "n_envs"


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"defense": "fortress"}, "defense"),
        ({"attacker": "cav_9"}, "attacker"),
        ({"attacker": "cav_1,cav_1"}, "attacker"),
        ({"attacker": 3}, "attacker"),
        ({"algorithm": "DQN"}, "algorithm"),
        ({"algorithm": "CEM"}, "algorithm"),
        ({"timesteps": 0}, "timesteps"),
        ({"timesteps": 2.5}, "timesteps"),
        ({"n_envs": 0}, "n_envs"),
        ({"vec": "ray"}, "vec"),
        ({"seed": -1}, "seed"),
        ({"seed": True}, "seed"),
        ({"out": 5}, "out"),
        ({"out": ""}, "out"),
        ({"bank": "/no/such/bank"}, "bank"),
        ({"max_rounds": 0}, "max_rounds"),
        ({"progress": "yes"}, "progress"),
        ({"algo_kwargs": [("n_steps", 8)]}, "algo_kwargs"),
        ({"checkpoint_every": 0}, "checkpoint_every"),
        ({"eval_every": -1}, "eval_every"),
        ({"eval_episodes": 0}, "eval_episodes"),
        ({"tensorboard": 1}, "tensorboard"),
        ({"torch_threads": 0}, "torch_threads"),
        ({"resume": None}, "resume"),
        ({"curriculum": "speed:0->1"}, "curriculum"),
        ({"curriculum_timesteps": 0}, "curriculum_timesteps"),
        ({"env_kwargs": ["preset"]}, "env_kwargs"),
    ],
)
def test_each_bad_field_is_named(kwargs, field):
    with pytest.raises(ConfigError) as err:
        TrainSpec(**kwargs)
    assert err.value.field == field


def test_every_field_is_documented_in_one_line():
    """Each field has one ``#:`` line just above it (what it is; its default is in the code)."""
    tree = ast.parse((ROOT / "training" / "spec.py").read_text())
    lines = (ROOT / "training" / "spec.py").read_text().splitlines()
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "TrainSpec")
    names = [f.name for f in dataclasses.fields(TrainSpec)]
    documented = {}
    for node in cls.body:
        if isinstance(node, ast.AnnAssign):
            above = lines[node.lineno - 2].strip()
            documented[node.target.id] = above.startswith("#:") and len(above) > 10
    assert list(documented) == names
    assert all(documented.values()), [n for n, ok in documented.items() if not ok]


def test_train_attacker_takes_a_spec_or_keywords_not_both(tmp_path):
    from training.train import train_attacker

    out = tmp_path / "never"
    with pytest.raises(ConfigError) as err:
        train_attacker(TrainSpec(out=out), seed=1)
    assert err.value.field == "spec"
    with pytest.raises(ConfigError) as err:
        train_attacker({"seed": 1})  # type: ignore[arg-type]
    assert err.value.field == "spec"
    with pytest.raises(ConfigError) as err:
        train_attacker(out=out, torch_threads=0)
    assert err.value.field == "torch_threads" and not out.exists()


def test_the_keyword_form_and_the_cli_build_the_same_spec(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    import argparse

    from training import cli
    from training import train as train_module

    built = []

    class Stop(Exception):
        pass

    def spy(*args):
        built.append(args)
        raise Stop

    monkeypatch.setattr(train_module, "_build_vec_env", spy)
    kw = dict(
        defense="trupercept",
        attacker="cav_1,cis_0",
        timesteps=64,
        n_envs=2,
        vec="dummy",
        seed=5,
        out=tmp_path / "run",
        max_rounds=20,
        progress=False,
        eval_every=0,
        tensorboard=False,
        curriculum="caught:0.1->1.0@0.8",
        warmup_rounds=30,
    )
    with pytest.raises(Stop):
        train_module.train_attacker(**kw)
    with pytest.raises(Stop):
        train_module.train_attacker(TrainSpec.create(**kw))
    assert built[0] == built[1]
    assert built[0][:2] == ("trupercept", ("cav_1", "cis_0"))
    assert built[0][4] == {"warmup_rounds": 30} and built[0][5:] == (2, "dummy", 5)

    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(
        ["--algorithm", "PPO", "--defense", "trupercept", "--attacker", "cav_1,cis_0"]
        + ["--timesteps", "64", "--envs", "2", "--seed", "5", "--out", str(tmp_path / "run")]
        + ["--max-rounds", "20", "--no-progress", "--eval-every", "0", "--no-tensorboard"]
        + ["--curriculum", "caught:0.1->1.0@0.8", "--warmup", "30"]
    )
    assert cli.train_spec(args, "dummy") == TrainSpec.create(**kw)


def test_the_sb3_classes_are_module_level():
    pytest.importorskip("stable_baselines3")
    from training.callbacks import recorder
    from training.curriculum import curriculum_callback
    from training.sb3.callbacks import TrainingRecorder
    from training.sb3.curriculum import CurriculumCallback
    from training.sb3.vec_envs import CollusionVecEnv, GymnasiumVecEnv

    for cls in (TrainingRecorder, CurriculumCallback, CollusionVecEnv, GymnasiumVecEnv):
        assert cls.__qualname__ == cls.__name__, cls  # not defined inside a function
    assert type(recorder(Path("x"), {}, 1, False)) is TrainingRecorder
    schedule = Curriculum.parse("caught:0->1")
    assert type(curriculum_callback(schedule, 10)) is CurriculumCallback


_WITHOUT_SB3 = """
import sys
sys.modules["stable_baselines3"] = None  # as if not installed: importing it fails
import training, training.train, training.spec, training.cli, training.envs
import training.callbacks, training.curriculum, training.sb3
from training.spec import TrainSpec
TrainSpec(attacker="cav_1,cis_0")
try:
    import training.sb3.callbacks
except ImportError:
    print("ok")
"""


def test_training_imports_without_stable_baselines3():
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, "-c", _WITHOUT_SB3], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"
