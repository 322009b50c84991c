"""The head pose a call sends: what a tracker measures, cut to what the receiver cannot predict.

For a camera tracker (or any source), one call, from any thread::

    head = sender.head                        # a `HeadPoseQueue` (`SenderCore.head`)
    head.put(media_time, yaw, pitch, roll)    # every tracked frame; degrees, `common.head_pose`
                                              # has the axes and signs

`media_time` is the sender's audio clock (seconds of captured audio) at the
instant the frame was taken, as for expressions; times must increase. When
the face is lost, stop calling `put`: the receiver holds the last pose for
`head_pose.HOLD` seconds and then eases back to facing the camera. The
call's send loop drains the queue with `take(media_time)`.

Why so little goes: `HeadPoseFilter` keeps a sample only when the receiver's
own rule (`head_pose.head_at` over what was sent: straight lines, and past
the newest sample the last rate for a moment) would miss it by more than
`dead_band` degrees on some axis. A still head therefore sends nothing, and
a steady turn a sample now and then; at most `max_rate` samples a second go.
Kept samples wait up to `max_delay` seconds to share a frame (a frame costs
more than the three bytes a sample adds to it). A head held away from the
camera is re-sent every `refresh` seconds so the receiver does not let go.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

from lipsynch.common import wire
from lipsynch.common.errors import InvalidSpec
from lipsynch.common.head_pose import Sample, head_at

#: A pose sample every this many seconds of media time at most (30 Hz).
MAX_RATE = 30.0
#: A head held still away from the camera is sent again after this many seconds: the receiver holds
#: the last pose for `head_pose.HOLD` (5 s), so 2 s to spare. Every 2 s cost the camera's conversation
#: (`scripts/bench_camera.py`) 18 bit/s more, with the shown head's error the same.
REFRESH = 3.0


def _quantised(t: float, yaw: float, pitch: float, roll: float) -> Sample:
    """The sample as the receiver will see it (whole cs, quarter degrees, within the wire's range)."""
    step = float(wire.HEAD_STEPS_PER_DEGREE)
    lim = wire.MAX_HEAD_DEGREES

    def q(a: float) -> float:
        return round(min(max(a, -lim), lim) * step) / step

    return (round(t * 100.0) / 100.0, q(yaw), q(pitch), q(roll))


class HeadPoseFilter:
    """Dead band, rate limit, batching and refresh of head-pose samples: pure, no clock, no lock."""

    def __init__(
        self,
        *,
        dead_band: float = 2.0,
        max_rate: float = MAX_RATE,
        max_delay: float = 0.15,
        refresh: float = REFRESH,
    ) -> None:
        self.dead_band = dead_band
        self.min_interval = 1.0 / max_rate
        self.max_delay = max_delay
        self.refresh = refresh
        self._known: list[Sample] = []  # sent, newest last (the last two are all the rule needs)
        self._pending: list[Sample] = []  # kept, waiting for company
        self._latest: Sample | None = None  # the newest sample taken in
        self._last_t: float | None = None  # its media time as measured
        #: samples taken in, kept (sent or waiting), and the frames they went in
        self.samples_in = 0
        self.samples_kept = 0
        self.messages = 0

    def _seen(self) -> list[Sample]:
        return (self._known + self._pending)[-2:]

    def push(self, media_time: float, yaw: float, pitch: float, roll: float) -> list[wire.HeadPose]:
        """Take one measured pose; return the messages due now (often none)."""
        if not all(math.isfinite(v) for v in (media_time, yaw, pitch, roll)) or media_time < 0.0:
            return []
        if self._last_t is not None and media_time < self._last_t + self.min_interval - 0.001:
            return []  # faster than the rate limit, or out of order
        self._last_t = media_time
        sample = _quantised(media_time, yaw, pitch, roll)
        self.samples_in += 1
        self._latest = sample
        seen = self._seen()
        if not seen or sample[0] > seen[-1][0]:
            guess = head_at(seen, sample[0])
            if max(abs(sample[i + 1] - guess[i]) for i in range(3)) > self.dead_band:
                self._keep(sample)
        return self.take(media_time)

    def _keep(self, sample: Sample) -> None:
        self._pending.append(sample)
        self.samples_kept += 1

    def take(self, media_time: float) -> list[wire.HeadPose]:
        """The messages due at `media_time`: kept samples that waited `max_delay`, and refreshes."""
        seen = self._seen()
        latest = self._latest
        if (
            latest is not None
            and seen
            and latest[0] - seen[-1][0] >= self.refresh
            and max(abs(a) for a in latest[1:]) > self.dead_band
        ):
            self._keep(latest)
        pending = self._pending
        if not pending:
            return []
        if media_time - pending[0][0] < self.max_delay and len(pending) < wire.MAX_HEAD_SAMPLES:
            return []
        self._known = (self._known + pending)[-2:]
        self._pending = []
        self.messages += 1
        return [wire.HeadPose(tuple(pending))]

    def flush(self) -> list[wire.HeadPose]:
        """Whatever is kept, now (the end of a stream)."""
        if not self._pending:
            return []
        return self.take(self._pending[0][0] + self.max_delay)

    def restart(self) -> None:
        """A peer that (re)joined knows nothing sent before: the newest pose goes again (if turned)."""
        self._known = []
        latest = self._latest
        if (
            latest is not None
            and latest not in self._pending
            and max(abs(a) for a in latest[1:]) > self.dead_band
        ):
            self._keep(latest)


class HeadPoseQueue:
    """`HeadPoseFilter` behind a lock: a tracker thread puts, the call's send loop takes."""

    def __init__(self, head_filter: HeadPoseFilter | None = None) -> None:
        self.filter = head_filter if head_filter is not None else HeadPoseFilter()
        self._lock = threading.Lock()
        self._due: list[wire.HeadPose] = []

    def put(self, media_time: float, yaw: float, pitch: float, roll: float) -> None:
        """One measured pose (degrees) at the sender's media time; safe from any thread."""
        with self._lock:
            self._due += self.filter.push(media_time, yaw, pitch, roll)

    def take(self, media_time: float) -> list[wire.HeadPose]:
        """The messages to send now."""
        with self._lock:
            due, self._due = self._due, []
            return due + self.filter.take(media_time)

    def flush(self) -> list[wire.HeadPose]:
        with self._lock:
            due, self._due = self._due, []
            return due + self.filter.flush()

    def restart(self) -> None:
        """A new peer (or the same one back): it gets the head's pose afresh."""
        with self._lock:
            self.filter.restart()


# -- a scripted head, for recordings, tests and the loopback ------------------------------------


class HeadScript:
    """Key poses from a JSON file, eased between, sampled at `MAX_RATE` as a tracker would be.

    The file is a list of ``{"t": seconds, "yaw": deg, "pitch": deg, "roll": deg}``
    (missing angles are 0), times increasing; before the first and after the
    last key the head holds that key.
    """

    def __init__(self, keys: list[Sample], rate: float = MAX_RATE) -> None:
        if not keys:
            raise InvalidSpec("a head script needs at least one key pose")
        self.keys = keys
        self.rate = rate
        self._next = 0  # index of the next frame to sample

    @classmethod
    def load(cls, path: str | Path) -> HeadScript:
        path = Path(path)
        try:
            items = json.loads(path.read_text())
        except FileNotFoundError:
            raise InvalidSpec(f"head script {path} does not exist") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InvalidSpec(f"head script {path} is not readable JSON: {exc}") from None
        if not isinstance(items, list):
            raise InvalidSpec(f"head script {path}: expected a JSON list of key poses")
        keys: list[Sample] = []
        for i, item in enumerate(items):
            try:
                key = (float(item["t"]), *(float(item.get(a, 0.0)) for a in ("yaw", "pitch", "roll")))
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                raise InvalidSpec(f"head script {path}, item {i}: {exc!r}") from None
            if not all(math.isfinite(v) for v in key) or (keys and key[0] <= keys[-1][0]):
                raise InvalidSpec(f"head script {path}, item {i}: times must be finite and increase")
            keys.append((key[0], key[1], key[2], key[3]))
        return cls(keys)

    def at(self, t: float) -> tuple[float, float, float]:
        """The scripted head at media time `t` (smoothstep between keys)."""
        keys = self.keys
        if t <= keys[0][0]:
            return keys[0][1], keys[0][2], keys[0][3]
        for a, b in zip(keys, keys[1:], strict=False):
            if t < b[0]:
                x = (t - a[0]) / (b[0] - a[0])
                w = x * x * (3.0 - 2.0 * x)
                return a[1] + (b[1] - a[1]) * w, a[2] + (b[2] - a[2]) * w, a[3] + (b[3] - a[3]) * w
        return keys[-1][1], keys[-1][2], keys[-1][3]

    def advance(self, media_time: float) -> list[Sample]:
        """Frames up to `media_time` not yet given, as a 30 Hz tracker would give them."""
        out: list[Sample] = []
        while self._next / self.rate <= media_time:
            t = self._next / self.rate
            out.append((t, *self.at(t)))
            self._next += 1
        return out
