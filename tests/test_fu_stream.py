"""The compact FU stream round-trips FU events and costs a few bytes per FU."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipsynch.common.errors import InvalidField
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import FU_NAMES
from lipsynch.common.fu_stream import SYNC, FuStreamDecoder, FuStreamEncoder


@st.composite
def streams(draw: st.DrawFn) -> list[list[FuEvent]]:
    """Batches of new FUs (analyser seq numbers, any order of magnitude) and revisions."""
    t = draw(st.integers(0, 100_000)) / 100
    seq = draw(st.integers(0, 10**6))
    latest: dict[int, FuEvent] = {}
    order: list[int] = []
    batches = []
    for _ in range(draw(st.integers(1, 30))):
        batch = []
        for _ in range(draw(st.integers(0, 3))):
            if order and draw(st.booleans()):
                target = draw(st.sampled_from(order[-8:]))
                old = latest[target]
                shift = draw(st.integers(-3, 3)) / 100
                ev = FuEvent(
                    draw(st.sampled_from(FU_NAMES)),
                    max(0.0, old.start + shift),
                    None,
                    target,
                    old.revision + 1,
                )
            else:
                t += draw(st.integers(1, 40)) / 100
                seq += draw(st.integers(1, 5))
                ev = FuEvent(
                    draw(st.sampled_from(FU_NAMES)), t, None, seq, 0, t + draw(st.integers(0, 30)) / 100
                )
                order.append(seq)
            latest[ev.seq] = ev
            batch.append(ev)
        batches.append(batch)
    return batches


@settings(max_examples=300, deadline=None)
@given(streams())
def test_decoded_stream_has_the_same_fus(batches: list[list[FuEvent]]) -> None:
    enc, dec = FuStreamEncoder(), FuStreamDecoder()
    sent: dict[int, FuEvent] = {}
    got: dict[int, FuEvent] = {}
    wire_of: dict[int, int] = {}
    for batch in batches:
        records = enc.encode(batch)
        for ev in dec.decode(msgpack.unpackb(msgpack.packb(records))):
            got[ev.seq] = ev
        for ev in batch:
            sent[ev.seq] = ev
    new_in_order = sorted({e.seq for b in batches for e in b if e.revision == 0})
    for wire_seq, seq in enumerate(new_in_order):
        wire_of[seq] = wire_seq
    assert sorted(got) == list(range(len(new_in_order)))
    for seq, ev in sent.items():
        if enc.dropped_revisions:
            break
        out = got[wire_of[seq]]
        assert out.fu == ev.fu
        assert out.start == pytest.approx(round(ev.start * 100) / 100, abs=1e-9)


def test_first_emissions_carry_emit_time_and_cost_three_bytes() -> None:
    enc, dec = FuStreamEncoder(), FuStreamDecoder()
    events = [FuEvent("AA", 10.0 + 0.1 * i, None, 500 + i, 0, 10.08 + 0.1 * i) for i in range(20)]
    first = enc.encode(events[:1])
    assert first[0] == SYNC
    rest = [enc.encode([e]) for e in events[1:]]
    assert all(len(msgpack.packb(r)) == 4 for r in rest)  # array header + 3 one-byte integers
    decoded = dec.decode(first) + [e for r in rest for e in dec.decode(r)]
    assert [e.seq for e in decoded] == list(range(20))
    assert decoded[5].start == pytest.approx(10.5) and decoded[5].emitted_at == pytest.approx(10.58)


def test_end_of_stream_and_revisions() -> None:
    enc, dec = FuStreamEncoder(), FuStreamDecoder()
    out = dec.decode(enc.encode([FuEvent("m", 1.0, None, 1), FuEvent("AA", 1.1, None, 2)]))
    batch = [FuEvent("b", 1.02, None, 1, 1), FuEvent("AA", 1.1, 1.35, 2, 1)]
    out += dec.decode(enc.encode(batch, final=True))
    assert [(e.fu, e.seq, e.revision) for e in out] == [("m", 0, 0), ("AA", 1, 0), ("b", 0, 1), ("AA", 1, 1)]
    assert out[2].start == pytest.approx(1.02) and out[3].end == pytest.approx(1.35)
    assert enc.encode([FuEvent("AA", 1.1, 1.35, 2, 2)], final=True) == []  # nothing changed: nothing sent
    assert enc.encode([FuEvent("AA", 1.1, 1.5, 2, 3)]) == []  # ends travel only at the end of a stream


def test_reset_resynchronises_and_forgets_older_fus() -> None:
    enc, dec = FuStreamEncoder(), FuStreamDecoder()
    dec.decode(enc.encode([FuEvent("m", 1.0, None, 1)]))
    enc.reset()
    late = FuStreamDecoder()  # a receiver that joins now
    records = enc.encode([FuEvent("AA", 1.2, None, 2)])
    assert records[0] == SYNC
    assert [e.seq for e in late.decode(records)] == [1]
    assert enc.encode([FuEvent("p", 1.0, None, 1, 1)]) == [] and enc.dropped_revisions == 1


@pytest.mark.parametrize(
    ("records", "message"),
    [
        ([SYNC, 0], "middle of a record"),
        ([SYNC, 0, 0, 120], "unknown record code"),
        ([SYNC, 0, 0, 5, 10, 2, 64 + 3, 1], "3 places back"),
        ([SYNC, 0, 0, 5, 10, 2, 80 + 1, 4], "1 places back"),
        ([SYNC, 0, 0, 50, 0, 0], "index"),
        ([SYNC, -1, 0], "out of range"),
    ],
)
def test_bad_batches_are_refused(records: list[int], message: str) -> None:
    with pytest.raises(InvalidField, match=message):
        FuStreamDecoder().decode(records)


def test_records_before_sync_are_refused_not_guessed() -> None:
    dec = FuStreamDecoder()
    assert dec.decode([5, 10, 2]) == [] and dec.refused_before_sync == 1
