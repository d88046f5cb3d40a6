"""Latency of one authentication + consensus round of ConclaveProtocol; prints JSON.

Scenarios: 3 (t = 0, explicit), 6, 12, 24 and 48 participants, ~10 tracks per report, with the
default t = floor((n - 1) / 3) and with the one-step t = floor((n - 1) / 5), loss-free and at
10 % loss; growth exponents (log-log fits of the median round time against n) for the one-step
rounds, the default-t rounds (6-48) and the phase-king ones among them (12-48, where n <= 5t).
Also: the honest-views-agree rate at loss 0 / 1 / 5 / 10 / 20 % (no attacker, and
with a Byzantine participant that votes "undecided" to force phase king every round), the
round time when one participant sends hostile contents, the insider attacks on the agreement
(the last phase king over one slow honest link and over lossy links without retransmission;
an insider padding every link frame to the wire's list limit), and per-message authentication
by Ed25519 signature against a keyed-BLAKE2b link MAC (the numbers behind docs/protocol.md).
``--quick`` keeps the scenarios of up to 12 participants.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from conclave_env.participants import ParticipantInfo
from conclave_env.protocol import ChannelConfig, ConclaveProtocol, TransmitHooks, decode
from conclave_env.protocol.crypto import mac, sign
from conclave_env.protocol.wire import MAX_ENTRIES, BaMessage, VoteMessage
from conclave_env.report import SensingReport, TrackSet
from conclave_env.stages import Fault, Stage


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


def bench(
    cavs: int, cises: int, rounds: int, t: int | str | None = None, loss: float = 0.0
) -> dict:
    ps = roster(cavs, cises)
    names = [p.name for p in ps]
    proto = ConclaveProtocol(t=t, channel_config=ChannelConfig(loss=loss))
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
        "t": out.t,
        "loss": loss,
        "one_step": out.one_step,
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


class Undecided(Fault, TransmitHooks):
    """A Byzantine participant voting "undecided" on every slot: phase king every round."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] != 3:
            return packet
        msg = decode(packet)
        entries = tuple((a, v, False) for a, v, _ in msg.entries)
        return history.relink(VoteMessage(msg.round, msg.sender, msg.receiver, entries, msg.tag))


class LastKing(Fault, TransmitHooks):
    """Votes "undecided", omits its BA step-2 proposal, and as king sends "none" everywhere."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] not in (3, 5):
            return packet
        msg = decode(packet)
        if isinstance(msg, VoteMessage):
            entries = tuple((a, v, False) for a, v, _ in msg.entries)
        elif msg.step == 2:
            entries = ()
        elif msg.step == 3:
            entries = tuple((a, None) for a, _ in msg.entries)
        else:
            return packet
        return history.relink(_with_entries(msg, entries))


class Padder(Fault, TransmitHooks):
    """Pads every echo, vote and BA frame it sends to the wire's list limit (MAX_ENTRIES)."""

    stage = Stage.TRANSMIT

    def tamper_outgoing(self, sender, receiver, packet, history):
        if packet[3] not in (2, 3, 5):
            return packet
        msg = decode(packet)
        vote = isinstance(msg, VoteMessage)
        return history.relink(
            _with_entries(msg, msg.entries + _junk(MAX_ENTRIES - len(msg.entries), vote))
        )


_JUNK: dict[tuple[int, bool], tuple] = {}


def _junk(count: int, flagged: bool) -> tuple:
    """Junk entries (slots of no participant, holding nothing), built once per size."""
    hit = _JUNK.get((count, flagged))
    if hit is None:
        flag = (False,) if flagged else ()
        hit = _JUNK[count, flagged] = tuple((f"j{i:04d}", None, *flag) for i in range(count))
    return hit


def _with_entries(msg, entries):
    if isinstance(msg, BaMessage):
        return BaMessage(msg.round, msg.sender, msg.receiver, msg.phase, msg.step, entries, b"")
    return type(msg)(msg.round, msg.sender, msg.receiver, entries, b"")


def last_king(rounds: int) -> list[dict]:
    """The king of the last phase (n = 6, t = 1) against one slow honest link and against
    lossy links without retransmission: split rounds, dropped honest reports, who is named."""
    rows = []
    configs = [
        ("one honest link 30 ms", ChannelConfig(links={("cav_2", "cav_3"): (0.03, 0.0)})),
        ("one honest link 55 ms (beyond)", ChannelConfig(links={("cav_2", "cav_3"): (0.055, 0.0)})),
        ("loss 10 %, attempts 1 (beyond)", ChannelConfig(loss=0.1, attempts=1)),
        ("loss 20 %, attempts 1 (beyond)", ChannelConfig(loss=0.2, attempts=1)),
    ]
    for label, cc in configs:
        ps = roster(4, 2)
        names = [p.name for p in ps]
        proto = ConclaveProtocol(channel_config=cc)
        proto.reset(ps, np.random.default_rng(0))
        rng = np.random.default_rng(1)
        faults = (LastKing("K", ("cav_1",), 0.0, 0.0),)
        honest = [n for n in names if n != "cav_1"]
        split = dropped = 0
        named: set[str] = set()
        for r in range(rounds):
            out = proto.run_round(r, float(r), reports(names, r, rng, k=3), faults)
            split += len({out.views[q] for q in honest}) > 1
            dropped += sum(q not in out.agreed for q in honest)
            assert set(out.rejected) <= {"cav_1"}
            named |= set(out.rejected.values())
        rows.append(
            {
                "channel": label,
                "within_bound": cc.within_bound(tuple(names)),
                "rounds": rounds,
                "honest_views_split": split,
                "honest_reports_dropped": dropped,
                "king_reasons": sorted(named),
            }
        )
    return rows


