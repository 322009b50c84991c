"""`RenderScale`: the face drawn smaller when frames take most of a slot and a smaller face draws faster,
full size again when frames fit, judged by what it measured at each size."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from lipsynch.client.receiver.render_scale import HOLD, HOLD_UP, SIZES, RenderScale

assert SIZES == (1.0, 0.8, 0.64, 0.5)  # the figures below are worked out for these

FPS = 30.0

#: seconds a frame takes at a scale, `t` seconds of frames into the run
Cost = Callable[[float, float], float]


def pixels(fixed: float, cost: float) -> Cost:
    """A renderer that shades every pixel: `fixed` + `cost` * (area drawn) seconds."""
    return lambda t, scale: fixed + cost * scale**2


def same_at_any_size(seconds: float) -> Cost:
    """A renderer whose frames cost the same at every size (it redraws only what changed)."""
    return lambda t, scale: seconds


def busy_for(until: float, factor: float, cost: Cost) -> Cost:
    """`cost`, `factor` times slower for the first `until` seconds (another process takes the CPU)."""
    return lambda t, scale: cost(t, scale) * (factor if t < until else 1.0)


def run(
    rule: RenderScale, cost: Cost, seconds: float, noise: float = 0.0, seed: int = 0
) -> list[tuple[float, float]]:
    """(time, scale) after each frame, a frame standing for at least its slot; `noise`: relative spread."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, float]] = []
    t = 0.0
    while t < seconds:
        took = cost(t, rule.scale) * max(0.0, 1.0 + noise * rng.standard_normal())
        rule.drawn(took)
        t += max(1 / FPS, took)
        out.append((t, rule.scale))
    return out


