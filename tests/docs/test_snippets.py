"""Every fenced ``python``, ``bash`` and ``shell`` block of README.md and docs/**/*.md runs.

Each block is one test, named by its page and the line of its opening fence. A block runs as a
user runs it, so no snippet can drift from the code:

- ``python``: written to a plain script file and run with this interpreter in a subprocess
  (no ``if __name__ == "__main__":`` guard is assumed);
- ``bash`` / ``shell``: run by bash in a subprocess with ``set -e``, with ``conclave`` on the
  PATH as ``python -m conclave_cli`` and this interpreter's folder first on the PATH.

The blocks of one page share one working folder and run in the page's order, as a reader runs
them (a later step may use what an earlier one wrote, such as a trained model). The folder is a
temporary one holding links to every top-level entry of the repository, so a block may read
``examples/...`` or ``docs/...`` as from a clone, and what it writes (``results/...``,
``runs/...``) lands in the temporary folder. The blocks use the scene
bank the pages speak of (``~/.cache/conclave-env``; ``CONCLAVE_DOCS_CACHE`` names another), not
the test suite's throwaway cache.

Every block test carries the ``docs`` marker, so the default ``pytest`` leaves them out and
``pytest -m docs`` runs the fast ones (``.ci/run`` does). The fence's info string carries the
stage: ```` ```bash slow ```` or ```` ```python slow ```` puts a block (a campaign, a training
run, an install) in the slow stage (``pytest -m "docs and slow"``).
``pip install`` commands run only in the slow stage and only with ``CONCLAVE_DOCS_PIP=1``
(elsewhere the environment under test is already installed), and a bare ``pytest`` command is
the suite this test belongs to, which CI runs as its own step. Blocks that are not meant to run
(output samples, file layouts) are fenced ```` ```text ````; ``toml`` and ``bibtex`` blocks are
not run either. ```` ```python requires=torchrl ```` (comma-separated modules) skips a block
where an optional package is not installed, naming it.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUN = {"python", "bash", "shell", "sh"}
FENCE = re.compile(r"^(?P<indent> *)(?P<ticks>`{3,})(?P<info>[^`]*)$")
FAST_TIMEOUT_S = 120
SLOW_TIMEOUT_S = 3600


@dataclass(frozen=True)
class Block:
    """One fenced block: its page, the line of its opening fence, its language, flags and code."""

    page: str
    line: int
    language: str
    flags: frozenset[str]
    code: str

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"


def pages() -> list[Path]:
    """README.md and every page under docs/, in a stable order."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def blocks_of(text: str, page: str) -> list[Block]:
    """The fenced blocks of a page (any language), with their info strings split into words."""
    found, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        ticks, indent = opening["ticks"], len(opening["indent"])
        words = opening["info"].split()
        body, j = [], i + 1
        while j < len(lines) and not re.match(rf"^ *{ticks}\s*$", lines[j]):
            body.append(lines[j][indent:] if lines[j][:indent].isspace() else lines[j])
            j += 1
        language = words[0].lower() if words else ""
        found.append(Block(page, i + 1, language, frozenset(words[1:]), "\n".join(body) + "\n"))
        i = j + 1
    return found


def runnable() -> list[Block]:
    """Every python/bash/shell block of every page."""
    out = []
    for path in pages():
        page = str(path.relative_to(ROOT))
        out += [b for b in blocks_of(path.read_text(), page) if b.language in RUN]
    return out


def missing_modules(block: Block) -> list[str]:
    """The modules a block's ``requires=`` flag names that this interpreter cannot import."""
    names = [n for f in block.flags if f.startswith("requires=") for n in f[9:].split(",") if n]
    return [n for n in names if importlib.util.find_spec(n) is None]


def params() -> list:
    out = []
    for b in runnable():
        marks = [pytest.mark.docs] + ([pytest.mark.slow] if "slow" in b.flags else [])
        if missing := missing_modules(b):
            marks.append(pytest.mark.skip(reason=f"needs {', '.join(missing)}"))
        out.append(pytest.param(b, id=b.id, marks=marks))
    return out


PIP_INSTALL = re.compile(r"\b(?:python -m )?pip install\b[^&;|\n]*")
BARE_PYTEST = re.compile(r"(^|&&|;|\|\|)\s*pytest\s*(?=$|&&|;|#)", re.M)


