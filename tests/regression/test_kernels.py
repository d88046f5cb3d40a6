"""The compiled kernels against the numpy reference, on the same seeded episodes in one run.

Each episode is played twice in this process, with ``kernels="reference"`` and with
``kernels="compiled"``; every round's verdicts must be equal (each participant's flag, status
and reason, the rejections, the agreement, the fused track count and ids, every observation's
shape) and every float (trust scores, rewards, observations, infos, fused tracks) within
``RTOL`` relative (``ATOL`` absolute near zero). The default cases take seconds; the
``slow`` case plays every defense against every catalogue fault.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

import conclave_env
from conclave_env import kernels
from tests.regression.equivalence import case_actions, case_faults

RTOL = 1e-9
ATOL = 1e-12
#: fused tracks (positions, covariances, velocities) and the distances measured on them (the
#: attacker's position damage, the picture's RMSE): the information-form combination of
#: reporters' gains over a diffuse prior amplifies the last bits' rounding by its condition
#: number, so a fused value may differ by a few parts in 1e8 without any association changing
FUSED_RTOL = 1e-6
FUSED_ATOL = ATOL
FUSED_PATHS = ("fused", "reward_position_m", "rmse_m")
#: float32 observations: two units in the last place (a float64 differing by 1e-12 may round
#: to a neighbouring float32), and 1e-9 absolute for values near 0 that are differences
F32_RTOL = 2.0**-22
F32_ATOL = 1e-9

pytestmark = pytest.mark.skipif(
    kernels.kernels() is None, reason="numba is not importable: no compiled kernels to compare"
)


def play(bank, defense: str, case: str, kernel: str, rounds: int, seed: int = 7) -> list:
    """Every round's outputs of one seeded episode: (obs, rewards, terms, truncs, infos,
    verdicts, rejected, agreement, fused track ids, fused positions, covariances)."""
    env = conclave_env.parallel_env(
        defense=defense,
        faults=case_faults(case),
        info_level="full",
        bank=bank,
        max_rounds=rounds,
        kernels=kernel,
    )
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    while env.agents:
        step = env.step(case_actions(env, case, rng))
        last = env.unwrapped.last_round
        v = last.verdict
        verdicts = {n: (p.trust, p.flagged, p.status, p.reason) for n, p in v.participants.items()}
        f = v.fused
        fused = {"position": f.position, "covariance": f.covariance, "velocity": f.velocity}
        out.append((*step, verdicts, v.agreement, sorted(v.agreed), {"fused": fused}))
    env.close()
    return out


def differences(ref, got, path: str = "") -> list[str]:
    """Where ``got`` departs from ``ref``: exact for everything but floats, RTOL for floats
    (FUSED_RTOL under ``FUSED_PATHS``, F32_RTOL for float32 arrays)."""
    fused = any(k in path for k in FUSED_PATHS)
    if isinstance(ref, dict):
        if not isinstance(got, dict) or set(ref) != set(got):
            return [f"{path}: keys {sorted(map(str, ref))} != {sorted(map(str, got or {}))}"]
        return [d for k in ref for d in differences(ref[k], got[k], f"{path}/{k}")]
    if isinstance(ref, list | tuple):
        if not isinstance(got, list | tuple) or len(ref) != len(got):
            return [f"{path}: length {len(ref)} != {len(got) if hasattr(got, '__len__') else got}"]
        return [d for i, (a, b) in enumerate(zip(ref, got, strict=True)) for d in
                differences(a, b, f"{path}[{i}]")]  # fmt: skip
    if isinstance(ref, np.ndarray) or isinstance(got, np.ndarray):
        a, b = np.asarray(ref), np.asarray(got)
        if a.shape != b.shape or a.dtype.kind != b.dtype.kind:
            return [f"{path}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"]
        if a.dtype.kind == "f":
            f32 = a.dtype == np.float32
            rtol = FUSED_RTOL if fused else F32_RTOL if f32 else RTOL
            atol = FUSED_ATOL if fused else F32_ATOL if f32 else ATOL
            bad = ~np.isclose(a, b, rtol=rtol, atol=atol, equal_nan=True)
            if bad.any():
                i = tuple(np.argwhere(bad)[0])
                return [f"{path}{list(i)}: {a[i]!r} != {b[i]!r} ({int(bad.sum())} elements)"]
            return []
        return [] if np.array_equal(a, b) else [f"{path}: arrays differ"]
    if isinstance(ref, float) and isinstance(got, float):
        if math.isnan(ref) and math.isnan(got):
            return []
        rtol, atol = (FUSED_RTOL, FUSED_ATOL) if fused else (RTOL, ATOL)
        return [] if math.isclose(ref, got, rel_tol=rtol, abs_tol=atol) else [
            f"{path}: {ref!r} != {got!r}"
        ]  # fmt: skip
    return [] if type(ref) is type(got) and ref == got else [f"{path}: {ref!r} != {got!r}"]


def compare(bank, defense: str, case: str, rounds: int) -> list[str]:
    ref = play(bank, defense, case, "reference", rounds)
    got = play(bank, defense, case, "compiled", rounds)
    return differences(ref, got, f"{defense}/{case}")


#: fast cases: three defenses, fault-free, an attacker's random actions and three fault stages
FAST = (
    ("conclave", "fault-free"),
    ("conclave", "E1"),
    ("trupercept", "E4"),
    ("none", "actions"),
)


@pytest.mark.parametrize(("defense", "case"), FAST)
def test_compiled_equals_reference(small_bank, defense, case):
    assert compare(small_bank, defense, case, 40) == []


CASES = ("fault-free", "actions") + tuple(f"E{i}" for i in range(1, 15))

#: episodes whose fused picture amplifies rounding far past FUSED_RTOL with no association
#: changing: the unauthenticated wire's fusion of a silent peer's gap (E12) and of a replayed
#: previous round (E13), under TruPercept and none. The numpy reference differs from itself as
#: much there when only the BLAS kernels change (OPENBLAS_CORETYPE=Sandybridge: 46 and 586
#: differing values in these 70 rounds; under E13 up to 0.4 mm in the fused positions and
#: 9e-6 in the observations, against 0.6 mm and 1.6e-5 for the compiled kernels), so for them
#: floats of the picture and observations are compared to SENSITIVE_RTOL or SENSITIVE_ATOL;
#: verdicts, trust scores and rewards keep their tolerances.
SENSITIVE = {(d, c) for d in ("trupercept", "none") for c in ("E12", "E13")}
SENSITIVE_RTOL = 1e-4
SENSITIVE_ATOL = 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("defense", ("conclave", "trupercept", "none", "plain"))
@pytest.mark.parametrize("case", CASES)
def test_compiled_equals_reference_every_fault(small_bank, defense, case, monkeypatch):
    if (defense, case) in SENSITIVE:
        for name in ("FUSED_RTOL", "F32_RTOL"):
            monkeypatch.setattr(sys.modules[__name__], name, SENSITIVE_RTOL)
        for name in ("FUSED_ATOL", "F32_ATOL"):
            monkeypatch.setattr(sys.modules[__name__], name, SENSITIVE_ATOL)
    assert compare(small_bank, defense, case, 70) == []


def test_the_choice_is_made_and_checked(monkeypatch):
    """``kernels`` selects the implementation; ``auto`` reads CONCLAVE_KERNELS; bad values raise
    ConfigError naming the field."""
    from conclave_env.errors import ConfigError

    assert kernels.resolve("reference") == "reference"
    assert kernels.resolve("compiled") == "compiled"
    monkeypatch.setenv(kernels.ENV_VAR, "reference")
    assert kernels.resolve("auto") == "reference"
    monkeypatch.delenv(kernels.ENV_VAR)
    assert kernels.resolve("auto") == "compiled"
    with pytest.raises(ConfigError, match="kernels"):
        conclave_env.ScenarioConfig.create(kernels="fast")
    monkeypatch.setenv(kernels.ENV_VAR, "fast")
    with pytest.raises(ConfigError, match=kernels.ENV_VAR):
        kernels.resolve("auto")


def _random_graph(rng: np.random.Generator, n_rows: int, n_cols: int, density: float):
    pairs = [(i, j) for i in range(n_rows) for j in range(n_cols) if rng.random() < density]
    if not pairs:
        pairs = [(0, 0)]
    row, col = (np.array(v, dtype=np.int64) for v in zip(*pairs, strict=True))
    return row, col, rng.lognormal(0.0, 2.0, row.size)


@pytest.mark.parametrize("seed", range(6))
def test_association_marginals_kernel(seed):
    """The compiled JPDA marginals equal the reference on random clusters: stars, small
    clusters, exact enumeration of larger ones and loopy belief propagation past ``max_exact``."""
    from conclave_env.defense.jpda import SMALL_PAIRS, association_marginals

    k = kernels.kernels()
    rng = np.random.default_rng(seed)
    for n_rows, n_cols, density in ((3, 3, 0.5), (6, 5, 0.5), (8, 8, 0.35), (12, 10, 0.3)):
        row, col, ratio = _random_graph(rng, n_rows, n_cols, density)
        ref = association_marginals(row, col, ratio, n_rows, n_cols)
        got = k.marginals(row, col, ratio, n_rows, n_cols, 8, 20000, SMALL_PAIRS)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_visible_fraction_kernel(seed):
    """The compiled occlusion model gives the reference's visible fractions, ray for ray."""
    from conclave_env.sensing.visibility import _CULL_MARGIN, visible_fraction

    rng = np.random.default_rng(seed)
    n_s, n = 5, 14
    sensors = rng.uniform(-30, 30, (n_s, 2))
    center = rng.uniform(-30, 30, (n, 2))
    length, width = rng.uniform(3, 6, n), rng.uniform(1.5, 2.5, n)
    heading = rng.uniform(-np.pi, np.pi, n)
    valid = rng.random(n) < 0.9
    own = rng.integers(-1, n, n_s)
    ref = visible_fraction(sensors, center, length, width, heading, valid, own, 8)
    got = kernels.kernels().visible_fraction(
        sensors, center, length, width, heading, valid, own, 8, _CULL_MARGIN
    )
    np.testing.assert_array_equal(got, ref)


def test_without_numba_the_reference_runs_and_says_so(tmp_path):
    """With numba not importable, "compiled" resolves to the reference, with a message."""
    import subprocess

    code = (
        "import sys; sys.modules['numba'] = None\n"
        "from conclave_env import kernels\n"
        "print(kernels.resolve('compiled'), kernels.resolve('auto'))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.split() == ["reference", "reference"]
    assert out.stderr.count("numba is not importable") == 1
