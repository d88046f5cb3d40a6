"""docs/extending.md, done as written: its E15 fault and its defense, each from one file.

The code blocks are read from the page itself. Dropping a file into ``attacks/`` or
``conclave_env/defense/`` is reproduced by putting it in a temporary folder on that package's
``__path__`` and importing its modules as importing the package does; another package's
plug-in, by a temporary distribution with the page's entry points, seen by a fresh
``conclave`` process.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import attacks
import conclave_cli
import conclave_env
import conclave_env.defense
from conclave_env.defense import DEFENSES, make_defense
from conclave_env.registry import import_modules
from conclave_env.stages import FAULTS
from eval.campaign import run_campaign
from eval.spec import CampaignSpec
from tests.helpers import honest_actions

ROOT = Path(__file__).resolve().parents[1]
PAGE = (ROOT / "docs" / "extending.md").read_text()


def example(heading: str) -> tuple[str, str]:
    """(file name the section says to save, its first python block) of section ``heading``."""
    section = PAGE.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    name = re.search(r"Save this as\s+`([^`]+)`", section).group(1)
    return name, code


def drop_into_package(package, name: str, code: str, folder: Path) -> tuple[str, str]:
    """Do what saving ``name`` inside ``package``'s folder does: re-import finds the module."""
    folder = folder / package.__name__
    folder.mkdir()
    (folder / Path(name).name).write_text(code)
    package.__path__.append(str(folder))
    import_modules(package.__name__, package.__path__)  # what importing the package does
    return f"{package.__name__}.{Path(name).stem}", str(folder)


@pytest.fixture
def e15(tmp_path):
    name, code = example("Add a fault (E15)")
    assert name == "attacks/jitter.py"
    module, folder = drop_into_package(attacks, name, code, tmp_path)
    yield sys.modules[module]
    FAULTS.unregister("E15")
    attacks.__path__.remove(folder)
    del sys.modules[module]


@pytest.fixture
def confirm(tmp_path):
    name, code = example("Add a defense")
    assert name == "conclave_env/defense/confirm.py"
    module, folder = drop_into_package(conclave_env.defense, name, code, tmp_path)
    yield sys.modules[module]
    DEFENSES.unregister("confirm")
    conclave_env.defense.__path__.remove(folder)
    del sys.modules[module]


def test_fault_e15_from_one_file(e15, small_bank):
    entry = attacks.catalogue()[-1]
    assert (entry.fault_id, entry.name, entry.stage, entry.unit) == (
        "E15",
        "track jitter",
        "report",
        "m",
    )
    fault = attacks.make("E15", target="cav_1", severity=2.0, start=10.0)
    assert isinstance(fault, e15.TrackJitter)
    env = conclave_env.parallel_env(defense="none", faults=[fault], bank=small_bank, max_rounds=14)
    env.reset(seed=0)
    zeros = honest_actions(env)
    moved = {}
    while env.agents:
        env.step(zeros)
        rec = env.unwrapped.last_round
        for a, sent in rec.sent.items():
            before = rec.sensing.reports[a].tracks.position
            shift = np.abs(sent.tracks.position - before).max() if len(before) else 0.0
            moved.setdefault(a, []).append((rec.time, shift))
    target = moved.pop("cav_1")
    assert all(s == 0 for t, s in target if t < 10.0)
    assert any(s > 0.1 for t, s in target if t >= 10.0)  # the jitter acts from its start
    assert all(s == 0 for series in moved.values() for _, s in series)  # only on its target
    parsed = conclave_cli.build_parser().parse_args(["eval", "--faults", "E15,E1"])
    assert parsed.faults == ["E15", "E1"]


def test_defense_from_one_file_in_env_cli_and_campaign(confirm, e15, small_bank, tmp_path):
    defense = make_defense("confirm")
    assert isinstance(defense, confirm.Confirmation) and defense.name == "confirm"
    parser = conclave_cli.build_parser()
    assert parser.parse_args(["eval", "--defenses", "confirm,conclave"]).defenses == [
        "confirm",
        "conclave",
    ]
    assert parser.parse_args(["train", "--defense", "confirm"]).defense == "confirm"
    spec = CampaignSpec.create(
        faults=["E12"],
        defenses=["confirm"],
        runs=1,
        severities={"E12": [1.0]},
        start_range=(20, 20),
    )
    run_campaign(spec, tmp_path / "campaign", workers=1, bank=small_bank)
    with open(tmp_path / "campaign" / "results.csv") as fh:
        rows = {r["fault"]: r for r in csv.DictReader(fh)}
    assert {r["defense"] for r in rows.values()} == {"confirm"}
    assert set(rows) == {"E12", "none"}
    # the page's promise: E12 (drops) reaches the new defense through the base class's wire
    fault = attacks.make("E12", severity=1, start=3.0)
    env = conclave_env.parallel_env(
        defense="confirm", faults=[fault], bank=small_bank, max_rounds=5
    )
    env.reset(seed=0)
    zeros = honest_actions(env)
    agreed = []
    while env.agents:
        env.step(zeros)
        agreed.append(set(env.unwrapped.last_round.agreed))
    assert all("cav_0" in a for a in agreed[:2]) and not any("cav_0" in a for a in agreed[3:])


@pytest.mark.slow
def test_entry_points_reach_a_fresh_conclave_process(tmp_path):
    pkg = tmp_path / "my_package"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "jitter.py").write_text(example("Add a fault (E15)")[1])
    (pkg / "confirm.py").write_text(example("Add a defense")[1])
    dist = tmp_path / "my_package-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-package\nVersion: 0.1\n")
    points = [
        re.search(r'\[project\.entry-points\."(conclave_env\.\w+)"\]\n(.*?)\n', PAGE[i:], re.S)
        for i in (PAGE.index("## Add a fault"), PAGE.index("## Add a defense"))
    ]
    lines = [(m.group(1), m.group(2).replace('"', "")) for m in points]
    (dist / "entry_points.txt").write_text("".join(f"[{g}]\n{e}\n" for g, e in lines))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(tmp_path)]))
    out = {}
    for cmd in ("eval", "train"):
        run = [sys.executable, "-m", "conclave_cli", cmd, "--help"]
        proc = subprocess.run(run, capture_output=True, text=True, env=env, timeout=120)
        assert proc.returncode == 0, proc.stderr
        out[cmd] = " ".join(proc.stdout.split())
    # the entry-point defense comes after the built-in ones (and their registered variants)
    assert "E14, E15" in out["eval"] and re.search(r"plain, [\w, -]*confirm\b", out["eval"])
    assert re.search(r"plain,[\w,-]*confirm}", out["train"])
