"""`RenderScale`: the face drawn smaller when frames take most of a slot, full size when they fit again."""

from __future__ import annotations

import pytest

from lipsynch.client.receiver.render_scale import HOLD_UP, SIZES, RenderScale

assert SIZES == (1.0, 0.8, 0.64, 0.5)  # the figures below are worked out for these

FPS = 30.0


def drive(rule: RenderScale, cost: float, fixed: float, seconds: float) -> list[float]:
    """Frames that take `fixed` + `cost` * (area drawn) seconds; the scale after each frame."""
    scales = []
    for _ in range(int(seconds * FPS)):
        rule.drawn(fixed + cost * rule.scale**2)
        scales.append(rule.scale)
    return scales


def test_a_renderer_that_keeps_up_stays_at_full_size() -> None:
    rule = RenderScale(FPS)
    assert set(drive(rule, cost=0.014, fixed=0.004, seconds=20)) == {1.0}
    assert rule.changes == 0 and rule.warnings() == []
    assert rule.summary() == {"frames_at": {"1": 1.0}, "changes": 0, "smallest": 1.0}


@pytest.mark.parametrize(
    ("cost", "settles", "words"),
    [
        (0.028, 0.8, ["80% size"]),  # 34 ms at full size (a slot is 33 ms), 24 ms at 0.8
        (0.034, 0.64, ["80% size", "64% size"]),  # 40 ms, 28 ms at 0.8 (over 0.8 of a slot), 20 ms at 0.64
    ],
)
def test_a_slow_renderer_draws_smaller_until_it_keeps_up_and_then_holds_that_size(
    cost: float, settles: float, words: list[str]
) -> None:
    rule = RenderScale(FPS)
    scales = drive(rule, cost=cost, fixed=0.006, seconds=30)
    assert scales[0] == 1.0 and scales[-1] == settles
    assert rule.changes == len(words)  # no swinging: the smaller size predicts a slow frame at the larger
    assert rule.frames_at[settles] >= 30 * FPS - 70
    said = rule.warnings()
    assert len(said) == len(words) and all(w in text for w, text in zip(words, said, strict=True))
    assert f"frames took {round(1000 * (0.006 + cost))} ms of a 33 ms slot" in said[0]


def test_it_grows_back_to_full_size_once_the_load_is_gone_but_not_at_once() -> None:
    rule = RenderScale(FPS)
    busy = drive(rule, cost=0.034, fixed=0.006, seconds=2.5)  # a busy machine: 40 ms at full size
    assert busy[-1] == 0.64
    last_step = max(i for i in range(1, len(busy)) if busy[i] != busy[i - 1]) - len(busy)
    rule.warnings()
    quiet = drive(rule, cost=0.012, fixed=0.003, seconds=3 * HOLD_UP)  # quiet again: 15 ms at full size
    first_growth = next(i for i, s in enumerate(quiet) if s > 0.64)
    assert first_growth - last_step >= HOLD_UP * FPS - 1  # waits before growing after it shrank
    assert quiet[-1] == 1.0
    assert rule.warnings()[-1] == "drawing the face at full size again"


def test_one_slow_frame_does_not_change_the_size() -> None:
    rule = RenderScale(FPS)
    for i in range(300):
        rule.drawn(0.060 if i % 50 == 49 else 0.015)  # a 60 ms hiccup every 1.7 s
    assert rule.changes == 0 and rule.scale == 1.0


def test_at_the_edge_between_two_sizes_it_tries_the_larger_one_ever_more_rarely() -> None:
    rule = RenderScale(FPS)
    # contention makes the larger size far slower than its pixels predict: 12 ms at 0.64 predicts
    # 19 ms at 0.8, which then takes 30 ms
    took = {1.0: 0.040, 0.8: 0.030, 0.64: 0.012, 0.5: 0.010}
    scales = []
    for _ in range(int(90 * FPS)):
        rule.drawn(took[rule.scale])
        scales.append(rule.scale)
    grew = [i / FPS for i in range(1, len(scales)) if scales[i] > scales[i - 1]]
    assert 2 <= len(grew) <= 4  # at about 6, 15, 36 s: each try waits twice as long as the one before
    gaps = [b - a for a, b in zip(grew, grew[1:], strict=False)]
    assert all(later > 1.8 * earlier for earlier, later in zip(gaps, gaps[1:], strict=False))
    assert scales.count(0.64) / len(scales) > 0.9
