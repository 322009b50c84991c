"""The FU occurrences a sender has emitted, and how a new hypothesis revises them.

A recogniser changes its mind: the tail of a partial hypothesis is relabelled,
boundaries shift by a frame, two phones merge. `FuTrack` turns each new
hypothesis ("proposal") into the fewest `FuEvent`s that bring the receiver's
view up to date, while keeping each occurrence's `seq` (and so its first
emission time) when the proposal still contains it.

Matching is a monotonic alignment of the tentative occurrences with the
proposed spans that maximises time overlap (plus a small bonus for the same
FU); what is left between two matched pairs is paired in order. A proposed
span with no occurrence becomes a new occurrence. An occurrence with no
proposed span cannot be deleted (a `FuEvent` can only be replaced), so it
is *retired*: revised into a 1 ms ``h`` just before a neighbouring span.
``h`` takes the position of the FU after it, and a span that short is held,
never interpolated (eq. 1 gives n = 0), so a retired occurrence barely
changes the trajectory (its neighbour is 1 ms shorter, which can move eq.
1's frame count by one). `is_retired` recognises them, for
displays that want to hide them.

Everything before `settled_until` is final: `settle()` fixes a region with
the final hypothesis (for example a forced alignment) and later proposals
only touch what comes after it. Pure and synchronous: no recogniser, no
clock, no threads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from lipsynch.common.events import FuEvent
from lipsynch.common.fu import CLOSED_FUS, FOLLOWING_FU, REST

#: Length of a retired occurrence (seconds).
RETIRED_S = 0.001
#: Proposed spans shorter than this (after clipping to the settled boundary) are dropped.
MIN_SPAN_S = 0.005
#: What the settled boundary leaves of a span, if shorter, is given to the next span.
MIN_SLIVER_S = 0.03
_SAME_FU_BONUS = 0.02
#: Matching favours an occurrence that starts where the proposed span starts: it was
#: emitted when that start was first seen, so keeping it keeps the emit latency low.
_START_WINDOW_S = 0.06
_START_WEIGHT = 0.05
#: ... and one the receiver has known since (nearly) the span's start: an occurrence emitted
#: within ON_TIME_S of the start is the one worth keeping for it.
ON_TIME_S = 0.15
_ON_TIME_BONUS = 0.1


@dataclass(frozen=True)
class Proposal:
    """One span of a hypothesis: `end` None for the still-open last one."""

    fu: str
    start: float
    end: float | None = None


@dataclass
class _Occurrence:
    seq: int
    fu: str
    start: float
    end: float | None
    revision: int = 0
    retired: bool = False
    final: bool = False
    host: int | None = None  # for a retired one: the seq whose edge it sits on
    side: int = 0  # -1 before its host, +1 after
    shown_start: float = 0.0  # start/end as sent: the span, less the room its retired ones take
    shown_end: float | None = None
    sent: tuple[str, float, float | None] | None = field(default=None)
    first_sent: float | None = None  # media time of its first emission


def is_retired(event: FuEvent) -> bool:
    """True for the 1 ms ``h`` a retired occurrence is revised into."""
    return event.fu == FOLLOWING_FU and event.end is not None and event.end - event.start <= RETIRED_S * 1.5


def merge_proposals(items: Sequence[Proposal]) -> list[Proposal]:
    """Join neighbours with the same FU and make the spans contiguous."""
    out: list[Proposal] = []
    for p in items:
        if out and out[-1].fu == p.fu:
            out[-1] = Proposal(p.fu, out[-1].start, p.end)
            continue
        if out and out[-1].end != p.start:
            out[-1] = Proposal(out[-1].fu, out[-1].start, p.start)
        out.append(p)
    return [p for p in out if p.end is None or p.end - p.start > 1e-9]


def _overlap(a0: float, a1: float | None, b0: float, b1: float | None, horizon: float) -> float:
    hi = min(horizon if a1 is None else a1, horizon if b1 is None else b1)
    return max(0.0, hi - max(a0, b0))


class FuTrack:
    """Occurrences and their revisions; see the module docstring."""

    def __init__(self, absorb_s: float = 0.0) -> None:
        #: settle() gives final spans up to this long that no occurrence carries to a neighbour
        self.absorb_s = absorb_s
        self._occ: list[_Occurrence] = []  # time order (retired ones included)
        self._next_seq = 0
        self._last_final: _Occurrence | None = None
        self.settled_until = 0.0

    # -- queries -------------------------------------------------------------------

    @property
    def occurrences(self) -> int:
        return len(self._occ)

    def tentative_start(self) -> float:
        return self.settled_until

    # -- updates -------------------------------------------------------------------

    def propose(self, proposals: Sequence[Proposal], now: float) -> list[FuEvent]:
        """Replace the tentative part (after `settled_until`) by `proposals`."""
        clipped = self._clip(proposals)
        tentative = [o for o in self._occ if not o.final and not o.retired]
        self._reconcile(tentative, clipped, final=False, now=now)
        return self._changes(now)

    def settle(self, proposals: Sequence[Proposal], until: float, now: float) -> list[FuEvent]:
        """Fix [settled_until, until) with the final `proposals` (every end set)."""
        if until <= self.settled_until:
            return []
        clipped = [p for p in self._clip(proposals) if p.start < until]
        if clipped:
            tail = clipped[-1]
            clipped[-1] = Proposal(tail.fu, tail.start, until)
        else:
            clipped = [Proposal(REST, self.settled_until, until)]
        clipped = merge_proposals(clipped)
        last = self._last_final
        if (
            last is not None
            and last.fu == clipped[0].fu
            and last.end is not None
            and abs(last.end - clipped[0].start) < 1e-6
            and clipped[0].end is not None
        ):
            # the same FU goes on across the boundary (a pause, typically): one occurrence, longer
            last.end = clipped[0].end
            last.start = last.shown_start  # its retired ones are settled in front of it
            self._occ.append(last)
            clipped = clipped[1:]
        tentative = [o for o in self._occ if not o.final and not o.retired and o.start < until]
        if clipped:
            self._reconcile(tentative, clipped, final=True, now=now)
        else:
            for o in tentative:
                self._retire(o, last, -1)
            self._layout_retired()
        self.settled_until = until
        finals = {o.seq for o in self._occ if o.final and not o.retired}
        live_finals = [o for o in self._occ if o.final and not o.retired and o.end is not None]
        if live_finals:
            self._last_final = max(live_finals, key=lambda o: o.start)
        for o in self._occ:
            if o.retired and o.host in finals:
                o.final = True
        events = self._changes(now)
        self._occ = [o for o in self._occ if not o.final]
        return events

    def finish(self, end: float, now: float) -> list[FuEvent]:
        """Close the last occurrence at `end` and make everything final."""
        live = [o for o in self._occ if not o.retired]
        if live and live[-1].end is None:
            if end - live[-1].start > 1e-9:
                live[-1].end = end
            else:
                self._retire(live[-1], live[-2] if len(live) > 1 else None, +1)
        self._layout_retired()
        for o in self._occ:
            o.final = True
        self.settled_until = max(self.settled_until, end)
        events = self._changes(now)
        self._occ = []
        return events

    # -- internals -----------------------------------------------------------------

    def _clip(self, proposals: Sequence[Proposal]) -> list[Proposal]:
        """Keep what lies after `settled_until`; a sliver cut off by it joins the next span."""
        out: list[Proposal] = []
        for p in merge_proposals(proposals):
            start = max(p.start, self.settled_until)
            if p.end is not None and p.end <= start:
                continue
            cut = p.start < self.settled_until
            if p.end is not None and p.end - start < (MIN_SLIVER_S if cut else MIN_SPAN_S):
                continue
            out.append(Proposal(p.fu, start, p.end))
        if out and out[0].start > self.settled_until:
            out[0] = Proposal(out[0].fu, self.settled_until, out[0].end)
        return merge_proposals(out)

    def _new(self, fu: str, start: float, end: float | None) -> _Occurrence:
        occ = _Occurrence(self._next_seq, fu, start, end)
        self._next_seq += 1
        return occ

    def _reconcile(self, occs: list[_Occurrence], props: list[Proposal], final: bool, now: float) -> None:
        ends = [p.end or p.start for p in props] + [o.end or o.start for o in occs]
        horizon = max([now, *ends])  # an open span reaches the newest analysed sample
        matched, used = _match(occs, props, horizon)
        if final and self.absorb_s > 0:
            props = self._absorb_unmatched(props, matched)
            matched, used = _match(occs, props, horizon)
        new_order: list[_Occurrence] = []
        for j, p in enumerate(props):
            if j in matched:
                occ = occs[matched[j]]
                occ.fu, occ.start, occ.end = p.fu, p.start, p.end
            else:
                occ = self._new(p.fu, p.start, p.end)
            occ.final = final
            new_order.append(occ)
        # retire what lost its span: attach it to the nearest surviving neighbour
        for i, occ in enumerate(occs):
            if i in used:
                continue
            after = next((occs[k] for k in range(i + 1, len(occs)) if k in used), None)
            before = next((occs[k] for k in range(i - 1, -1, -1) if k in used), None)
            if after is not None:
                self._retire(occ, after, -1)
            elif before is not None:
                self._retire(occ, before, +1)
            elif new_order:
                self._retire(occ, new_order[0], -1)
            else:
                self._retire(occ, None, +1)
        # hosts that were retired hand their retired ones on
        for occ in self._occ:
            if occ.retired and occ.host is not None:
                host = self._by_seq(occ.host)
                while host is not None and host.retired and host.host is not None:
                    occ.host, occ.side = host.host, host.side
                    host = self._by_seq(host.host)
        ids = {id(o) for o in occs}
        kept = [o for o in self._occ if not o.retired and id(o) not in ids]
        retired = [o for o in self._occ if o.retired]
        self._occ = sorted(kept + new_order, key=lambda o: o.start) + retired
        self._layout_retired()

    def _absorb_unmatched(self, props: list[Proposal], matched: dict[int, int]) -> list[Proposal]:
        """Give a short final span that no emitted occurrence can carry to its neighbour.

        Such a span would be a new occurrence, emitted only now, long after it
        started: too late for the receiver to show. Closures (p, b, m) are kept.
        """
        out: list[Proposal] = []
        pending: float | None = None
        for j, p in enumerate(props):
            short = p.end is not None and p.end - p.start <= self.absorb_s
            if j not in matched and short and p.fu not in CLOSED_FUS:
                if out:
                    out[-1] = Proposal(out[-1].fu, out[-1].start, p.end)
                elif pending is None:
                    pending = p.start
                continue
            if pending is not None:
                p = Proposal(p.fu, pending, p.end)
                pending = None
            out.append(p)
        if pending is not None:  # nothing to give it to
            return list(props)
        return merge_proposals(out)

    def _by_seq(self, seq: int) -> _Occurrence | None:
        return next((o for o in self._occ if o.seq == seq), None)

    def _retire(self, occ: _Occurrence, host: _Occurrence | None, side: int) -> None:
        occ.retired = True
        occ.fu = FOLLOWING_FU
        occ.host = None if host is None else host.seq
        occ.side = side
        if host is None:
            occ.start = occ.shown_start
            occ.end = occ.start + RETIRED_S
        if all(o is not occ for o in self._occ):
            self._occ.append(occ)

    def _layout_retired(self) -> None:
        """Put every retired occurrence on its host's edge, shrinking what the host shows by 1 ms each."""
        groups: dict[int, tuple[list[_Occurrence], list[_Occurrence]]] = {}
        live = sorted((o for o in self._occ if not o.retired), key=lambda o: o.start)
        live_seqs = {o.seq for o in live}
        for o in self._occ:
            if o.retired and o.host not in live_seqs and live:
                # its host is settled and gone: move in front of the next span still here, so a
                # retired one never sits inside another span
                nxt = next((h for h in live if h.start >= o.shown_start - 1e-9), live[-1])
                o.host, o.side = nxt.seq, -1
            if o.retired and o.host is not None:
                before, after = groups.setdefault(o.host, ([], []))
                (before if o.side < 0 else after).append(o)
            elif o.retired:
                o.shown_start, o.shown_end = o.start, o.end
        for host in self._occ:
            if host.retired:
                continue
            host.shown_start, host.shown_end = host.start, host.end
            if host.seq not in groups:
                continue
            before, after = groups[host.seq]
            # always in front: an h takes the position of what follows it, so in front of its
            # host it shows the host's own key position (behind the last FU it would show rest)
            before, after = before + after, []
            before.sort(key=lambda o: o.seq)
            after.sort(key=lambda o: o.seq)
            room = RETIRED_S * (len(before) + len(after))
            if host.end is not None and host.end - host.start <= room + RETIRED_S:
                step = (host.end - host.start) / (len(before) + len(after) + 2)
            else:
                step = RETIRED_S
            t = host.start
            for o in before:
                o.shown_start, o.shown_end = t, t + step
                t += step
            host.shown_start = t
            if after and host.end is not None:
                t_end = host.end - step * len(after)
                host.shown_end = t_end
                for o in after:
                    o.shown_start, o.shown_end = t_end, t_end + step
                    t_end += step
        self._occ.sort(key=lambda o: (o.shown_start, o.seq))

    def _changes(self, now: float) -> list[FuEvent]:
        events = []
        for o in sorted(self._occ, key=lambda o: (o.shown_start, o.seq)):
            end = None if o.shown_end is None else round(o.shown_end, 6)
            state = (o.fu, round(o.shown_start, 6), end)
            if state == o.sent or (end is not None and end - state[1] <= 1e-9):
                continue
            if o.retired and o.sent is None:  # never shown: nothing to take back
                continue
            if o.sent is not None:
                o.revision += 1
            else:
                o.first_sent = now
            o.sent = state
            events.append(FuEvent(o.fu, state[1], state[2], o.seq, o.revision, round(now, 6)))
        return events


