"""Timestamped events a sender streams: FUs and expressions, in media time.

Media time is the sender's audio sample clock in seconds (docs/design.md section 2.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import InvalidDuration, InvalidInput
from .fu import check_fu


@dataclass(frozen=True)
class FuEvent:
    """One FU occurrence. The sender emits it as soon as its identity is stable.

    `end` is None while the FU is still going on; a later event with the same
    `seq` and a higher `revision` replaces it (new identity, start or end).
    `emitted_at` is the media time of the newest analysed sample when this
    revision was produced: a measurement, not needed for playback.
    """

    fu: str
    start: float
    end: float | None = None
    seq: int = 0
    revision: int = 0
    emitted_at: float | None = None

    def __post_init__(self) -> None:
        check_fu(self.fu)
        if not math.isfinite(self.start) or self.start < 0:
            raise InvalidInput(f"FU start must be a finite media time >= 0, got {self.start}")
        if self.end is not None and (not math.isfinite(self.end) or self.end <= self.start):
            raise InvalidDuration(
                f"FU {self.fu!r} ends at {self.end} which is not after its start {self.start}"
            )
        if self.seq < 0 or self.revision < 0:
            raise InvalidInput("FU seq and revision must be >= 0")


@dataclass(frozen=True)
class ExpressionEvent:
    """An expression (or a single muscle) with a piecewise-linear intensity envelope.

    `points` are (media time, intensity) pairs, times strictly increasing,
    intensities in [0, 1]; the intensity is 0 before the first point and
    after the last. `name` is an expression (see `expressions.EXPRESSIONS`)
    or a muscle/jaw parameter name.
    """

    name: str
    points: tuple[tuple[float, float], ...]
    seq: int = 0

    def __post_init__(self) -> None:
        from .expressions import check_expression_name

        check_expression_name(self.name)
        if not self.points:
            raise InvalidInput("an expression envelope needs at least one point")
        last = -math.inf
        for t, v in self.points:
            if not (math.isfinite(t) and math.isfinite(v)):
                raise InvalidInput("expression envelope points must be finite")
            if t <= last:
                raise InvalidInput("expression envelope times must increase strictly")
            if not 0.0 <= v <= 1.0:
                raise InvalidInput(f"expression intensity {v} is outside [0, 1]")
            last = t

    @property
    def start(self) -> float:
        return self.points[0][0]

    @property
    def end(self) -> float:
        return self.points[-1][0]

    def intensity_at(self, t: float) -> float:
        """Linear between points, 0 outside the envelope."""
        pts = self.points
        if t < pts[0][0] or t > pts[-1][0]:
            return 0.0
        if len(pts) == 1:
            return pts[0][1]
        lo, hi = 0, len(pts) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if pts[mid][0] <= t:
                lo = mid
            else:
                hi = mid
        (t0, v0), (t1, v1) = pts[lo], pts[hi]
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
