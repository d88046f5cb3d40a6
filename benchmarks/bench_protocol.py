"""Latency of one authentication + consensus round of ConclaveProtocol; prints JSON.

Scenarios: 2 CAVs + 1 CIS, 4 CAVs + 2 CISs, and 12, 24, 48 participants, ~10 tracks per
report, honest loss-free channel. Also compares per-message authentication by Ed25519
signature against a keyed-BLAKE2b link MAC (the numbers behind docs/protocol.md's choice).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from conclave_env.defense.base import ParticipantInfo
from conclave_env.protocol import ConclaveProtocol
from conclave_env.protocol.crypto import mac, sign
from conclave_env.report import SensingReport, TrackSet


def roster(cavs: int, cises: int) -> tuple[ParticipantInfo, ...]:
    return tuple(ParticipantInfo(f"cav_{i}", "cav", ()) for i in range(cavs)) + tuple(
        ParticipantInfo(f"cis_{i}", "cis", ()) for i in range(cises)
    )


def reports(names, rnd: int, rng: np.random.Generator, k: int = 10) -> dict:
    out = {}
    for n in names:
        tr = TrackSet(
            rng.normal(size=(k, 2)),
            np.tile(np.eye(2), (k, 1, 1)),
            rng.normal(size=(k, 2)),
            np.ones((k, 2)),
            rng.normal(size=k),
            rng.random(k),
        )
        out[n] = SensingReport(n, rnd, float(rnd), rng.normal(size=3), np.eye(2), 1.0, tr)
    return out


def bench(cavs: int, cises: int, rounds: int) -> dict:
    ps = roster(cavs, cises)
    names = [p.name for p in ps]
    proto = ConclaveProtocol()
    proto.reset(ps, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    data = [reports(names, r, rng) for r in range(rounds)]
    proto.run_round(0, 0.0, data[0])  # warm-up: link keys
    times = []
    for r in range(1, rounds):
        t0 = time.perf_counter()
        out = proto.run_round(r, float(r), data[r])
        times.append((time.perf_counter() - t0) * 1e3)
        assert not out.rejected
    ts = np.array(times)
    return {
        "participants": len(ps),
        "cavs": cavs,
        "cises": cises,
        "rounds": len(ts),
        "median_ms": round(float(np.median(ts)), 3),
        "p90_ms": round(float(np.percentile(ts, 90)), 3),
        "wire_bytes_per_round": sum(len(d) for *_, d in out.transcript),
        "messages_per_round": len(out.transcript),
    }


def auth_choice(n: int = 6, repeats: int = 2000) -> dict:
    """Cost of authenticating one round's echo + vote frames with signatures vs link MACs."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    key = Ed25519PrivateKey.from_private_bytes(bytes(32))
    pub = key.public_key()
    frame = os.urandom(300)
    t0 = time.perf_counter()
    for _ in range(repeats):
        s = sign(key, b"x", frame[:32])
    sig_us = (time.perf_counter() - t0) / repeats * 1e6
    t0 = time.perf_counter()
    for _ in range(repeats):
        pub.verify(s, b"conclave/v1/sig/x/" + frame[:32])
    ver_us = (time.perf_counter() - t0) / repeats * 1e6
    k = os.urandom(32)
    t0 = time.perf_counter()
    for _ in range(repeats):
        mac(k, frame)
    mac_us = (time.perf_counter() - t0) / repeats * 1e6
    # per round, echo + vote: n broadcasts signed and verified once each (cached by digest),
    # versus n (n - 1) + n link frames each MAC'd and checked once.
    frames = 2 * n * (n - 1) + n
    return {
        "n": n,
        "ed25519_sign_us": round(sig_us, 1),
        "ed25519_verify_us": round(ver_us, 1),
        "mac_us": round(mac_us, 2),
        "signatures_ms_per_round": round(2 * n * (sig_us + ver_us) / 1e3, 3),
        "macs_ms_per_round": round(2 * frames * mac_us / 1e3, 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=200)
    args = ap.parse_args()
    scen = [(2, 1), (4, 2), (8, 4), (16, 8), (32, 16)]
    rows = [bench(c, s, args.rounds if c + s <= 12 else max(30, args.rounds // 4)) for c, s in scen]
    n = np.log([r["participants"] for r in rows])
    t = np.log([r["median_ms"] for r in rows])
    slope = float(np.polyfit(n, t, 1)[0])
    print(
        json.dumps(
            {
                "scenarios": rows,
                "growth_exponent": round(slope, 2),
                "auth_choice": auth_choice(),
                "target": {"n6_median_ms_max": 2.0, "growth_exponent_max": 2.0},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
