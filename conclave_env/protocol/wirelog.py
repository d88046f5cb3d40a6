"""WireLog: a round's wire transcript that holds each link-frame broadcast's common bytes once.

A sender's link frames of one step (echo, vote, BA) differ between receivers only in the
receiver name and the 16-byte tag (wire._links). At 48 participants one phase-king round puts
about 72,000 BA frames of about 2 KB on the air; kept whole, the transcript alone held about
150 MB (and two of them, the previous round's and the current one, were alive at once). The log
keeps such a group as (common part, receiver names, tags) and builds each frame's bytes when it
is read: the same bytes as the frame put on the air (``sealed_links`` in linkauth.py builds
them the same way), so iteration, indexing and equality are those of the list of
``(round, sender, receiver, bytes)`` tuples it stands for. Other frames are kept as they are.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterable, Iterator, Sequence
from itertools import accumulate
from typing import overload

from conclave_env.protocol.wire import HEADER, MAGIC, TAG, VERSION

Entry = tuple[int, str, str, bytes]
_PACK = HEADER.pack


class _Links:
    """One sender's link frames of one step: frame j is ``head(enc[j]) + common + tags[j]``."""

    __slots__ = ("common", "enc", "head_len", "receivers", "round", "sender", "tags", "code")

    def __init__(self, rnd, sender, receivers, enc, code, common, tags) -> None:
        self.round, self.sender, self.receivers = rnd, sender, receivers
        self.enc, self.code, self.common, self.tags = enc, code, common, tags
        self.head_len = len(common) + TAG  # the length field counts name, common, tag

    def __len__(self) -> int:
        return len(self.tags)

    def frame(self, j: int) -> bytes:
        name = self.enc[j]
        head = _PACK(MAGIC, VERSION, self.code, len(name) + self.head_len)
        return head + name + self.common + self.tags[j]

    def entry(self, j: int) -> Entry:
        return (self.round, self.sender, self.receivers[j], self.frame(j))

    def __iter__(self) -> Iterator[Entry]:
        rnd, sender, code, common, size = (
            self.round,
            self.sender,
            self.code,
            self.common,
            self.head_len,
        )
        for q, name, tag in zip(self.receivers, self.enc, self.tags, strict=True):
            head = _PACK(MAGIC, VERSION, code, len(name) + size)
            yield (rnd, sender, q, head + name + common + tag)


class WireLog(Sequence):
    """An append-only sequence of ``(round, sender, receiver, bytes)`` wire entries.

    Reads (iteration, ``len``, indexing, slicing, ``==`` with any sequence of entries) behave
    as those of the plain list of entries; link-frame groups added with ``add_links`` are
    stored compactly and their frames built on each read. ``freeze()`` ends the writing (the
    protocol freezes a round's log before it hands it out: later rounds never change it).
    """

    __slots__ = ("_ends", "_frozen", "_len", "_segs")

    def __init__(self, entries: Iterable[Entry] = ()) -> None:
        self._segs: list[Entry | _Links] = []
        self._len = 0
        self._ends: list[int] | None = None
        self._frozen = False
        self.extend(entries)

    # --- writing -------------------------------------------------------------------------
    def _writable(self) -> None:
        if self._frozen:
            raise TypeError("a frozen WireLog cannot be changed")
        self._ends = None

    def append(self, entry: Entry) -> None:
        self._writable()
        self._segs.append(entry)
        self._len += 1

    def extend(self, entries: Iterable[Entry]) -> None:
        self._writable()
        before = len(self._segs)
        self._segs.extend(entries)
        self._len += len(self._segs) - before

    def add_links(
        self,
        rnd: int,
        sender: str,
        receivers: Sequence[str],
        enc: Sequence[bytes],
        code: int,
        common: bytes,
        tags: Sequence[bytes],
    ) -> None:
        """``sender``'s frames to ``receivers`` (encoded names ``enc``, same order): the frame
        to receiver j is ``HEADER(code, length) + enc[j] + common + tags[j]``. The sequences
        are kept, not copied: the caller never changes them."""
        if not tags:
            return
        self._writable()
        self._segs.append(_Links(rnd, sender, receivers, enc, code, common, tags))
        self._len += len(tags)

    def freeze(self) -> WireLog:
        self._frozen = True
        return self

    # --- reading -------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._len

    def __iter__(self) -> Iterator[Entry]:
        for seg in self._segs:
            if type(seg) is _Links:
                yield from seg
            else:
                yield seg

    @overload
    def __getitem__(self, i: int) -> Entry: ...
    @overload
    def __getitem__(self, i: slice) -> list[Entry]: ...
    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self._len))]
        if i < 0:
            i += self._len
        if not 0 <= i < self._len:
            raise IndexError("WireLog index out of range")
        ends = self._ends
        if ends is None:
            sizes = (len(s) if type(s) is _Links else 1 for s in self._segs)
            ends = self._ends = list(accumulate(sizes))
        k = bisect_right(ends, i)
        seg = self._segs[k]
        if type(seg) is _Links:
            return seg.entry(i - (ends[k] - len(seg)))
        return seg

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sequence) or isinstance(other, str | bytes):
            return NotImplemented
        if len(other) != self._len:
            return False
        return all(a == b for a, b in zip(self, other, strict=True))

    __hash__ = None  # type: ignore[assignment]  # compares by contents, like a list

    def __repr__(self) -> str:
        return f"WireLog({self._len} entries)"

    def retained_bytes(self) -> int:
        """Bytes of frame data the log holds (each group's common part once): what it costs,
        against ``sum(len(d) for *_, d in log)`` that it stands for."""
        total, seen = 0, set()
        for seg in self._segs:
            if type(seg) is _Links:
                total += len(seg.common) + sum(map(len, seg.tags))
            elif id(seg[3]) not in seen:  # one bytes object sent to many: held once
                seen.add(id(seg[3]))
                total += len(seg[3])
        return total