def shell_script(code: str, slow: bool) -> str:
    """The block as it runs here: pip installs only when asked, the suite's own command not."""
    if not (slow and os.environ.get("CONCLAVE_DOCS_PIP") == "1"):
        code = PIP_INSTALL.sub("true ", code)
    code = BARE_PYTEST.sub(lambda m: f"{m.group(1)} true ", code)
    return "set -euo pipefail\n" + code


def workspace(folder: Path) -> Path:
    """A folder that looks like the repository's root to a snippet, but takes what it writes."""
    for entry in ROOT.iterdir():
        if entry.name.startswith(".") or entry.name in {"results", "runs"}:
            continue
        (folder / entry.name).symlink_to(entry)
    bin_dir = folder / ".bin"
    bin_dir.mkdir()
    shim = bin_dir / "conclave"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m conclave_cli "$@"\n')
    shim.chmod(0o755)
    return bin_dir


def environment(bin_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PATH"] = os.pathsep.join([str(bin_dir), str(Path(sys.executable).parent), env["PATH"]])
    env["CONCLAVE_CACHE"] = os.environ.get(
        "CONCLAVE_DOCS_CACHE", str(Path.home() / ".cache" / "conclave-env")
    )
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MKL_NUM_THREADS", "1")
    env.pop("PYTEST_CURRENT_TEST", None)
    return env


def test_the_pages_have_blocks_to_run():
    """The extractor finds the README's loop and quick start (a broken parser finds nothing)."""
    ids = {(b.page, b.language) for b in runnable()}
    assert ("README.md", "python") in ids and ("README.md", "bash") in ids


def test_the_extractor_reads_fences_info_strings_and_indentation():
    page = "text\n```bash slow\nconclave eval\n```\n  ```python\n  x = 1\n  ```\n```text\nno\n```\n"
    found = blocks_of(page, "p.md")
    assert [(b.line, b.language, sorted(b.flags), b.code) for b in found] == [
        (2, "bash", ["slow"], "conclave eval\n"),
        (5, "python", [], "x = 1\n"),
        (8, "text", [], "no\n"),
    ]


def test_a_block_names_the_optional_modules_it_needs():
    block = Block("p.md", 1, "python", frozenset({"requires=json,no_such_module_here"}), "")
    assert missing_modules(block) == ["no_such_module_here"]


def test_installs_and_the_suite_itself_are_left_to_their_stages():
    block = "pip install -e . && conclave eval\npip install -e '.[test]' && pytest\n"
    script = shell_script(block, slow=False)
    assert "pip install" not in script and "pytest" not in script
    assert "true && conclave eval" in script


@pytest.fixture(scope="session")
def docs_bank(tmp_path_factory) -> None:
    """The default scene bank in the pages' cache, recorded before the first block if missing, so
    that no block's time limit includes a first-use recording."""
    env = environment(workspace(tmp_path_factory.mktemp("bank")))
    code = "from conclave_env.scene.bank import SceneBank; SceneBank.default(show_progress=False)"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=3600
    )
    assert done.returncode == 0, done.stderr[-3000:]


@pytest.fixture(scope="session")
def page_folders(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Per page, its working folder and the folder of the ``conclave`` shim, made on first use."""
    return {}


@pytest.mark.parametrize("block", params())
def test_block_runs(block: Block, docs_bank: None, page_folders, tmp_path_factory):
    if block.page not in page_folders:
        folder = tmp_path_factory.mktemp(re.sub(r"\W+", "-", block.page))
        page_folders[block.page] = (folder, workspace(folder))
    tmp_path, bin_dir = page_folders[block.page]
    slow = "slow" in block.flags
    if block.language == "python":
        script = tmp_path / "snippet.py"
        script.write_text(block.code)
        command = [sys.executable, str(script)]
    else:
        script = tmp_path / "snippet.sh"
        script.write_text(shell_script(block.code, slow))
        command = ["bash", str(script)]
    done = subprocess.run(
        command,
        cwd=tmp_path,
        env=environment(bin_dir),
        capture_output=True,
        text=True,
        timeout=SLOW_TIMEOUT_S if slow else FAST_TIMEOUT_S,
    )
    assert done.returncode == 0, (
        f"{block.id} ({block.language}) exited {done.returncode}\n"
        f"--- stdout\n{done.stdout[-3000:]}\n--- stderr\n{done.stderr[-3000:]}"
    )
