"""Which implementation runs the round's numeric stages: compiled kernels or the numpy reference.

Two implementations of the hot numeric parts of sensing and fusion exist side by side:

- ``"reference"``: the numpy code in ``conclave_env/sensing`` and ``conclave_env/defense``, the
  specification of every stage;
- ``"compiled"`` (the default): numba kernels (``conclave_env/kernels/compiled.py``) doing the
  same arithmetic in loops, one call per stage instead of dozens of small numpy calls.

They give the same verdicts; floats agree to rounding (the kernels sum in loop order and call
the C library's transcendentals, numpy uses SIMD ones), which ``tests/regression/
test_kernels.py`` checks on seeded episodes run both ways in one process.

The choice: ``ScenarioConfig(kernels=...)`` (``"auto"``, the default, reads the environment
variable ``CONCLAVE_KERNELS``, itself defaulting to ``"compiled"``). Without numba the compiled
choice falls back to the reference with a message on stderr. Kernels are compiled once per
install (numba's ``cache=True``, next to the module or under ``NUMBA_CACHE_DIR``); the process
that compiles them says so on stderr.
"""

from __future__ import annotations

import os
import sys
import time
from types import ModuleType

from conclave_env.errors import ConfigError

#: the implementations, and "auto" (the environment variable's, or compiled)
CHOICES = ("auto", "compiled", "reference")
ENV_VAR = "CONCLAVE_KERNELS"

_module: ModuleType | None = None
_unavailable: str | None = None
_said = False


def check(choice: object, field: str = "kernels") -> str:
    """``choice`` if it names an implementation, else ConfigError naming ``field``."""
    if not isinstance(choice, str) or choice not in CHOICES:
        raise ConfigError(field, f"must be one of {', '.join(map(repr, CHOICES))}, got {choice!r}")
    return choice


def resolve(choice: str | None = "auto") -> str:
    """The implementation that runs: ``"compiled"`` or ``"reference"``.

    ``"auto"`` (or None) reads ``CONCLAVE_KERNELS``; ``"compiled"`` becomes ``"reference"``
    (said once on stderr) when numba cannot be imported.
    """
    choice = "auto" if choice is None else check(choice)
    if choice == "auto":
        choice = check(os.environ.get(ENV_VAR, "compiled") or "compiled", ENV_VAR)
        if choice == "auto":
            choice = "compiled"
    if choice == "compiled" and kernels() is None:
        return "reference"
    return choice


def select(choice: str | None = "auto") -> ModuleType | None:
    """The compiled kernels' module if ``choice`` resolves to them, else None (the reference)."""
    return kernels() if resolve(choice) == "compiled" else None


def kernels() -> ModuleType | None:
    """The compiled kernels' module (imported and warmed once per process), None without numba."""
    global _module, _unavailable
    if _module is not None or _unavailable is not None:
        return _module
    try:
        from conclave_env.kernels import compiled
    except ImportError as err:  # numba missing or broken: the reference runs
        _unavailable = str(err)
        print(
            f"conclave-env: numba is not importable ({err}); the numpy reference kernels run "
            f"(pip install numba for the compiled ones, or set {ENV_VAR}=reference to "
            "silence this)",
            file=sys.stderr,
        )
        return None
    t0 = time.perf_counter()
    if compiled.warm_up():
        print(
            f"conclave-env: compiled the numeric kernels in {time.perf_counter() - t0:.1f} s "
            "(once: they are cached, later processes load them)",
            file=sys.stderr,
        )
    _module = compiled
    return _module


__all__ = ["CHOICES", "ENV_VAR", "check", "kernels", "resolve", "select"]
