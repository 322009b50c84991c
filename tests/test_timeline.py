"""The paper's eqs. 1-4, hand-computed cases and properties of both views."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipsynch.common.errors import InvalidDuration, InvalidFrameRate, InvalidSpec, UnknownFu
from lipsynch.common.fu import FU_NAMES, PAPER_DIPHTHONGS, key_positions
from lipsynch.common.muscles import JAW, PARAMETERS, rest_pose
from lipsynch.common.timeline import (
    FuSpan,
    Timeline,
    frames_between_keys,
    parse_fu_spec,
    spans_from_durations,
)


def timeline(spec: str, fps: float) -> Timeline:
    return Timeline(spans_from_durations(parse_fu_spec(spec)), fps)


def jaws(frames: list) -> list[float]:  # type: ignore[type-arg]
    return [round(f.params[JAW], 6) for f in frames]


# -- eq. 1 ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("duration", "fps", "diphthong", "n"),
    [
        (0.100, 30, False, 3),
        (0.066, 30, False, 0),  # floor(1.98) = 1 <= k = 1: held
        (1 / 30, 30, False, 0),  # exactly one frame, k = 1: held
        (2 / 30, 30, False, 2),  # two frames > 1
        (2 / 30, 30, True, 0),  # diphthong: 2 <= k = 2: held
        (3 / 30, 30, True, 3),
        (0.7, 30, False, 21),  # 20.999999999999996 frames in floating point
        (0.4, 25, True, 10),
        (0.1, 25, False, 2),  # floor(2.5)
        (0.01, 30, False, 0),
    ],
)
def test_eq1_frames_between_keys(duration: float, fps: float, diphthong: bool, n: int) -> None:
    assert frames_between_keys(duration, fps, diphthong) == n


# -- the paper's example "now" = n + AW -------------------------------------------


def test_now_at_30_fps_frame_by_frame() -> None:
    frames = timeline("n:0.100 AW:0.400 rest:0.100", 30).frames()
    assert [f.fu for f in frames] == ["n"] * 3 + ["AW"] * 12 + ["rest"] * 3
    assert [f.kind for f in frames[:15]] == (
        ["key", "between", "between"] + ["key"] + ["between"] * 3 + ["key"] + ["between"] * 7
    )
    # n (91.5) ramps toward AW's first position (94) over n = 3 frames (eq. 2).
    assert jaws(frames[:3]) == pytest.approx([91.5, 91.5 + 2.5 / 3, 91.5 + 5 / 3])
    # AW: n = 12, n1 = 4, n2 = 8. Eq. 3 from 94 toward the second position 91 ...
    assert jaws(frames[3:8]) == pytest.approx([94, 93.25, 92.5, 91.75, 91])
    assert [frames[i].params["ILS"] for i in range(3, 8)] == pytest.approx([0, 0.25, 0.5, 0.75, 1])
    # ... then eq. 4 from (91, ILI&S 1) toward rest (90, 0) in n2 = 8 frames.
    assert jaws(frames[7:15]) == pytest.approx([91 - i / 8 for i in range(8)])
    assert [frames[i].params["ILI"] for i in range(7, 15)] == pytest.approx([1 - i / 8 for i in range(8)])
    assert frames[15].kind == "key" and frames[15].params == rest_pose()
    assert [f.t for f in frames[:4]] == pytest.approx([0, 1 / 30, 2 / 30, 0.1])


def test_now_at_25_fps_frame_by_frame() -> None:
    frames = timeline("n:0.120 AW:0.400", 25).frames()
    assert [f.fu for f in frames] == ["n"] * 3 + ["AW"] * 10
    assert jaws(frames[:3]) == pytest.approx([91.5, 91.5 + 2.5 / 3, 91.5 + 5 / 3])
    # AW: n = 10, n1 = 3, n2 = 7; the last FU holds its own final position as target.
    assert jaws(frames[3:7]) == pytest.approx([94, 93, 92, 91])
    assert frames[6].kind == "key"
    assert jaws(frames[7:]) == pytest.approx([91] * 6)


def test_cow_and_coup_give_different_lip_movements() -> None:
    cow = timeline("k:0.100 AW:0.300 rest:0.100", 30).frames()
    coup = timeline("k:0.100 UW:0.300 rest:0.100", 30).frames()
    assert len(cow) == len(coup)
    # "cow" opens wide first, then rounds; "coup" is rounded from its key frame on.
    assert cow[3].params[JAW] == 94 and cow[3].params["ILS"] == 0
    assert coup[3].params[JAW] == 90.4 and coup[3].params["ILS"] == 1
    differing = sum(1 for a, b in zip(cow, coup, strict=True) if a.params != b.params)
    assert differing >= 9


# -- hand-computed cases of eqs. 2-4 and n <= k ------------------------------------


def test_eq2_decreasing_and_increasing_parameters() -> None:
    # AE (ZMJ .85, jaw 94) -> IY (ZMJ .9, jaw 91.5): jaw falls, ZMJ rises, over n = 5.
    frames = timeline("AE:0.2 IY:0.1", 25).frames()
    assert jaws(frames[:5]) == pytest.approx([94 - 2.5 * i / 5 for i in range(5)])
    assert [f.params["ZMJ"] for f in frames[:5]] == pytest.approx([0.85 + 0.05 * i / 5 for i in range(5)])


def test_phoneme_with_n_at_most_k_holds_its_key_frame() -> None:
    tl = Timeline(spans_from_durations([("AA", 1 / 30), ("t", 0.1)]), 30)  # floor(1) = 1 <= k
    frames = tl.frames()
    assert frames[0].fu == "AA" and frames[0].kind == "key" and frames[0].params[JAW] == 94.25
    assert frames[1].fu == "t" and frames[1].kind == "key"
    assert tl.pose_at(0.02)[JAW] == 94.25  # held, no ramp toward t


def test_diphthong_with_n_at_most_k_holds_its_initial_position() -> None:
    tl = timeline("OW:0.0666667 rest:0.1", 30)
    frames = tl.frames()
    assert [f.fu for f in frames[:2]] == ["OW", "OW"]
    assert all(f.kind == "key" for f in frames[:2])
    assert jaws(frames[:2]) == [93.0, 93.0]
    assert tl.pose_at(0.05)[JAW] == 93.0


def test_shortest_diphthong_with_in_betweens() -> None:
    # n = 3: n1 = 1 (straight to the second position), n2 = 2.
    frames = timeline("OY:0.1 p:0.1", 30).frames()
    assert [f.kind for f in frames[:3]] == ["key", "key", "between"]
    assert jaws(frames[:3]) == pytest.approx([94, 90.75, 90.375])
    assert [f.params["ILI"] for f in frames[:3]] == pytest.approx([0.5, 0.25, 0.125])


def test_h_takes_the_following_position_and_ng_holds_the_previous() -> None:
    tl = timeline("h:0.1 AA:0.1 NG:0.1 h:0.1 t:0.1 NG:0.1 h:0.1 NG:0.1", 30)
    aa, t = key_positions("AA").first, key_positions("t").first
    assert tl.key_positions(0) == (aa,)
    assert tl.key_positions(2) == (aa,)  # NG holds AA
    assert tl.key_positions(3) == (t,)  # h takes the following t
    assert tl.key_positions(5) == (t,)  # NG holds t
    # "h NG": each waits for the other; with no neighbour to take a position from, both rest.
    assert tl.key_positions(6) == (rest_pose(),)
    assert tl.key_positions(7) == (rest_pose(),)
    lone = timeline("h:0.1", 30)
    assert lone.key_positions(0) == (rest_pose(),)


def test_ng_after_a_diphthong_holds_its_final_position() -> None:
    tl = timeline("AW:0.3 NG:0.1", 30)
    assert tl.key_positions(1)[0] == PAPER_DIPHTHONGS["AW"][1] | {
        k: v for k, v in rest_pose().items() if k not in PAPER_DIPHTHONGS["AW"][1]
    }


def test_gaps_are_rest_and_outside_is_rest_or_final() -> None:
    tl = Timeline([FuSpan("AA", 0.2, 0.3), FuSpan("t", 0.5, 0.6)], 30)
    assert [s.fu for s in tl.spans] == ["AA", "rest", "t"]
    assert tl.pose_at(0.0) == rest_pose()
    assert tl.pose_at(10.0) == tl.key_positions(2)[0]


def test_bad_input_raises_named_errors() -> None:
    with pytest.raises(UnknownFu):
        parse_fu_spec("n:0.1 XY:0.2")
    with pytest.raises(InvalidDuration):
        parse_fu_spec("n:0")
    with pytest.raises(InvalidDuration):
        parse_fu_spec("n:-0.1")
    with pytest.raises(InvalidSpec):
        parse_fu_spec("n=0.1")
    with pytest.raises(InvalidSpec):
        parse_fu_spec("n:abc")
    with pytest.raises(InvalidSpec):
        parse_fu_spec("   ")
    with pytest.raises(InvalidFrameRate):
        timeline("n:0.1", 0)
    with pytest.raises(InvalidFrameRate):
        timeline("n:0.1", float("nan"))
    with pytest.raises(InvalidDuration):
        FuSpan("n", 1.0, 1.0)


# -- properties -------------------------------------------------------------------

fu_names = st.sampled_from(FU_NAMES)
rates = st.sampled_from([24, 25, 30, 50, 60])
sequences = st.lists(st.tuples(fu_names, st.integers(1, 24)), min_size=1, max_size=12)


def whole_frame_timeline(items: list[tuple[str, int]], fps: int) -> Timeline:
    return Timeline(spans_from_durations([(fu, k / fps) for fu, k in items]), fps)


@settings(max_examples=300, deadline=None)
@given(sequences, rates)
def test_discrete_and_clock_driven_views_agree_at_frame_instants(
    items: list[tuple[str, int]], fps: int
) -> None:
    tl = whole_frame_timeline(items, fps)
    frames = tl.frames()
    assert len(frames) == sum(k for _, k in items)
    for frame in frames:
        pose = tl.pose_at(frame.t)
        for name in PARAMETERS:
            assert pose[name] == pytest.approx(frame.params[name], abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(sequences, rates)
def test_key_frames_are_exact_and_in_betweens_stay_between_their_keys(
    items: list[tuple[str, int]], fps: int
) -> None:
    tl = whole_frame_timeline(items, fps)
    frames = tl.frames()
    by_span: dict[int, list] = {}  # type: ignore[type-arg]
    for frame in frames:
        index = tl.index_at(frame.t)
        assert index is not None
        by_span.setdefault(index, []).append(frame)
    for index, span_frames in by_span.items():
        positions = tl.key_positions(index)
        target = tl.target_after(index)
        keys = [f for f in span_frames if f.kind == "key"]
        assert keys[0] is span_frames[0] and keys[0].params == positions[0]
        if len(positions) == 2 and tl.in_betweens(index) > 0:
            assert keys[1].params == positions[1]
        # the pieces of the ramp: first -> (second ->) target
        bounds = list(positions) + [target]
        for frame in span_frames:
            for name in PARAMETERS:
                lo = min(b[name] for b in bounds)
                hi = max(b[name] for b in bounds)
                assert lo - 1e-9 <= frame.params[name] <= hi + 1e-9


@settings(max_examples=200, deadline=None)
@given(sequences, rates, st.floats(0, 1))
def test_clock_driven_pose_is_continuous_within_an_fu_with_in_betweens(
    items: list[tuple[str, int]], fps: int, where: float
) -> None:
    tl = whole_frame_timeline(items, fps)
    index = min(int(where * len(tl)), len(tl) - 1)
    span = tl.spans[index]
    if tl.in_betweens(index) == 0:
        return
    step = span.duration / 1000
    t0 = span.start + where * (span.duration - step)
    a, b = tl.pose_at(t0), tl.pose_at(t0 + step)
    assert abs(a[JAW] - b[JAW]) <= 20 * 1000 * step / span.duration


def test_a_pause_stays_closed_until_shortly_before_the_next_fu() -> None:
    frames = timeline("rest:1.0 AA:0.1", 30).frames()
    jaw = jaws(frames)
    assert jaw[:27] == [90.0] * 27  # 30 frames of rest; only the last 4 move (0.12 s)
    assert jaw[27:30] == pytest.approx([90 + 4.25 * k / 4 for k in (1, 2, 3)])
    assert frames[30].kind == "key" and jaw[30] == 94.25
    short = jaws(timeline("rest:0.1 AA:0.1", 30).frames())  # shorter than the ramp: eq. 2 as printed
    assert short[:3] == pytest.approx([90, 90 + 4.25 / 3, 90 + 8.5 / 3])
