"""The camera beside the call: a thread reads, paces and tracks frames; the call takes the results.

    reader thread: frames (device or file) -> FaceTracker -> ExpressionEstimator -> readings
    sending loop:  advance(media time) -> readings so far -> CameraExpressions -> changes to send

The sending loop never waits for the camera: `advance` only swaps a list
under a lock. The thread paces a recording on the call's media clock (a
frame at t seconds into the video is tracked when the call's audio reaches
t; a frame already a `late` behind is skipped, so a slow tracker follows the
newest frames rather than falling behind; at most `MAX_FPS` frames a second
are tracked, `NICE` steps below the call), and stamps a live camera's frames
with the media time they arrive at. Any failure (no such device, busy, the
video ends or breaks) stops the thread, is said once, and leaves the call
going from the voice cues; the expression eases back to neutral on its own
(`envelopes`).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lipsynch.common.errors import DeviceError

from .envelopes import CameraExpressions, CameraUpdate
from .expression import ExpressionEstimator, Reading
from .frames import MAX_SIZE, FrameSpec, read_frames
from .pose import HeadPose
from .tracker import FaceTracker, Tracked

log = logging.getLogger("lipsynch.camera")

#: How far past the newest media time the clock runs on the wall clock between two audio blocks.
CLOCK_RUN_ON = 0.1
#: Frames tracked a second at most: a 30 fps camera's every other frame, for half the CPU; a blink
#: (100-150 ms) still spans two, and the round trip's blinks are all found at 15.
MAX_FPS = 15.0
#: How much nicer than the call the camera's thread (and the tracker's threads it starts) runs.
#: Without it a loopback with --video on 2 cores showed 15-18 frames a second (28.5 without the
#: camera), with it 24.7-28.1: the receiver's drawing came second to the sender's tracking.
NICE = 10


def _lower_priority() -> None:
    """The camera yields to the call's audio, analysis and drawing: on Linux a thread's nice value is
    its own, and the threads MediaPipe starts from it inherit it."""
    if hasattr(os, "setpriority") and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)


class CameraFeed(Protocol):
    """What the call drives: `CameraSource` (a thread here) and `CameraProcess` (a child process)."""

    #: where each tracked frame's (media time, yaw, pitch, roll) goes (`SenderCore.head.put`)
    on_pose: Callable[[float, float, float, float], None] | None
    #: the frames' changes as the peer has them (`restart` when a peer joins afresh)
    envelopes: CameraExpressions
    #: the newest frame's estimate (None before the first): whether the camera sees the face now
    latest: Reading | None
    #: where the frames come from (`spec.live`: a camera device, else a recording paced by the call)
    spec: FrameSpec
    #: set once the tracker has loaded and the source's first frame is decoded, or the camera has
    #: failed: nothing more to wait for
    ready: threading.Event

    def start(self) -> None: ...
    def advance(self, media_time: float) -> list[CameraUpdate]: ...
    def close(self, timeout: float = ...) -> None: ...


class MediaClock:
    """The call's media time as the sending loop last set it, run on by the wall clock in between."""

    def __init__(self, now: Callable[[], float] = time.monotonic) -> None:
        self._now = now
        self._lock = threading.Lock()
        self._media: float | None = None
        self._at = 0.0
        self.changed = threading.Event()

    def set(self, media_time: float) -> None:
        with self._lock:
            self._media, self._at = media_time, self._now()
        self.changed.set()

    def now(self) -> float | None:
        with self._lock:
            if self._media is None:
                return None
            return self._media + min(max(self._now() - self._at, 0.0), CLOCK_RUN_ON)


@dataclass
class CameraStats:
    frames: int = 0  # read from the source
    tracked: int = 0
    skipped: int = 0  # a recording's frames already late when their turn came
    thinned: int = 0  # frames left out to keep to `max_fps`
    faces: int = 0  # frames with exactly one face
    track_seconds: float = 0.0  # wall time spent tracking
    events: int = 0
    error: str | None = None

    @property
    def tracked_fps(self) -> float:
        return self.tracked / self.track_seconds if self.track_seconds > 0 else 0.0


