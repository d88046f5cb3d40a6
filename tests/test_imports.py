"""Layers: every module can be imported first, and imports go one way.

conclave_env <- attacks, agents <- eval, training <- conclave_cli (docs/extending.md).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("conclave_env", "attacks", "agents", "eval", "training", "conclave_cli")
#: the packages each layer may import (besides itself and third-party code)
ALLOWED = {
    "conclave_env": set(),
    "attacks": {"conclave_env", "agents"},
    "agents": {"conclave_env", "attacks"},
    "eval": {"conclave_env", "attacks", "agents", "training"},
    "training": {"conclave_env", "attacks", "agents", "eval"},
    "conclave_cli": {"conclave_env", "attacks", "agents", "eval", "training"},
}


def modules() -> list[str]:
    """Every module of the project's packages, by dotted name (``__main__`` left out)."""
    out = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__main__":
                continue
            out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def imported_packages(path: Path) -> set[tuple[str, int]]:
    """Top-level names of everything ``path`` imports (lazy imports inside functions too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {(a.name.split(".")[0], node.lineno) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add((node.module.split(".")[0], node.lineno))
    return out


def test_imports_go_one_way():
    wrong = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            for name, line in imported_packages(path):
                if name in PACKAGES and name != pkg and name not in ALLOWED[pkg]:
                    wrong.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not wrong, wrong


def test_no_module_imports_another_packages_private_names():
    wrong = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module):
                    continue
                if node.module.split(".")[0] in PACKAGES and node.module.split(".")[0] != pkg:
                    private = [a.name for a in node.names if a.name.startswith("_")]
                    if private:
                        wrong.append(f"{path.relative_to(ROOT)}: {node.module} {private}")
    assert not wrong, wrong


def test_the_module_list_covers_the_packages():
    names = modules()
    assert {"conclave_env.stages", "attacks", "conclave_cli.eval", "eval.runner"} <= set(names)
    assert len(names) > 60


# Each module is imported first in its own fresh interpreter state: one interpreter loads the
# third-party libraries once (what importing the project loads, found in a throwaway child;
# none of the project's modules), then forks a child per module, which imports that module
# and nothing else. An import cycle or an import that works only
# after another project module was loaded fails in its child.
_FORKER = """
import importlib, json, os, sys, traceback
project = set(sys.argv[1].split(","))
names = sys.argv[2].split(",")

def third_party():
    # what importing every project module loads besides the project (found in a child)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        for name in names:
            try:
                importlib.import_module(name)
            except BaseException:
                pass
        libs = [m for m in sys.modules if m.split(".")[0] not in project | {"__main__"}]
        os.write(w, json.dumps(libs).encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as fh:
        libs = json.loads(fh.read())
    os.waitpid(pid, 0)
    return libs

for lib in third_party():
    try:
        importlib.import_module(lib)
    except BaseException:
        pass
assert not [m for m in sys.modules if m.split(".")[0] in project], "project module preloaded"
failures, running = {}, {}

def reap():
    pid, status = os.wait()
    name, r = running.pop(pid)
    with os.fdopen(r) as fh:
        err = fh.read()
    if status != 0:
        failures[name] = err or f"exit status {status}"

for name in names:
    if len(running) >= (os.cpu_count() or 1):
        reap()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            importlib.import_module(name)
            code = 0
        except BaseException:
            os.write(w, traceback.format_exc()[-2000:].encode())
            code = 1
        os._exit(code)
    os.close(w)
    running[pid] = (name, r)
while running:
    reap()
print(json.dumps(failures))
"""


def _import_each(names: list[str]) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg", PYGAME_HIDE_SUPPORT_PROMPT="1")
    cmd = [sys.executable, "-c", _FORKER, ",".join(PACKAGES), ",".join(names)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_every_module_imports_first_in_a_fresh_interpreter():
    failures = _import_each(modules())
    assert not failures, "\n\n".join(f"{k}:\n{v}" for k, v in failures.items())


def test_the_forking_check_catches_a_module_that_only_works_second(tmp_path):
    """The check itself can fail: a package whose module needs another one imported first."""
    pkg = tmp_path / "conclave_env_probe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "needs_b.py").write_text("import conclave_env_probe\nX = conclave_env_probe.b.Y\n")
    (pkg / "b.py").write_text("Y = 1\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    names = ["conclave_env_probe.b", "conclave_env_probe.needs_b"]
    cmd = [sys.executable, "-c", _FORKER, "conclave_env_probe", ",".join(names)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    failures = json.loads(out.stdout.strip().splitlines()[-1])
    assert (
        list(failures) == ["conclave_env_probe.needs_b"]
        and "AttributeError" in failures["conclave_env_probe.needs_b"]
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", modules())
def test_module_imports_in_its_own_process(name):
    """The same check without forking: one new Python process per module."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, "-c", f"import {name}"], capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr[-2000:]


def test_bank_rounds_do_not_import_highway_env(small_bank):
    """A process replaying the scene bank never loads highway-env (nor matplotlib or pandas,
    which it brings): the bank holds the traffic, and the live scene is imported on use."""
    code = (
        "import sys, conclave_env\n"
        f"env = conclave_env.parallel_env(bank={str(small_bank)!r}, max_rounds=5)\n"
        "env.reset(seed=3)\n"
        "for _ in range(3):\n"
        "    env.step({a: env.action_space(a).sample() * 0 for a in env.agents})\n"
        "print(sorted(m for m in ('highway_env', 'matplotlib', 'pandas') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