def _match(
    occs: Sequence[_Occurrence], props: Sequence[Proposal], horizon: float
) -> tuple[dict[int, int], set[int]]:
    """Proposal index -> occurrence index: the alignment, then what lies between pairs, in order.

    The unchanged head (same FU, start and end) pairs off directly; only the
    rest, usually the last few phones, goes through the alignment.
    """
    k = 0
    while (
        k < len(occs)
        and k < len(props)
        and occs[k].fu == props[k].fu
        and abs(occs[k].start - props[k].start) < 1e-9
        and occs[k].end == props[k].end
    ):
        k += 1
    pairs = [(i, i) for i in range(k)] + [(i + k, j + k) for i, j in _align(occs[k:], props[k:], horizon)]
    matched: dict[int, int] = {}
    used: set[int] = set()
    prev_i, prev_j = -1, -1
    for i, j in pairs + [(len(occs), len(props))]:
        for a, b in zip(range(prev_i + 1, i), range(prev_j + 1, j), strict=False):
            matched[b] = a
            used.add(a)
        if i < len(occs) and j < len(props):
            matched[j] = i
            used.add(i)
        prev_i, prev_j = i, j
    return matched, used


def _align(occs: Sequence[_Occurrence], props: Sequence[Proposal], horizon: float) -> list[tuple[int, int]]:
    """Monotonic one-to-one pairs maximising overlap (+ bonus for the same FU)."""
    n, m = len(occs), len(props)
    if n == 0 or m == 0:
        return []
    score = [[0.0] * (m + 1) for _ in range(n + 1)]
    move = [[0] * (m + 1) for _ in range(n + 1)]  # 0 diag, 1 skip occ, 2 skip prop
    for i in range(1, n + 1):
        o = occs[i - 1]
        for j in range(1, m + 1):
            p = props[j - 1]
            best, how = score[i - 1][j], 1
            if score[i][j - 1] > best:
                best, how = score[i][j - 1], 2
            ov = _overlap(o.start, o.end, p.start, p.end, horizon)
            near = max(0.0, 1.0 - abs(o.start - p.start) / _START_WINDOW_S)
            if ov > 0 or near > 0:
                sim = ov + _START_WEIGHT * near + (_SAME_FU_BONUS if o.fu == p.fu else 0.0)
                if o.first_sent is not None and o.first_sent <= p.start + ON_TIME_S:
                    sim += _ON_TIME_BONUS
                if score[i - 1][j - 1] + sim > best:
                    best, how = score[i - 1][j - 1] + sim, 0
            score[i][j], move[i][j] = best, how
    pairs = []
    i, j = n, m
    while i > 0 and j > 0:
        how = move[i][j]
        if how == 0:
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif how == 1:
            i -= 1
        else:
            j -= 1
    pairs.reverse()
    return pairs
