"""The analysis quality measures of docs/design.md section 5.1, computed from FU spans.

Both trajectories go through the same `Timeline(spans, fps).pose_at(t)` the
receiver uses, sampled at 100 Hz from 0 to the end of the clip, so the
numbers say how far the *face* is from the face the reference alignment
would give, not how many phone labels differ.

- **jaw RMSE** (degrees): RMS of the jaw-angle difference over the samples.
- **lip RMSE**: RMS over the samples of the Euclidean norm of the difference
  of the six lip-muscle contractions (ZMJ, ILS, ILI, MENT, RIS, OO).
- **closure recall**: of the reference bilabials (p, b, m) of at least 30 ms,
  the share with a *closed key frame* of the analysis (an FU whose resolved
  key position is closed and relaxed: p, b, m, rest, or an h/NG resolving to
  one) overlapping the closure widened by 40 ms on each side. Key frames,
  not 100 Hz samples, are tested: a closure is shown exactly at its key frame
  and the ramp leaves it at once, so sampling could miss it.
- **closure precision**: of the analysed bilabials (p, b, m), the share that
  overlap a closed key frame of the reference widened the same way (a p
  shown during reference silence keeps the mouth shut, as it should).
- **emit latency**: per final FU, the media time when its occurrence (`seq`)
  was first emitted minus its final start.
- **vowels shown closed**: of the 100 Hz samples inside a reference vowel
  where the reference mouth is open (jaw more than 0.5 deg or a lip muscle
  above 0.3), the share where the face shows a closed, relaxed mouth (jaw
  within 0.2 deg of closed, every lip muscle under 0.1): the price of
  closures shown where there are none.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from lipsynch.common.events import FuEvent
from lipsynch.common.fu import CLOSED_FUS
from lipsynch.common.muscles import JAW, JAW_CLOSED, MOUTH_MUSCLES
from lipsynch.common.timeline import FuSpan, Timeline

SAMPLE_RATE_HZ = 100.0
CLOSURE_MIN_S = 0.030
CLOSURE_TOLERANCE_S = 0.040
CLOSED_EPS = 1e-6


def trajectory(spans: Sequence[FuSpan], duration: float, fps: float = 30.0) -> np.ndarray:
    """Mouth parameters at 100 Hz over [0, duration): shape (samples, 7), jaw first."""
    timeline = Timeline(spans, fps)
    count = max(1, int(math.floor(duration * SAMPLE_RATE_HZ + 1e-9)))
    out = np.empty((count, 1 + len(MOUTH_MUSCLES)))
    for i in range(count):
        pose = timeline.pose_at(i / SAMPLE_RATE_HZ)
        out[i, 0] = pose[JAW]
        out[i, 1:] = [pose[m] for m in MOUTH_MUSCLES]
    return out


VOWEL_FUS = frozenset("AA AE AH AO AX AW AY EH ER EY IH IY OW OY UH UW".split())


def vowels_closed(
    shown: np.ndarray, reference: np.ndarray, reference_spans: Sequence[FuSpan]
) -> tuple[int, int]:
    """(vowel samples shown closed, open vowel samples) between a shown and a reference trajectory."""
    n = min(len(shown), len(reference))
    t = np.arange(n) / SAMPLE_RATE_HZ
    vowel = np.zeros(n, dtype=bool)
    for span in reference_spans:
        if span.fu in VOWEL_FUS:
            vowel |= (t >= span.start) & (t < span.end)
    ref_open = (reference[:n, 0] - JAW_CLOSED > 0.5) | np.any(reference[:n, 1:] > 0.3, axis=1)
    shown_closed = (shown[:n, 0] - JAW_CLOSED < 0.2) & np.all(shown[:n, 1:] < 0.1, axis=1)
    wanted = vowel & ref_open
    return int(np.sum(wanted & shown_closed)), int(np.sum(wanted))


def closed_key_intervals(spans: Sequence[FuSpan], fps: float = 30.0) -> list[tuple[float, float]]:
    """(start, end) of every span whose resolved key position is closed and relaxed."""
    timeline = Timeline(spans, fps)
    out = []
    for i, span in enumerate(timeline.spans):
        pose = timeline.key_positions(i)[0]
        if pose[JAW] - JAW_CLOSED <= CLOSED_EPS and all(pose[m] <= CLOSED_EPS for m in MOUTH_MUSCLES):
            out.append((span.start, span.end))
    return out


def _overlaps(a: tuple[float, float], intervals: Iterable[tuple[float, float]], pad: float) -> bool:
    lo, hi = a[0] - pad, a[1] + pad
    return any(s < hi and e > lo for s, e in intervals)


@dataclass(frozen=True)
class ClosureCounts:
    reference: int  # reference closures of at least 30 ms
    found: int  # of those, shown closed by the analysis
    analysed: int  # analysed p/b/m spans
    confirmed: int  # of those, within 40 ms of a reference closed key frame

    @property
    def recall(self) -> float:
        return self.found / self.reference if self.reference else math.nan

    @property
    def precision(self) -> float:
        return self.confirmed / self.analysed if self.analysed else math.nan


def closure_counts(
    analysed: Sequence[FuSpan], reference: Sequence[FuSpan], fps: float = 30.0
) -> ClosureCounts:
    ref_closures = [
        (s.start, s.end) for s in reference if s.fu in CLOSED_FUS and s.duration >= CLOSURE_MIN_S - 1e-9
    ]
    shown = closed_key_intervals(analysed, fps)
    found = sum(_overlaps(c, shown, CLOSURE_TOLERANCE_S) for c in ref_closures)
    ana_closures = [(s.start, s.end) for s in analysed if s.fu in CLOSED_FUS]
    ref_shown = closed_key_intervals(reference, fps)
    confirmed = sum(_overlaps(c, ref_shown, CLOSURE_TOLERANCE_S) for c in ana_closures)
    return ClosureCounts(len(ref_closures), found, len(ana_closures), confirmed)


@dataclass(frozen=True)
class TrajectoryError:
    jaw_rmse: float  # degrees
    lip_rmse: float  # contraction units, Euclidean over the six lip muscles
    samples: int


def trajectory_error(
    analysed: Sequence[FuSpan], reference: Sequence[FuSpan], duration: float, fps: float = 30.0
) -> TrajectoryError:
    a = trajectory(analysed, duration, fps)
    r = trajectory(reference, duration, fps)
    d = a - r
    jaw = float(np.sqrt(np.mean(d[:, 0] ** 2)))
    lip = float(np.sqrt(np.mean(np.sum(d[:, 1:] ** 2, axis=1))))
    return TrajectoryError(jaw, lip, len(d))


def is_retired(event: FuEvent) -> bool:
    from lipsynch.client.analysis.track import is_retired as retired

    return retired(event)


def final_spans(events: Iterable[FuEvent]) -> list[FuSpan]:
    """The latest revision of every occurrence, as spans in start order.

    An occurrence still open (no end) ends where the next one starts; spans
    are clipped so that they never overlap.
    """
    latest: dict[int, FuEvent] = {}
    for ev in events:
        if ev.seq not in latest or ev.revision >= latest[ev.seq].revision:
            latest[ev.seq] = ev
    ordered = sorted(latest.values(), key=lambda e: (e.start, e.seq))
    spans: list[FuSpan] = []
    for i, ev in enumerate(ordered):
        nxt = ordered[i + 1].start if i + 1 < len(ordered) else None
        end = ev.end if ev.end is not None else nxt
        if end is None:
            continue
        if nxt is not None:
            end = min(end, nxt)
        start = max(ev.start, spans[-1].end) if spans else ev.start
        if end - start > 1e-9:
            spans.append(FuSpan(ev.fu, start, end))
    return spans


def emit_latencies(events: Iterable[FuEvent]) -> list[float]:
    """Per occurrence: first emission time minus its final start (seconds); retired ones skipped."""
    first: dict[int, float] = {}
    latest: dict[int, FuEvent] = {}
    for ev in events:
        if ev.emitted_at is not None and ev.seq not in first:
            first[ev.seq] = ev.emitted_at
        if ev.seq not in latest or ev.revision >= latest[ev.seq].revision:
            latest[ev.seq] = ev
    return [first[s] - latest[s].start for s in sorted(latest) if s in first and not is_retired(latest[s])]


def open_mouth_seconds(
    spans: Sequence[FuSpan], duration: float, fps: float = 30.0, threshold_deg: float = 1.0
) -> float:
    """Seconds of [0, duration) in which the face's jaw is open by more than `threshold_deg`."""
    jaw = trajectory(spans, duration, fps)[:, 0]
    return float(np.count_nonzero(np.abs(jaw - JAW_CLOSED) > threshold_deg)) / SAMPLE_RATE_HZ
