"""`DisplayPace`: as many frames as the drawing allows, at most one a slot, none later than half a slot."""

from __future__ import annotations

import re

import pytest

from lipsynch.client.receiver.pacing import DisplayPace

FPS = 30.0


def run(
    draw_s: list[float] | float,
    seconds: float = 4.0,
    pace: DisplayPace | None = None,
) -> tuple[DisplayPace, list[tuple[int, float]], list[str], int]:
    """Drive the pace on a virtual clock: (pace, [(slot, lateness)], warnings, slots covered)."""
    pace = pace or DisplayPace(FPS)
    durations = draw_s if isinstance(draw_s, list) else None
    now, slot, frames, warnings, i = 0.0, 0, [], [], 0
    while slot / FPS < seconds:
        start = max(now, pace.start_at(slot / FPS))
        d = durations[i % len(durations)] if durations else float(draw_s)  # type: ignore[arg-type]
        ready = start + d
        frames.append((slot, ready - slot / FPS))
        slot = pace.drawn(slot, start, ready, 0.0)
        warnings += pace.warnings()
        now, i = ready, i + 1
    return pace, frames, warnings, slot


def shown_fps(frames: list[tuple[int, float]], seconds: float) -> float:
    return len(frames) / seconds


@pytest.mark.parametrize("draw_ms", [5, 15, 25, 31])
def test_a_renderer_within_a_slot_draws_every_slot_on_time(draw_ms: int) -> None:
    pace, frames, warnings, covered = run(draw_ms / 1000)
    slots = [s for s, _ in frames][10:]  # once the draw estimate has settled
    assert slots == list(range(slots[0], slots[0] + len(slots)))  # no slot skipped
    assert max(late for _, late in frames[10:]) <= 0.002  # started early enough, once the estimate settled
    assert warnings == [] and pace.slowdowns == 0


def test_a_renderer_slower_than_a_slot_draws_as_often_as_it_can_and_at_most_half_a_slot_late() -> None:
    pace, frames, warnings, _ = run(0.040)
    assert 21.0 <= shown_fps(frames, 4.0) <= 25.0  # 1 / 40 ms = 25 at most: the old rule showed 15
    assert max(late for _, late in frames[10:]) <= 0.5 / FPS + 0.003  # half a slot, by the estimate
    assert len(warnings) <= 1  # about 24 of 30: at the edge of "too slow" (under 80 %)


def test_a_renderer_far_too_slow_warns_once_and_says_how_late() -> None:
    pace, frames, warnings, _ = run(0.070)
    assert 12.0 <= shown_fps(frames, 4.0) <= 14.5  # 1 / 70 ms = 14.3
    assert pace.slowdowns == 1 and len(warnings) == 1
    assert re.search(r"too slowly \((6[5-9]|70) ms a frame, frames \d+ ms late on average\)", warnings[0])
    assert max(late for _, late in frames[10:]) <= 0.5 / FPS + 0.003  # half a slot, by the estimate


def test_it_says_so_when_drawing_keeps_up_again() -> None:
    pace, _, first, _ = run(0.070, seconds=3.0)
    _, frames, then, _ = run(0.010, seconds=3.0, pace=pace)
    assert len(first) == 1 and then == ["drawing keeps up again: showing 30 frames a second"]
    assert pace.slowdowns == 1 and not pace.slow


def test_a_stall_skips_the_slots_it_missed_instead_of_drawing_them_all_late() -> None:
    durations = [0.010] * 30 + [1.0] + [0.010] * 200
    _, frames, _, _ = run(durations, seconds=4.0)
    slots = [s for s, _ in frames]
    stalled = slots.index(30)  # the frame for slot 30 took a second
    assert slots[stalled + 1] >= 30 + 29  # the next one aims at a slot still ahead
    assert all(late <= 0.5 / FPS + 1e-6 for _, late in frames[stalled + 3 :])
