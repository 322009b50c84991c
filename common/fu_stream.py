"""The compact FU stream: FU events as a few small integers each, delta-coded per connection.

An FU message on the wire is one msgpack array of small integers (see
`wire.FuBatch`); this module turns batches of `FuEvent`s into those
integers and back. Everything about an FU that the receiver can infer is
left out, which is what keeps the FU stream under a kilobit per second at a
dozen FUs a second:

- sequence numbers are implicit: each new FU is the one after the last;
- times are centiseconds (the analysis works on 10 ms frames), a new FU's
  start relative to the FU before it, a revision's as a shift;
- ends are implicit: FUs are contiguous (silence is the FU ``rest``), so an
  FU ends where the next starts; only the last FU of a stream gets an
  explicit end (`encode(..., final=True)`);
- revision numbers are implicit: each revision record is the next one.

Records (the first integer says which):

    0..63    NEW          FU index, start delta, emit delay   (emitted_at = start + delay)
    64..79   REVISE FU    the FU (code - 64) places before the newest is now: FU index
    80..95   REVISE START the FU (code - 80) places back now starts: start shift
    96       SYNC         absolute sequence number, start (cs) of the FU before the next NEW
    97       END          the FU `back` places before the newest ends at start + duration (cs)
    98..113  REVISE BOTH  the FU (code - 98) places back: FU index, start shift

A stream starts with SYNC (the encoder sends one at the start of every
connection and whenever the peer (re)joins), so a receiver that joins late
or after a reconnect resynchronises on the next SYNC; records before the
first SYNC are refused, and FUs from before a SYNC can no longer be
revised. Small integers cost one msgpack byte (-32..127), so a typical NEW
is 3 bytes and a revision 2 (3 when it changes both the FU and its start).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from .errors import InvalidField
from .events import FuEvent
from .fu import FU_NAMES

NEW_MAX = 63
REVISE_FU = 64
REVISE_START = 80
REVISE_BOTH = 98
REVISE_MAX_BACK = 15
SYNC = 96
END = 97
#: The largest start delta, shift or delay a record carries (cs); beyond it the encoder syncs.
MAX_DELTA_CS = 2**31 - 1  # msgpack int32: any call shorter than 248 days
MAX_SEQ = 2**32 - 1
MAX_CS = 2**40

_FU_INDEX = {name: i for i, name in enumerate(FU_NAMES)}
assert len(FU_NAMES) <= NEW_MAX + 1


def to_cs(seconds: float) -> int:
    return int(round(seconds * 100))


@dataclass
class _Known:
    seq: int  # the wire sequence number
    start_cs: int
    fu: str
    revision: int = 0
    end_cs: int | None = None


class FuStreamEncoder:
    """Sender side: FU events (any `seq` numbering) to records; one encoder per connection."""

    def __init__(self, keep: int = REVISE_MAX_BACK + 1) -> None:
        self._wire_seq: dict[int, int] = {}  # event seq -> wire seq
        self._known: deque[_Known] = deque(maxlen=keep)
        self._next_seq = 0
        self._base = 0  # start (cs) a NEW is relative to when no FU is known since the SYNC
        self._synced = False
        self.dropped_revisions = 0

    def reset(self) -> None:
        """A new connection or a new peer: the next FU starts with SYNC.

        FUs sent before it can no longer be revised (the decoder forgets them).
        """
        self._synced = False

    def encode(self, events: Iterable[FuEvent], final: bool = False) -> list[int]:
        """Records for `events`; ends only with `final` (the end of the stream)."""
        out: list[int] = []
        for event in events:
            if event.seq in self._wire_seq:
                out += self._revise(event, final)
            else:
                out += self._new(event, final)
        return out

    def _last_start(self) -> int:
        return self._known[-1].start_cs if self._known else self._base

    def _sync(self, base_cs: int) -> list[int]:
        self._synced = True
        self._known.clear()
        self._base = base_cs
        return [SYNC, self._next_seq, base_cs]

    def _new(self, event: FuEvent, final: bool) -> list[int]:
        out: list[int] = []
        start = to_cs(event.start)
        delay = max(0, to_cs(event.emitted_at) - start) if event.emitted_at is not None else 0
        if not self._synced:
            out += self._sync(start)
        delta = start - self._last_start()
        seq = self._next_seq
        self._next_seq += 1
        self._wire_seq[event.seq] = seq
        self._known.append(_Known(seq, start, event.fu))
        out += [_FU_INDEX[event.fu], delta, min(delay, MAX_DELTA_CS)]
        if final and event.end is not None:
            out += self._end(self._known[-1], to_cs(event.end))
        return out

    def _revise(self, event: FuEvent, final: bool) -> list[int]:
        seq = self._wire_seq[event.seq]
        if not self._synced or not self._known:
            self.dropped_revisions += 1
            return []
        newest = self._known[-1].seq
        back = newest - seq
        known = next((k for k in self._known if k.seq == seq), None)
        if known is None or back > REVISE_MAX_BACK:
            self.dropped_revisions += 1
            return []
        out: list[int] = []
        start = to_cs(event.start)
        shift = start - known.start_cs
        if event.fu != known.fu and shift:
            out += [REVISE_BOTH + back, _FU_INDEX[event.fu], shift]
        elif event.fu != known.fu:
            out += [REVISE_FU + back, _FU_INDEX[event.fu]]
        elif shift:
            out += [REVISE_START + back, shift]
        known.fu, known.start_cs = event.fu, start
        if final and event.end is not None and seq == newest and to_cs(event.end) != known.end_cs:
            out += self._end(known, to_cs(event.end))
        return out

    def _end(self, known: _Known, end_cs: int) -> list[int]:
        end_cs = max(end_cs, known.start_cs + 1)  # an FU lasts at least 10 ms on the wire
        known.end_cs = end_cs
        return [END, self._known[-1].seq - known.seq, end_cs - known.start_cs]


class FuStreamDecoder:
    """Receiver side: records to `FuEvent`s with absolute seq, revision and times."""

    def __init__(self, keep: int = REVISE_MAX_BACK + 1) -> None:
        self._known: deque[_Known] = deque(maxlen=keep)
        self._next_seq: int | None = None
        self._sync_start = 0
        self.refused_before_sync = 0

    def decode(self, records: Sequence[int]) -> list[FuEvent]:
        out: list[FuEvent] = []
        i = 0
        n = len(records)

        def take(count: int) -> list[int]:
            nonlocal i
            if i + count > n:
                raise InvalidField("FU batch ends in the middle of a record")
            values = list(records[i : i + count])
            i += count
            return values

        while i < n:
            code = take(1)[0]
            if code == SYNC:
                seq, start = take(2)
                if not (0 <= seq <= MAX_SEQ and 0 <= start <= MAX_CS):
                    raise InvalidField("FU batch SYNC out of range")
                self._next_seq = seq
                self._sync_start = start
                self._known.clear()
            elif 0 <= code <= NEW_MAX:
                delta, delay = take(2)
                if self._next_seq is None:
                    self.refused_before_sync += 1
                    continue
                out.append(self._new(code, delta, delay))
            elif REVISE_FU <= code <= REVISE_FU + REVISE_MAX_BACK:
                (index,) = take(1)
                if self._next_seq is None:
                    self.refused_before_sync += 1
                    continue
                out.append(self._revise(code - REVISE_FU, index, 0))
            elif REVISE_START <= code <= REVISE_START + REVISE_MAX_BACK:
                (shift,) = take(1)
                if self._next_seq is None:
                    self.refused_before_sync += 1
                    continue
                out.append(self._revise(code - REVISE_START, None, shift))
            elif REVISE_BOTH <= code <= REVISE_BOTH + REVISE_MAX_BACK:
                index, shift = take(2)
                if self._next_seq is None:
                    self.refused_before_sync += 1
                    continue
                out.append(self._revise(code - REVISE_BOTH, index, shift))
            elif code == END:
                back, duration = take(2)
                if self._next_seq is None:
                    self.refused_before_sync += 1
                    continue
                out.append(self._end(back, duration))
            else:
                raise InvalidField(f"FU batch has an unknown record code {code}")
        return out

    @staticmethod
    def _fu(index: int) -> str:
        if not 0 <= index < len(FU_NAMES):
            raise InvalidField(f"FU batch names FU index {index}, there are {len(FU_NAMES)}")
        return FU_NAMES[index]

    def _event(self, k: _Known, delay_cs: int | None = None) -> FuEvent:
        start = k.start_cs / 100
        end = None if k.end_cs is None else k.end_cs / 100
        emitted = None if delay_cs is None else (k.start_cs + delay_cs) / 100
        if start < 0 or (end is not None and end <= start):
            raise InvalidField(f"FU batch gives FU {k.fu} times {start}..{end}")
        return FuEvent(k.fu, start, end, k.seq, k.revision, emitted)

    def _new(self, index: int, delta: int, delay: int) -> FuEvent:
        assert self._next_seq is not None
        if not -MAX_DELTA_CS <= delta <= MAX_DELTA_CS or not 0 <= delay <= MAX_DELTA_CS:
            raise InvalidField("FU batch NEW record out of range")
        base = self._known[-1].start_cs if self._known else self._sync_start
        known = _Known(self._next_seq, base + delta, self._fu(index))
        self._next_seq += 1
        self._known.append(known)
        return self._event(known, delay)

    def _find(self, back: int) -> _Known:
        if not self._known or back >= len(self._known):
            raise InvalidField(f"FU batch revises an FU {back} places back, {len(self._known)} are known")
        return self._known[-1 - back]

    def _revise(self, back: int, index: int | None, shift: int) -> FuEvent:
        if not -MAX_DELTA_CS <= shift <= MAX_DELTA_CS:
            raise InvalidField("FU batch REVISE record out of range")
        known = self._find(back)
        if index is not None:
            known.fu = self._fu(index)
        known.start_cs += shift
        known.revision += 1
        return self._event(known)

    def _end(self, back: int, duration: int) -> FuEvent:
        if not 0 <= back <= REVISE_MAX_BACK or not 0 < duration <= MAX_DELTA_CS:
            raise InvalidField("FU batch END record out of range")
        known = self._find(back)
        known.end_cs = known.start_cs + duration
        known.revision += 1
        return self._event(known)