def changes_at(scales: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """(time, new scale) of each change."""
    return [(t, s) for (t, s), (_, before) in zip(scales[1:], scales, strict=False) if s != before]


def test_a_renderer_that_keeps_up_stays_at_full_size() -> None:
    rule = RenderScale(FPS)
    assert {s for _, s in run(rule, pixels(0.004, 0.014), 20)} == {1.0}
    assert rule.changes == 0 and rule.warnings() == []
    assert rule.summary() == {"frames_at": {"1": 1.0}, "changes": 0, "smallest": 1.0}


@pytest.mark.parametrize(
    ("cost", "settles", "words"),
    [
        (0.028, 0.8, ["80% size"]),  # 34 ms at full size (a slot is 33 ms), 24 ms at 0.8
        (0.036, 0.64, ["80% size", "64% size"]),  # 42 ms, 29 ms at 0.8 (over 0.8 of a slot), 21 ms at 0.64
    ],
)
def test_a_renderer_slow_for_its_pixels_draws_smaller_until_it_keeps_up_and_holds_that_size(
    cost: float, settles: float, words: list[str]
) -> None:
    rule = RenderScale(FPS)
    scales = run(rule, pixels(0.006, cost), 30)
    assert scales[0][1] == 1.0 and scales[-1][1] == settles
    # no swinging: the larger size measured slow, and today's time is not under 0.6 of a slot either
    assert rule.changes == len(words)
    assert rule.frames_at[settles] >= 30 * FPS - 70
    said = rule.warnings()
    assert len(said) == len(words) and all(w in text for w, text in zip(words, said, strict=True))
    assert f"frames took {round(1000 * (0.006 + cost))} ms of a 33 ms slot" in said[0]


@pytest.mark.parametrize(
    ("cost", "deepest"),
    [
        (pixels(0.004, 0.014), 0.64),  # 18 ms at full size, 54 ms while busy; 39 and 29 ms at 0.8 and 0.64
        (same_at_any_size(0.015), 0.8),  # 15 ms, 45 ms while busy, at any size
    ],
    ids=["pixels", "same-at-any-size"],
)
@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_after_a_transient_load_it_is_back_at_full_size_within_seconds(
    cost: Cost, deepest: float, noise: float
) -> None:
    rule = RenderScale(FPS)
    scales = run(rule, busy_for(3.0, 3.0, cost), 20, noise=noise)
    assert min(s for _, s in scales) <= deepest  # it did step down while busy
    back = [t for t, s in scales if t > 3.0 and s == 1.0]
    assert back and back[0] <= 3.0 + 4.0  # at most 4 s after the load went away
    assert all(s == 1.0 for t, s in scales if t >= back[0])  # and stays there
    said = rule.warnings()[-1]
    assert said == "drawing the face at full size again" or said.startswith(
        "drawing the face at 100% size again"
    )


def test_a_step_down_that_draws_no_faster_is_undone_and_not_repeated_often() -> None:
    rule = RenderScale(FPS)
    scales = run(rule, same_at_any_size(0.040), 90)  # 40 ms at any size: nothing smaller helps
    assert rule.summary()["smallest"] == 0.8  # it never went on down to 0.64
    assert rule.frames_at[1.0] / sum(rule.frames_at.values()) > 0.9
    tried = [t for t, s in changes_at(scales) if s == 0.8]
    assert 2 <= len(tried) <= 5  # at about 1, 6, 15, 32 and 65 s: each try waits twice as long
    gaps = np.diff(tried)
    assert all(later > 1.8 * earlier for earlier, later in zip(gaps, gaps[1:], strict=False))
    said = rule.warnings()
    assert "80% size to keep 30 frames a second" in said[0]
    assert said[1] == "drawing the face at 100% size again: at 80% it drew no faster (40 ms a frame)"


@pytest.mark.parametrize("seconds", [0.018, 0.024])
def test_frames_that_cost_the_same_at_any_size_are_drawn_at_full_size_once_they_fit(seconds: float) -> None:
    # busy (over 0.8 of a slot) for 5 s, then frames that fit: under 0.6 of a slot, and between 0.6
    # and 0.8, where the old rule, predicting from the areas, kept the face small
    rule = RenderScale(FPS)
    scales = run(rule, busy_for(5.0, 2.0, same_at_any_size(seconds)), 30, noise=0.15, seed=3)
    after = [s for t, s in scales if t > 5.0 + HOLD + 1.0]
    assert after[0] == 1.0 and after.count(1.0) / len(after) > 0.9  # 24 ms +- 15 % now and then
    assert rule.summary()["smallest"] == 0.8  # passes 0.8 of a slot: it tries 0.8, ever more rarely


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
    scales = run(rule, lambda t, scale: took[scale], 90)
    grew = [t for t, s in changes_at(scales) if s == 0.8 and t > 3]
    assert 2 <= len(grew) <= 4  # at about 3, 12, 29, 62 s: each try waits twice as long as the one before
    gaps = np.diff(grew)
    assert all(later > 1.8 * earlier for earlier, later in zip(gaps, gaps[1:], strict=False))
    assert sum(s == 0.64 for _, s in scales) / len(scales) > 0.9


@pytest.mark.parametrize("noise", [0.1, 0.3])
@pytest.mark.parametrize(
    "cost",
    [pixels(0.006, 0.026), pixels(0.004, 0.024), same_at_any_size(0.025), same_at_any_size(0.028)],
    ids=["pixels-32ms", "pixels-28ms", "same-25ms", "same-28ms"],
)
def test_a_machine_at_the_edge_does_not_swing_between_sizes(cost: Cost, noise: float) -> None:
    # full size takes about 0.8 of a slot, noisy frame to frame: two minutes with few changes
    rule = RenderScale(FPS)
    scales = run(rule, cost, 120, noise=noise, seed=7)
    times = [t for t, _ in changes_at(scales)]
    assert len(times) <= 20, changes_at(scales)
    assert sum(t > 60 for t in times) <= 6  # ever more rarely: at most three tries in the second minute
    assert min(np.diff(times[-4:]), default=HOLD_UP) >= HOLD  # never two changes within a hold


def test_after_failed_tries_a_load_that_eases_lets_it_grow_without_waiting_the_long_hold() -> None:
    rule = RenderScale(FPS)
    took = {1.0: 0.040, 0.8: 0.030, 0.64: 0.012, 0.5: 0.010}
    run(rule, lambda t, scale: took[scale], 60)  # the edge above: the hold before a try is 16 s or more
    assert rule.scale == 0.64
    quiet = run(rule, same_at_any_size(0.008), 10)  # then the contention goes away
    back = [t for t, s in quiet if s == 1.0]
    assert back and back[0] <= 4.0
