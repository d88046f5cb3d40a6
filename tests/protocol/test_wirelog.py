"""The round's wire log: it reads as the list of frames put on the air, yet holds each link
broadcast's common bytes once (at 48 participants whole phase-king transcripts held ~150 MB)."""

from __future__ import annotations

import gc
import pickle
import types

import pytest

from conclave_env.protocol import agreement, linkauth, wire
from conclave_env.protocol.wire import BaMessage, EchoMessage, VoteMessage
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
    sc = scenario(cavs=8, cises=4, t="max")  # t = 3: phase king every round
    for r in range(3):
        out = sc.step(r)
    assert out.ba_senders  # phase king ran
    wire = sum(len(d) for *_, d in out.transcript)
    assert wire > 500_000
    held = _large_bytes_reachable([sc.proto, out])
    assert held < wire / 2
    assert out.transcript.retained_bytes() < wire / 5
    assert sc.proto.last_transcript is out.transcript


def _record_what_is_sent(monkeypatch):
    """Record, for every WireLog, the entries its writers hand it, as they produced them: plain
    entries as given, and a link group's frames as ``sealed_heads`` built them for the air
    (``heads[j] + tags[j]``, what ``sealed_links`` sends), not as the log rebuilds them.

    Returns ``sent(log)``: (that log's entries in the order written, its link groups' sizes)."""
    logs: dict[int, tuple[WireLog, list, list]] = {}  # the log held: its id stays its own
    built: dict[int, list[bytes]] = {}  # id(tags) -> the heads built with them

    def of(log):
        return logs.setdefault(id(log), (log, [], []))

    def sealed_heads(*args):
        code, common, heads, tags = linkauth_sealed_heads(*args)
        built[id(tags)] = heads
        return code, common, heads, tags

    linkauth_sealed_heads = linkauth.sealed_heads
    monkeypatch.setattr(linkauth, "sealed_heads", sealed_heads)
    monkeypatch.setattr(agreement, "sealed_heads", sealed_heads)
    append, extend, add_links = WireLog.append, WireLog.extend, WireLog.add_links

    # each records what the log took (a frozen log refuses, and nothing is recorded)
    def rec_append(self, entry):
        append(self, entry)
        of(self)[1].append(entry)

    def rec_extend(self, entries):
        entries = list(entries)
        extend(self, entries)
        of(self)[1].extend(entries)

    def rec_add_links(self, rnd, sender, receivers, enc, code, common, tags):
        add_links(self, rnd, sender, receivers, enc, code, common, tags)
        if not tags:
            return  # nothing sent: no entry
        heads = built.pop(id(tags))
        assert len(heads) == len(tags) == len(receivers)
        frames = [h + t for h, t in zip(heads, tags, strict=True)]
        _, entries, groups = of(self)
        entries.extend((rnd, sender, q, f) for q, f in zip(receivers, frames, strict=True))
        groups.append(len(frames))

    monkeypatch.setattr(WireLog, "append", rec_append)
    monkeypatch.setattr(WireLog, "extend", rec_extend)
    monkeypatch.setattr(WireLog, "add_links", rec_add_links)
    return lambda log: of(log)[1:]


def test_wire_log_reads_as_the_frames_put_on_the_air(scenario, monkeypatch):
    """Iteration, indexing, slicing and equality of a round's log give the entries its writers
    sent, in order, with the bytes the senders built (an independent record of the round, see
    ``_record_what_is_sent``), link groups included; each link frame decodes to a message from
    its sender to its receiver that re-encodes (wire.encode, the reference encoder) to it."""
    sent = _record_what_is_sent(monkeypatch)
    sc = scenario(cavs=8, cises=4, t="max")  # t = 3: phase king every round
    sc.step(0)
    log = sc.step(1).transcript
    want, groups = sent(log)
    assert len(want) > 1000 and len(groups) > 10 and sum(groups) > len(want) / 2
    assert len(log) == len(want)
    assert list(log) == want
    assert log == want and want == log and log == tuple(want)
    assert [log[i] for i in range(len(log))] == want
    assert log[-1] == want[-1] and log[-len(log)] == want[0]
    assert log[5:900:7] == want[5:900:7] and log[::-1] == want[::-1]
    assert log != want[:-1] and log != [*want[:-1], (0, "x", "y", b"")]
    links = 0
    for rnd, sender, receiver, data in log:
        msg = wire.decode(data)
        if isinstance(msg, EchoMessage | VoteMessage | BaMessage):
            assert (rnd, msg.sender, msg.receiver) == (1, sender, receiver)
            assert wire.encode(msg) == data
            links += 1
    assert links == sum(groups)  # no faults: every link frame went out in a link group
    with pytest.raises(IndexError):
        log[len(log)]
    with pytest.raises(TypeError):
        log.append(want[0])  # frozen: handed-out logs never change
    copy = pickle.loads(pickle.dumps(log))
    assert copy == want and type(copy) is WireLog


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