class CameraSource:
    """Frames of `spec` tracked in a thread of their own; `advance` hands the call its events."""

    def __init__(
        self,
        spec: FrameSpec,
        *,
        on_state: Callable[[str], None] | None = None,
        estimator: ExpressionEstimator | None = None,
        tracker: Callable[[], FaceTracker] = FaceTracker,
        late: float = 0.05,
        max_fps: float = MAX_FPS,
        now: Callable[[], float] = time.monotonic,
        on_pose: Callable[[float, float, float, float], None] | None = None,
        clock: MediaClock | None = None,
    ) -> None:
        self.spec = spec
        self.on_state = on_state or (lambda text: None)
        self.estimator = estimator or ExpressionEstimator()
        self.envelopes = CameraExpressions()
        self._make_tracker = tracker
        self.late = late
        self.max_fps = max_fps
        self.clock = clock or MediaClock(now)
        self.stats = CameraStats()
        self._lock = threading.Lock()
        self._readings: list[Reading] = []
        #: (media time, pose) of every frame with a face, for whoever sends the head pose
        self.poses: deque[tuple[float, HeadPose]] = deque(maxlen=256)
        self.latest: Reading | None = None
        #: (media time when taken, reading) of the last readings the call took: what was paced when
        self.taken: deque[tuple[float, Reading]] = deque(maxlen=4096)
        #: called from the thread with (media time, yaw, pitch, roll) for every frame with a face
        #: (`SenderCore.head.put`); a lost face calls nothing, and the receiver eases the head back
        self.on_pose = on_pose
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_stamp: float | None = None
        self.ready = threading.Event()

    # -- the call's side ----------------------------------------------------------

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
            self._thread.start()

    def advance(self, media_time: float) -> list[CameraUpdate]:
        """The call's media time is now `media_time`: the camera's frames that changed something."""
        self.clock.set(media_time)
        return self.events_for(media_time, self.drain())

    def drain(self) -> list[Reading]:
        """The readings made since the last call, oldest first."""
        with self._lock:
            readings, self._readings = self._readings, []
        return readings

    def events_for(self, media_time: float, readings: list[Reading]) -> list[CameraUpdate]:
        """The changes for readings taken at `media_time`."""
        if not readings:
            return []
        self.latest = readings[-1]
        for r in readings:
            self.taken.append((media_time, r))
            if r.pose is not None:
                self.poses.append((r.t, r.pose))
        updates = self.envelopes.update(readings)
        self.stats.events += sum(len(u.events) for u in updates)
        return updates

    def take_poses(self) -> list[tuple[float, HeadPose]]:
        """The head poses since the last call (media time, pose), oldest first."""
        out = list(self.poses)
        self.poses.clear()
        return out

    def close(self, timeout: float = 2.0, summary: bool = True) -> None:
        self._stop.set()
        self.clock.changed.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if self._thread is not None and summary:
            st = self.stats
            self.on_state(
                f"camera: {st.tracked} frames tracked ({st.faces} with one face, {st.skipped} skipped "
                f"as late), {st.events} expression events"
            )

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- the reading thread -------------------------------------------------------

    def _run(self) -> None:
        _lower_priority()
        try:
            began = time.monotonic()
            tracker = self._make_tracker()
            try:
                tracker.track(np.zeros((MAX_SIZE[1], MAX_SIZE[0], 3), np.uint8))  # the graph's first frame
                self.on_state(f"face tracker ready ({time.monotonic() - began:.1f} s)")
                self._read(tracker)
            finally:
                tracker.close()
        except DeviceError as exc:
            self._failed(str(exc))
        except Exception as exc:  # the camera must never take the call down
            log.exception("camera thread")
            self._failed(f"the camera stopped: {exc}")
        finally:
            self.ready.set()

    def _failed(self, text: str) -> None:
        self.stats.error = text
        self.on_state(f"warning: {text}; the call goes on from the voice")

    def _read(self, tracker: FaceTracker) -> None:
        frames = iter(read_frames(self.spec))
        # Ready once the source is open and its first frame decoded: a recording's clock starts then
        # (on a loaded machine opening the file took 2 s after the tracker had loaded, every frame of
        # them was skipped as late, and the calibration took in the smile that came after).
        first = next(frames, None)
        self.ready.set()
        for t, rgb in itertools.chain(() if first is None else (first,), frames):
            if self._stop.is_set():
                return
            self.stats.frames += 1
            if self.spec.live:
                stamp = self.clock.now()
                if stamp is None:
                    continue  # the call has not started: nothing to stamp it with
            else:
                now = self._wait_for(t)
                if now is None:
                    return
                if now - t > self.late:
                    self.stats.skipped += 1
                    continue
                stamp = t
            if self._last_stamp is not None and stamp < self._last_stamp + 1.0 / self.max_fps - 0.005:
                self.stats.thinned += 1
                continue
            self._last_stamp = stamp
            self._track(tracker, stamp, rgb)
        if self.spec.video is not None and not self._stop.is_set():
            self.on_state(f"{self.spec.describe()} ended; the call goes on from the voice")

    def _wait_for(self, t: float) -> float | None:
        """Wait until the call's media time reaches `t`; that time, or None when stopped."""
        while not self._stop.is_set():
            now = self.clock.now()
            if now is not None and now >= t:
                return now
            self.clock.changed.clear()
            self.clock.changed.wait(0.05 if now is None else min(0.05, max(t - now, 0.001)))
        return None

    def _track(self, tracker: FaceTracker, stamp: float, rgb: np.ndarray) -> None:
        began = time.perf_counter()
        tracked: Tracked = tracker.track(rgb)
        reading = self.estimator.update(stamp, tracked.points)
        self.stats.track_seconds += time.perf_counter() - began
        self.stats.tracked += 1
        self.stats.faces += tracked.faces == 1
        with self._lock:
            self._readings.append(reading)
        if reading.pose is not None and self.on_pose is not None:
            self.on_pose(stamp, reading.pose.yaw, reading.pose.pitch, reading.pose.roll)
