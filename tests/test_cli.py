"""The command line: one module per subcommand, choices from the registries, no tracebacks."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import conclave_cli
from conclave_env.defense import DEFENSES, PlainFusion, register_defense

ROOT = Path(__file__).resolve().parents[1]


def test_every_subcommand_module_has_the_same_interface():
    for name in conclave_cli.COMMANDS:
        module = conclave_cli.command(name)
        assert isinstance(module.HELP, str) and isinstance(module.DESCRIPTION, str)
        assert callable(module.add_arguments) and callable(module.run)
    sub = conclave_cli.build_parser()._subparsers._group_actions[0]
    assert list(sub.choices) == list(conclave_cli.COMMANDS)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["eval", "--defenses", "conclave,bogus"], "unknown defense bogus"),
        (["eval", "--faults", "E1,E99"], "unknown fault E99"),
        (["eval", "--runs", "0"], "--runs"),
        (["train", "--defense", "bogus"], "invalid choice"),
        (["simulate", "--rounds", "x"], "--rounds"),
        (["nosuch"], "invalid choice"),
    ],
)
def test_bad_arguments_exit_2_with_one_message(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        conclave_cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_bad_input_past_the_parser_is_one_line_and_exit_2(tmp_path, capsys):
    assert conclave_cli.main(["report", str(tmp_path / "missing")]) == 2
    assert conclave_cli.main(["eval", "--severities", "E2=a", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("conclave ") for line in err)
    assert "severities" in err[1]


def test_python_m_conclave_cli_runs_without_a_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "conclave_cli", "report", str(tmp_path / "missing")]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.startswith("conclave report: error:")


def test_registered_defense_appears_in_eval_and_train():
    register_defense("cli-test")(lambda config=None: PlainFusion())
    try:
        parser = conclave_cli.build_parser()
        args = parser.parse_args(["eval", "--defenses", "cli-test,conclave"])
        assert args.defenses == ["cli-test", "conclave"]
        assert parser.parse_args(["train", "--defense", "cli-test"]).defense == "cli-test"
    finally:
        DEFENSES.unregister("cli-test")
    with pytest.raises(SystemExit):
        conclave_cli.build_parser().parse_args(["train", "--defense", "cli-test"])
