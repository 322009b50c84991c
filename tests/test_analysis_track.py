"""FuTrack: hypotheses become the fewest events, seqs survive revisions, nothing overlaps."""

from __future__ import annotations

from lipsynch.client.analysis.track import FuTrack, is_retired
from lipsynch.client.analysis.track import Proposal as P
from lipsynch.client.measurement.scores import final_spans
from lipsynch.common.timeline import FuSpan, Timeline


def latest(events):
    out = {}
    for e in events:
        out[e.seq] = e
    return out


def test_open_fu_is_emitted_at_once_and_revised_with_the_same_seq() -> None:
    t = FuTrack()
    first = t.propose([P("rest", 0, 0.2), P("AE", 0.2, None)], now=0.28)
    assert [(e.fu, e.end) for e in first] == [("rest", 0.2), ("AE", None)]
    ae_seq = first[1].seq
    again = t.propose([P("rest", 0, 0.2), P("AA", 0.2, 0.3), P("n", 0.3, None)], now=0.36)
    revised = [e for e in again if e.seq == ae_seq]
    assert revised and revised[0].fu == "AA" and revised[0].revision == 1 and revised[0].end == 0.3
    assert any(e.fu == "n" and e.seq != ae_seq for e in again)


def test_unchanged_hypothesis_emits_nothing() -> None:
    t = FuTrack()
    props = [P("rest", 0, 0.2), P("IY", 0.2, None)]
    t.propose(props, now=0.3)
    assert t.propose(props, now=0.32) == []


def test_a_vanished_fu_is_retired_into_an_invisible_h() -> None:
    t = FuTrack()
    events = t.propose([P("rest", 0, 0.2), P("AA", 0.2, 0.3), P("n", 0.3, None)], now=0.35)
    later = t.propose([P("rest", 0, 0.2), P("AA", 0.2, None)], now=0.4)
    assert len([e for e in later if is_retired(e)]) == 1
    events += later + t.finish(0.5, now=0.5)
    spans = final_spans(events)
    # the retired h barely changes the face (its host is 1 ms shorter, which can move eq. 1's n by one)
    plain = Timeline([FuSpan("rest", 0, 0.2), FuSpan("AA", 0.2, 0.5)], 30)
    with_h = Timeline(spans, 30)
    for k in range(50):
        a, b = plain.pose_at(k / 100), with_h.pose_at(k / 100)
        assert abs(a["jaw"] - b["jaw"]) < 0.5


def test_settle_fixes_a_region_and_later_proposals_leave_it_alone() -> None:
    t = FuTrack()
    first = t.propose([P("rest", 0, 0.2), P("EH", 0.2, 0.35), P("d", 0.35, None)], now=0.4)
    ev = t.settle([P("rest", 0, 0.2), P("AE", 0.2, 0.33), P("n", 0.33, 0.36)], 0.36, now=0.6)
    assert t.settled_until == 0.36
    fus = {e.fu for e in ev}
    assert "AE" in fus and "n" in fus
    later = t.propose([P("rest", 0, 0.25), P("IY", 0.25, None)], now=0.7)
    assert all(e.start >= 0.36 - 1e-9 for e in later)
    events = first + ev + later + t.finish(0.8, now=0.8)
    spans = final_spans(events)
    assert [s.fu for s in spans if s.end <= 0.36 + 1e-9 and not (s.fu == "h")] == ["rest", "AE", "n"]


def test_finish_closes_everything_contiguously() -> None:
    t = FuTrack()
    events = t.propose([P("rest", 0, 0.1), P("m", 0.1, 0.2), P("AA", 0.2, None)], now=0.3)
    events += t.finish(0.45, now=0.45)
    spans = final_spans(events)
    assert spans[-1].end == 0.45 and spans[-1].fu == "AA"
    for a, b in zip(spans, spans[1:], strict=False):
        assert abs(a.end - b.start) < 1e-9
    assert all(e.end is not None for e in latest(events).values())


def test_short_unemitted_final_phones_join_a_neighbour_but_closures_stay() -> None:
    t = FuTrack(absorb_s=0.08)
    events = t.propose([P("rest", 0, 0.2), P("AA", 0.2, 0.5), P("IY", 0.5, None)], now=0.6)
    events += t.settle(
        [P("rest", 0, 0.2), P("AA", 0.2, 0.4), P("d", 0.4, 0.44), P("m", 0.44, 0.5), P("IY", 0.5, 0.6)],
        0.6,
        now=0.9,
    )
    fus = [s.fu for s in final_spans(events + t.finish(0.6, now=0.9))]
    assert fus == ["rest", "AA", "m", "IY"]  # d had no occurrence: absorbed; m is kept (late)
    plain = FuTrack()
    events = plain.propose([P("rest", 0, 0.2), P("AA", 0.2, 0.5), P("IY", 0.5, None)], now=0.6)
    events += plain.settle(
        [P("rest", 0, 0.2), P("AA", 0.2, 0.4), P("d", 0.4, 0.44), P("IY", 0.44, 0.6)], 0.6, now=0.9
    )
    assert [s.fu for s in final_spans(events)] == ["rest", "AA", "d", "IY"]
