"""The round's wire log: it reads as the list of frames put on the air, yet holds each link
broadcast's common bytes once (at 48 participants whole phase-king transcripts held ~150 MB)."""

from __future__ import annotations

import gc
import pickle
import types

import pytest

from conclave_env.protocol.wirelog import WireLog


def _large_bytes_reachable(roots, min_size: int = 256) -> int:
    """Total size of the distinct bytes objects of at least ``min_size`` reachable from
    ``roots`` (through containers and instances; modules, classes and code not followed)."""
    seen, stack, total = set(), list(roots), 0
    skip = (type, types.ModuleType, types.FunctionType, types.BuiltinFunctionType)
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, skip):
            continue
        seen.add(id(o))
        if isinstance(o, bytes | bytearray):
            total += len(o) if len(o) >= min_size else 0
            continue
        stack.extend(gc.get_referents(o))
    return total


def test_phase_king_round_keeps_a_fraction_of_its_wire_bytes(scenario):
    """12 participants, t = 3 (12 <= 5t): phase king every round, about 1 MB on the air, mostly
    BA frames that differ per receiver only in name and tag. Whatever the protocol and the
    round's outcome keep (last transcript, caches, outcome) must hold far less than that: the
    test fails if whole frames are retained again (a list or tuple copy of the transcript)."""
    sc = scenario(cavs=8, cises=4)
    for r in range(3):
        out = sc.step(r)
    assert out.ba_senders  # phase king ran
    wire = sum(len(d) for *_, d in out.transcript)
    assert wire > 500_000
    held = _large_bytes_reachable([sc.proto, out])
    assert held < wire / 2
    assert out.transcript.retained_bytes() < wire / 5
    assert sc.proto.last_transcript is out.transcript


def test_wire_log_reads_as_the_list_of_its_entries(scenario):
    sc = scenario(cavs=8, cises=4)
    sc.step(0)
    log = sc.step(1).transcript
    entries = list(log)
    assert len(log) == len(entries) > 1000
    assert log == entries and entries == log and log == tuple(entries)
    assert [log[i] for i in range(len(log))] == entries
    assert log[-1] == entries[-1] and log[-len(log)] == entries[0]
    assert log[5:900:7] == entries[5:900:7] and log[::-1] == entries[::-1]
    assert log != entries[:-1] and log != [*entries[:-1], (0, "x", "y", b"")]
    with pytest.raises(IndexError):
        log[len(log)]
    with pytest.raises(TypeError):
        log.append(entries[0])  # frozen: handed-out logs never change
    copy = pickle.loads(pickle.dumps(log))
    assert copy == entries and type(copy) is WireLog


def test_wire_log_of_plain_and_link_entries():
    log = WireLog([(0, "a", "b", b"xyz")])
    log.add_links(0, "a", ["b", "c"], [b"\x01b", b"\x01c"], 2, b"common", [b"T" * 16, b"U" * 16])
    log.add_links(0, "a", [], [], 2, b"none", [])  # nothing sent: no entry
    log.append((1, "c", "a", b"q"))
    frames = [d for *_, d in log]
    assert [(r, s, q) for r, s, q, _ in log] == [
        (0, "a", "b"),
        (0, "a", "b"),
        (0, "a", "c"),
        (1, "c", "a"),
    ]
    assert frames[1][:2] == b"CV" and frames[1][3] == 2
    assert frames[1].endswith(b"\x01bcommon" + b"T" * 16) and frames[2].endswith(b"U" * 16)
    assert int.from_bytes(frames[1][4:8], "little") == len(frames[1]) - 8
    assert log[2] == (0, "a", "c", frames[2]) and len(log) == 4
