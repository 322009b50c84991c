"""The peer's head pose over media time: samples in, yaw, pitch and roll for any instant out.

Pure and synchronous like the scheduler. It is asked for the same media time
as the face (the audio clock's), so the head keeps the lips' playout delay
and needs no clock of its own. Between samples the head moves in a straight
line, past the newest it goes on at the last rate for a moment, holds, and
some seconds later eases back to facing the camera: `common.head_pose.head_at`,
the rule the sender's filter predicts with, so what the filter left out is
what this puts back.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from dataclasses import dataclass

from lipsynch.common.head_pose import Angles, Sample, head_at

#: Samples kept before the one in use (the rule looks two back) plus a margin for late ones.
KEEP_BEHIND = 8


@dataclass
class HeadTrackStats:
    samples: int = 0
    #: samples that came after their media time had been shown (the head may have jumped a little)
    late: int = 0


class HeadPoseTrack:
    """Head-pose samples of one stream, ordered by media time; `at(t)` is the head to show at `t`."""

    def __init__(self) -> None:
        self._samples: list[Sample] = []
        self._times: list[float] = []
        self._shown: float | None = None
        self.stats = HeadTrackStats()

    @property
    def active(self) -> bool:
        """Whether the peer has sent a head pose (before that the head is not part of the pose)."""
        return self.stats.samples > 0

    def add(self, samples: Iterable[Sample]) -> None:
        """Samples from one message; one at the time of a sample already held replaces it."""
        for sample in samples:
            t = sample[0]
            self.stats.samples += 1
            if self._shown is not None and t < self._shown:
                self.stats.late += 1
            i = bisect.bisect_left(self._times, t)
            if i < len(self._times) and self._times[i] == t:
                self._samples[i] = sample
            else:
                self._samples.insert(i, sample)
                self._times.insert(i, t)

    def at(self, media_time: float) -> Angles:
        """(yaw, pitch, roll) in degrees to show at `media_time`."""
        self._shown = media_time if self._shown is None else max(self._shown, media_time)
        # drop what no later instant needs (the rule reads at most two samples before `t`)
        cut = bisect.bisect_right(self._times, self._shown) - KEEP_BEHIND
        if cut > 0:
            del self._samples[:cut], self._times[:cut]
        return head_at(self._samples, media_time)

    def clear(self) -> None:
        """A new stream (the peer rejoined): its head starts from facing the camera."""
        self._samples.clear()
        self._times.clear()
        self._shown = None
