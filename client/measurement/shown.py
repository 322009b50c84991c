"""The face as a viewer sees it: streamed FU events replayed through a receiver's scheduler.

The analysis measures (`scores`) score the *settled* answer, the
newest revision of every FU known in advance. A viewer sees something else:
each FU from the moment it arrives, revisions only if they come before
their media time is shown, and the look-ahead scheduler's easing toward
FUs that came late. `shown_trajectory` replays a stream of events in the
order and at the times they were emitted (sender media time at emission,
``emitted_at``, plus a network delay) against a receiver that shows media
time m at ``m + playout_delay``, with the scheduler choosing that delay as
in a call. It samples the mouth at 100 Hz of media time, in the layout of
`scores.trajectory` (jaw first, then the six lip muscles), so
the two compare sample by sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lipsynch.client.receiver.scheduler import LookAheadScheduler
from lipsynch.common.events import FuEvent
from lipsynch.common.muscles import JAW, MOUTH_MUSCLES

SAMPLE_RATE_HZ = 100.0


def shown_trajectory(
    events: Sequence[FuEvent],
    duration: float,
    *,
    fps: float = 30.0,
    network_delay: float = 0.02,
    scheduler: LookAheadScheduler | None = None,
) -> np.ndarray:
    """The mouth shown at 100 Hz of media time over [0, duration): shape (samples, 7).

    `scheduler` (a fresh one) replaces the call's, e.g. one held at a fixed playout delay.
    """

    def arrival(e: FuEvent) -> float:
        return (e.emitted_at if e.emitted_at is not None else e.start) + network_delay

    ordered = sorted(events, key=lambda e: (arrival(e), e.seq, e.revision))
    scheduler = scheduler or LookAheadScheduler(fps)
    count = max(1, int(math.floor(duration * SAMPLE_RATE_HZ + 1e-9)))
    out = np.empty((count, 1 + len(MOUTH_MUSCLES)))
    i = 0
    for k in range(count):
        media = k / SAMPLE_RATE_HZ
        now = media + scheduler.playout_delay  # when the receiver shows this media time
        while i < len(ordered) and arrival(ordered[i]) <= now:
            scheduler.add_fu(ordered[i], arrival(ordered[i]))
            i += 1
        pose = scheduler.pose(media)
        out[k, 0] = pose[JAW]
        out[k, 1:] = [pose[m] for m in MOUTH_MUSCLES]
    return out


@dataclass(frozen=True)
class MouthError:
    jaw_rmse: float  # degrees
    lip_rmse: float  # Euclidean over the six lip muscles
    samples: int


def mouth_error(a: np.ndarray, b: np.ndarray) -> MouthError:
    """RMS difference of two 100 Hz mouth trajectories (the shorter length counts)."""
    n = min(len(a), len(b))
    d = a[:n] - b[:n]
    return MouthError(
        float(np.sqrt(np.mean(d[:, 0] ** 2))), float(np.sqrt(np.mean(np.sum(d[:, 1:] ** 2, axis=1)))), n
    )
