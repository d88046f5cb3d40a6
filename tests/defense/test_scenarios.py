"""End-to-end trust stages on the synthetic intersection with perception faults."""

from __future__ import annotations

import numpy as np
import pytest
from defense_synth import SyntheticScene

from attacks.perception import PERCEPTION_FAULTS
from conclave_env.defense.trust_conclave import ConclaveTrust
from conclave_env.defense.trust_trupercept import TruPerceptTrust

START, ROUNDS = 40.0, 90


def trace(stage, fault):
    scene = SyntheticScene(np.random.default_rng(0), n_vehicles=18)
    stage.reset(scene.participants, np.random.default_rng(1))
    trust, flags = [], []
    for k in range(ROUNDS):
        out = stage.score(k, scene.time, scene.reports(k, (fault,) if fault else ()))
        trust.append([out.trust[n] for n in stage.names])
        flags.append([out.flagged[n] for n in stage.names])
        scene.step()
    return np.array(trust), np.array(flags), stage.names.index("cav_1")


@pytest.mark.parametrize("fid,severity", [("E2", 3.0), ("E4", 0.5), ("E14", 3.0)])
def test_conclave_detects_the_faulty_cav(fid: str, severity: float) -> None:
    fault = PERCEPTION_FAULTS[fid](fid, ("cav_1",), severity, START)
    trust, flags, i = trace(ConclaveTrust(), fault)
    k0 = int(START)
    assert np.isfinite(trust[k0 - 1, i])
    assert trust[k0:, i].max() >= 1.2 * trust[k0 - 1, i]  # the paper's rule
    assert flags[k0:, i].any()
    honest = np.delete(np.arange(trust.shape[1]), i)
    assert not flags[:, honest].any()


def test_conclave_no_fault_no_flag() -> None:
    _, flags, _ = trace(ConclaveTrust(), None)
    assert not flags.any()


def test_trupercept_detects_spoofed_location() -> None:
    # TruPercept matches by fusion track: a spoofer shifting its tracks is seen once the shift
    # breaks the association (6 m; 3 m stays inside the gate for most tracks: 0.9x)
    fault = PERCEPTION_FAULTS["E14"]("E14", ("cav_1",), 6.0, START, shift_tracks=True)
    trust, _, i = trace(TruPerceptTrust(), fault)
    k0 = int(START)
    assert trust[k0:, i].min() <= 0.8 * trust[k0 - 1, i]