def padding(rounds: int) -> dict:
    """Protocol round time with one insider padding every link frame, against the honest
    round (n = 6); the padder is rejected in its first round and revoked after."""
    ps = roster(4, 2)
    names = [p.name for p in ps]
    out = {}
    for label, faults in (("honest", ()), ("padder", (Padder("P", ("cav_1",), 0.0, 0.0),))):
        proto = ConclaveProtocol()
        proto.reset(ps, np.random.default_rng(0))
        rng = np.random.default_rng(1)
        data = [reports(names, r, rng) for r in range(rounds)]
        times, wire, first = [], [], None
        for r in range(rounds):
            t0 = time.perf_counter()
            res = proto.run_round(r, float(r), data[r], faults)
            times.append((time.perf_counter() - t0) * 1e3)
            wire.append(sum(len(d) for *_, d in res.transcript))
            first = dict(res.rejected) if first is None else first
        out[label] = {
            "first_round_ms": round(times[0], 3),
            "median_ms": round(float(np.median(times)), 3),
            "mean_ms": round(float(np.mean(times)), 3),
            "first_round_wire_bytes": wire[0],
            "rejected_first_round": first,
        }
    return out


def views_agree(loss: float, rounds: int, byzantine: bool) -> dict:
    """How often every honest participant ends the round with the same view (n = 6)."""
    ps = roster(4, 2)
    names = [p.name for p in ps]
    proto = ConclaveProtocol(channel_config=ChannelConfig(loss=loss))
    proto.reset(ps, np.random.default_rng(7))
    rng = np.random.default_rng(8)
    faults = (Undecided("X", ("cav_0",), 0.0, 0.0),) if byzantine else ()
    honest = [n for n in names if not (byzantine and n == "cav_0")]
    agree = status_ok = complete = 0
    for r in range(rounds):
        out = proto.run_round(r, float(r), reports(names, r, rng, k=3), faults)
        same = len({out.views[q] for q in honest}) == 1
        agree += same
        status_ok += same == (out.status == "agreed")
        complete += all(q in out.agreed for q in honest)
    return {
        "loss": loss,
        "byzantine_undecided": byzantine,
        "rounds": rounds,
        "honest_views_agree": round(agree / rounds, 4),
        "status_says_so": round(status_ok / rounds, 4),
        "every_honest_report_agreed": round(complete / rounds, 4),
    }


def hostile_round(rounds: int = 20) -> dict:
    """Round time (protocol only) when one participant sends each kind of hostile content."""
    ps = roster(4, 2)
    names = [p.name for p in ps]
    out = {}
    for kind in ("tracks_4096", "cov_1e300", "nan"):
        proto = ConclaveProtocol(revocation="none")  # checked every round, not revoked
        proto.reset(ps, np.random.default_rng(0))
        rng = np.random.default_rng(1)
        times = []
        for r in range(rounds):
            reps = reports(names, r, rng)
            rep = reps["cav_1"]
            if kind == "tracks_4096":
                rep = rep.with_tracks(reports(["cav_1"], r, rng, k=4096)["cav_1"].tracks)
            elif kind == "cov_1e300":
                tr = rep.tracks
                rep = rep.with_tracks(
                    TrackSet(
                        *(
                            tr.covariance * 1e300 if f == "covariance" else getattr(tr, f)
                            for f in (
                                "position",
                                "covariance",
                                "velocity",
                                "size",
                                "heading",
                                "confidence",
                            )
                        )
                    )
                )
            else:
                pos = rep.tracks.position.copy()
                pos[0, 0] = np.nan
                tr = rep.tracks
                rep = rep.with_tracks(
                    TrackSet(pos, tr.covariance, tr.velocity, tr.size, tr.heading, tr.confidence)
                )
            reps["cav_1"] = rep
            t0 = time.perf_counter()
            res = proto.run_round(r, float(r), reps)
            times.append((time.perf_counter() - t0) * 1e3)
            assert res.rejected == {"cav_1": "invalid-report"}
        out[kind] = {"median_ms": round(float(np.median(times)), 3), "max_ms": round(max(times), 3)}
    return out


