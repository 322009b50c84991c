"""Key frames and in-betweens (paper eqs. 1-4), discrete and clock-driven.

A timeline is a sequence of contiguous FU spans in media time. It offers two
views of the same motion:

- `Timeline.frames(fps)`: the paper's discrete frame generator, exactly;
- `Timeline.pose_at(t)`: the pose at any media time, so that a renderer at
  any frame rate stays on the audio clock.

At frame instants of rate R, with FU durations that are whole frames, the two
agree exactly (tested by property tests).

Our reading of the paper, where it is ambiguous:

- eq. 1: ``n = floor(R t)`` if ``floor(R t) > k`` else 0, with k = 1 for a
  phoneme and 2 for a diphthong. ``floor`` is taken with a tolerance of
  1e-9 frames so that 0.7 s at 30 fps is 21 frames, not 20.
- With n > 0 the FU spans n frames, its key frame first; eq. 2's
  ``1 <= i < n`` are the in-betweens, and frame n is the next FU's key frame.
- With n = 0 the key frame is held for the FU's whole duration: no
  in-betweens, the next FU's key frame follows directly (a jump). A
  diphthong that short holds its initial position.
- eq. 2 (``c_i = min{c_f, c_l} + j |c_f - c_l| / n``) is a linear ramp from
  the FU's key value c_f to the next FU's first key value c_l: c_f + (i/n)(c_l - c_f).
- A diphthong splits n into ``n1 = floor(n/3)`` frames from its initial
  position toward its second (eq. 3) and ``n2 = n - n1`` from there toward the
  next FU (eq. 4). Frame n1 shows the second position exactly: a second key frame.
- Every parameter is interpolated, relaxed ones included (a muscle the next
  FU does not use relaxes along the ramp).
- The last FU of a timeline has no successor: it holds its own final position.
- ``rest`` (silence, our addition to the paper's FUs) ramps toward the next
  FU only over its last `REST_RAMP_S` seconds (at least one frame) and holds
  the closed mouth before that: eq. 2 over a whole pause would open the
  mouth slowly through a second of silence. Speech FUs follow eq. 2 as printed.
- h takes the first position of the FU after it; NG holds the last position
  of the FU before it. Resolved right to left for h, then left to right for
  NG, then h again (so "NG h" and "h NG" both resolve); what still has no
  neighbour (h at the end, NG at the start, "h NG" alone) is rest.
- Gaps between spans are filled with rest.
- Clock-driven evaluation uses the continuous frame position
  ``u = n (tau - start) / duration``; with whole-frame durations u is the
  frame index i at frame instants, so both views agree.
- In the discrete view, a frame belongs to the span that contains its
  instant ``f / R``. With durations that are not whole frames a span can
  hold n + 1 frame instants; such a frame shows the target c_l.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from .errors import InvalidDuration, InvalidFrameRate, InvalidInput, InvalidSpec
from .fu import FOLLOWING_FU, HELD_FU, REST, check_fu, is_diphthong, key_positions
from .muscles import PARAMETERS, Pose, rest_pose

FRAME_TOLERANCE = 1e-9
#: How long before the next FU a pause starts to move toward it (about 4 frames at 30 fps).
REST_RAMP_S = 0.12
TIME_TOLERANCE = 1e-9

FrameKind = Literal["key", "between"]


def check_fps(fps: float) -> float:
    if not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise InvalidFrameRate(f"frame rate must be a positive number, got {fps!r}")
    return float(fps)


def check_duration(duration: float, fu: str = "") -> float:
    if not math.isfinite(duration) or duration <= 0:
        what = f" of FU {fu!r}" if fu else ""
        raise InvalidDuration(f"duration{what} must be positive, got {duration!r}")
    return float(duration)


def frames_between_keys(duration: float, fps: float, diphthong: bool) -> int:
    """Paper eq. 1: n = floor(R t) if floor(R t) > k else 0 (k = 1 phoneme, 2 diphthong)."""
    check_duration(duration)
    check_fps(fps)
    whole = math.floor(fps * duration + FRAME_TOLERANCE)
    k = 2 if diphthong else 1
    return whole if whole > k else 0


def lerp(a: float, b: float, s: float) -> float:
    return a + (b - a) * s


def lerp_pose(a: Mapping[str, float], b: Mapping[str, float], s: float) -> Pose:
    return {name: lerp(a[name], b[name], s) for name in PARAMETERS}


@dataclass(frozen=True)
class FuSpan:
    """One FU from `start` to `end`, in media seconds."""

    fu: str
    start: float
    end: float

    def __post_init__(self) -> None:
        check_fu(self.fu)
        if not (math.isfinite(self.start) and math.isfinite(self.end)):
            raise InvalidInput(f"FU {self.fu!r} has a non-finite time")
        check_duration(self.end - self.start, self.fu)

    @property
    def duration(self) -> float:
        return self.end - self.start


def spans_from_durations(items: Iterable[tuple[str, float]], start: float = 0.0) -> list[FuSpan]:
    """Contiguous spans from (FU, duration) pairs, the first starting at `start`."""
    spans: list[FuSpan] = []
    t = start
    for fu, duration in items:
        check_fu(fu)
        check_duration(duration, fu)
        spans.append(FuSpan(fu, t, t + duration))
        t += duration
    return spans


def parse_fu_spec(spec: str) -> list[tuple[str, float]]:
    """Parse "n:0.100 AW:0.400 rest:0.200" into (FU, duration) pairs."""
    items: list[tuple[str, float]] = []
    tokens = spec.replace(",", " ").split()
    if not tokens:
        raise InvalidSpec("no FUs given: expected items like 'n:0.100 AW:0.400'")
    for token in tokens:
        name, sep, value = token.partition(":")
        if not sep or not name or not value:
            raise InvalidSpec(f"malformed FU item {token!r}: expected NAME:SECONDS, e.g. AW:0.400")
        check_fu(name)
        try:
            duration = float(value)
        except ValueError:
            raise InvalidSpec(f"malformed duration in {token!r}: {value!r} is not a number") from None
        check_duration(duration, name)
        items.append((name, duration))
    return items


@dataclass(frozen=True)
class Frame:
    """One generated frame of the discrete view."""

    index: int
    t: float
    fu: str
    kind: FrameKind
    params: Pose


@dataclass(frozen=True)
class _Resolved:
    span: FuSpan
    positions: tuple[Pose, ...]  # one, or two for a diphthong
    n: int  # eq. 1, at the timeline's evaluation (frame position scale)


class Timeline:
    """Contiguous FU spans with their positions resolved; evaluates eqs. 1-4.

    `fps` sets the frame rate R used by eq. 1 for the clock-driven view too
    (the number of in-between frames decides whether a short FU is held).
    """

    def __init__(self, spans: Sequence[FuSpan], fps: float = 30.0) -> None:
        self.fps = check_fps(fps)
        self.spans = self._fill_gaps(spans)
        positions = self._resolve_positions(self.spans)
        self._items = [
            _Resolved(
                span,
                pos,
                frames_between_keys(span.duration, self.fps, is_diphthong(span.fu)),
            )
            for span, pos in zip(self.spans, positions, strict=True)
        ]
        self._starts = [s.start for s in self.spans]

    @staticmethod
    def _fill_gaps(spans: Sequence[FuSpan]) -> list[FuSpan]:
        out: list[FuSpan] = []
        for span in spans:
            if out:
                prev_end = out[-1].end
                if span.start < prev_end - TIME_TOLERANCE:
                    raise InvalidInput(f"FU spans overlap or are out of order at {span.start:.3f} s")
                if span.start > prev_end + TIME_TOLERANCE:
                    out.append(FuSpan(REST, prev_end, span.start))
            out.append(span)
        return out

    @staticmethod
    def _resolve_positions(spans: Sequence[FuSpan]) -> list[tuple[Pose, ...]]:
        found: list[tuple[Pose, ...] | None] = [key_positions(s.fu).positions for s in spans]

        def resolve_h() -> None:
            for i in range(len(spans) - 1, -1, -1):
                if spans[i].fu == FOLLOWING_FU and found[i] is None and i + 1 < len(spans):
                    nxt = found[i + 1]
                    if nxt is not None:
                        found[i] = (dict(nxt[0]),)

        resolve_h()
        for i, span in enumerate(spans):
            if span.fu == HELD_FU and found[i] is None and i > 0:
                prev = found[i - 1]
                if prev is not None:
                    found[i] = (dict(prev[-1]),)
        resolve_h()
        return [pos if pos is not None else (rest_pose(),) for pos in found]

    # -- queries -----------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.spans)

    @property
    def start(self) -> float:
        return self.spans[0].start if self.spans else 0.0

    @property
    def end(self) -> float:
        return self.spans[-1].end if self.spans else 0.0

    def index_at(self, t: float) -> int | None:
        """Index of the span containing media time t (start inclusive), or None outside."""
        if not self.spans or t < self.start - TIME_TOLERANCE or t >= self.end:
            return None
        return max(0, bisect.bisect_right(self._starts, t + TIME_TOLERANCE) - 1)

    def key_positions(self, index: int) -> tuple[Pose, ...]:
        return self._items[index].positions

    def target_after(self, index: int) -> Pose:
        """c_l: the first key position of the next FU, or the own final one at the end."""
        if index + 1 < len(self._items):
            return self._items[index + 1].positions[0]
        return self._items[index].positions[-1]

    def in_betweens(self, index: int) -> int:
        return self._items[index].n

    # -- clock-driven view -------------------------------------------------------

    def pose_at(self, t: float) -> Pose:
        """The pose at media time t; rest before the first span, the final pose after."""
        if not self.spans:
            return rest_pose()
        if t < self.start:
            return rest_pose()
        index = self.index_at(t)
        if index is None:
            return dict(self._items[-1].positions[-1])
        item = self._items[index]
        u = item.n * (t - item.span.start) / item.span.duration
        return self._pose_at_position(index, u)

    def _pose_at_position(self, index: int, u: float) -> Pose:
        item = self._items[index]
        n = item.n
        first = item.positions[0]
        if n == 0:
            return dict(first)
        target = self.target_after(index)
        if item.span.fu == REST:
            ramp = min(n, max(1, math.ceil(REST_RAMP_S * self.fps - FRAME_TOLERANCE)))
            return lerp_pose(first, target, min(max(u - (n - ramp), 0.0) / ramp, 1.0))
        if len(item.positions) == 1:
            return lerp_pose(first, target, min(u / n, 1.0))
        second = item.positions[1]
        n1 = n // 3
        n2 = n - n1
        if u < n1:
            return lerp_pose(first, second, u / n1)
        return lerp_pose(second, target, min((u - n1) / n2, 1.0))

    # -- discrete view -----------------------------------------------------------

    def frames(self, fps: float | None = None) -> list[Frame]:
        """The paper's frame sequence at rate R (default: the timeline's)."""
        rate = self.fps if fps is None else check_fps(fps)
        timeline = self if rate == self.fps else Timeline(self.spans, rate)
        out: list[Frame] = []
        if not timeline.spans:
            return out
        first = math.ceil(timeline.start * rate - FRAME_TOLERANCE)
        last = math.ceil(timeline.end * rate - FRAME_TOLERANCE)  # exclusive
        span_first_frame: dict[int, int] = {}
        for f in range(first, last):
            t = f / rate
            index = timeline.index_at(t)
            if index is None:
                continue
            i = f - span_first_frame.setdefault(index, f)
            kind, params = timeline._frame(index, i)
            out.append(Frame(f, t, timeline.spans[index].fu, kind, params))
        return out

    def _frame(self, index: int, i: int) -> tuple[FrameKind, Pose]:
        item = self._items[index]
        n = item.n
        if i == 0 or n == 0:
            return "key", dict(item.positions[0])
        if len(item.positions) == 2 and i == n // 3:
            return "key", dict(item.positions[1])
        return "between", self._pose_at_position(index, float(i))