def env_share(rounds: int) -> dict:
    """The protocol's share of the full CONClave env round (bank scenes, honest actions): the
    time inside ``ConclaveProtocol.run_round`` against the whole ``env.step``, per round."""
    import conclave_env

    inside = [0.0]
    run_round = ConclaveProtocol.run_round

    def timed(self, *args, **kw):
        t0 = time.perf_counter()
        try:
            return run_round(self, *args, **kw)
        finally:
            inside[0] += time.perf_counter() - t0

    env = conclave_env.parallel_env(scene="bank", defense="conclave", max_rounds=rounds + 20)
    env.reset(seed=0)
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    for _ in range(10):
        env.step(zeros)
    ConclaveProtocol.run_round = timed
    try:
        t0 = time.perf_counter()
        for _ in range(rounds):
            env.step(zeros)
        total = time.perf_counter() - t0
    finally:
        ConclaveProtocol.run_round = run_round
    return {
        "rounds": rounds,
        "round_ms": round(total / rounds * 1e3, 3),
        "protocol_ms": round(inside[0] / rounds * 1e3, 3),
        "rounds_per_s": round(rounds / total, 1),
    }


def env_padding(rounds: int, runs: int = 3) -> dict:
    """``env.step`` with one insider (cav_1) padding every link frame against the honest run
    (bank scenes, CONClave, honest actions, the same seed), alternated ``runs`` times: the
    first step (the padder's only unrevoked round) and the mean over ``rounds`` steps."""
    import conclave_env

    zeros = None
    out: dict[str, list] = {"honest": [], "padder": []}
    for _ in range(runs):
        for label in out:
            faults = [Padder("P", ("cav_1",), 0.0, 0.0)] if label == "padder" else []
            env = conclave_env.parallel_env(
                defense="conclave", faults=faults, max_rounds=rounds + 1
            )
            env.reset(seed=5)
            if zeros is None:
                zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
            times = []
            for _ in range(rounds):
                t0 = time.perf_counter()
                env.step(zeros)
                times.append((time.perf_counter() - t0) * 1e3)
            out[label].append((times[0], float(np.mean(times))))
    h, p = out["honest"], out["padder"]
    return {
        "rounds": rounds,
        "first_step_ms": {k: [round(x[0], 2) for x in v] for k, v in out.items()},
        "mean_step_ms": {k: [round(x[1], 2) for x in v] for k, v in out.items()},
        # the first run pays the process's warm-up (kernels, caches): read the later ones
        "first_step_ratio": [round(p[i][0] / h[i][0], 2) for i in range(runs)],
        "mean_step_ratio": [round(p[i][1] / h[i][1], 2) for i in range(runs)],
        "target": {"first_step_ratio_max": 1.5},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=200)
    ap.add_argument(
        "--env-only", action="store_true", help="only the protocol's share of the env round"
    )
    ap.add_argument("--quick", action="store_true", help="only scenarios of up to 12")
    ap.add_argument("--padding-only", action="store_true", help="only the padding insider's cost")
    args = ap.parse_args()
    if args.padding_only:
        rounds = min(args.rounds, 30)
        print(
            json.dumps({"padding": padding(rounds), "env_padding": env_padding(rounds)}, indent=2)
        )
        return
    if args.env_only:
        print(json.dumps({"env_round": env_share(args.rounds)}, indent=2))
        return
    scen = [(2, 1), (4, 2), (8, 4)] if args.quick else [(2, 1), (4, 2), (8, 4), (16, 8), (32, 16)]
    rows = []
    for c, s in scen:
        n = c + s
        rounds = args.rounds if n <= 12 else max(20, args.rounds // 10)
        t_default = 0 if n < 4 else None  # the default: the one-step bound (n > 5t)
        rows.append(bench(c, s, rounds, t_default))
        if n > 6:
            rows.append(bench(c, s, rounds, "max"))  # t = floor((n - 1) / 3): phase king
        rows.append(bench(c, s, rounds, t_default, loss=0.1))

    def exponent(sel: list[dict]) -> float:
        """Slope of log(median ms) against log(participants)."""
        n = np.log([r["participants"] for r in sel])
        return round(float(np.polyfit(n, np.log([r["median_ms"] for r in sel]), 1)[0]), 2)

    one_step = [r for r in rows if r["loss"] == 0 and r["one_step"]]
    # t = "max" (floor((n - 1) / 3)): one step at 6, phase king every round from 12 on
    most = [
        r
        for r in rows
        if r["loss"] == 0 and r["participants"] >= 6 and r["t"] == (r["participants"] - 1) // 3
    ]
    king = [r for r in most if not r["one_step"]]
    agree = [
        views_agree(loss, args.rounds, byz)
        for byz in (False, True)
        for loss in (0.0, 0.01, 0.05, 0.1, 0.2)
    ]
    print(
        json.dumps(
            {
                "scenarios": rows,
                "growth_exponent_one_step": exponent(one_step),
                "growth_exponent_t_max": exponent(most),
                "growth_exponent_phase_king": exponent(king),
                "views_agree": agree,
                "hostile_contents": hostile_round(),
                "last_king": last_king(min(args.rounds, 40)),
                "padding": padding(min(args.rounds, 30)),
                "env_padding": env_padding(min(args.rounds, 30)),
                "auth_choice": auth_choice(),
                "env_round": env_share(args.rounds),
                "target": {"n6_median_ms_max": 2.0, "hostile_round_ms_max": 50.0},
                "note": "shared 2-core machine: figures vary with load",
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
