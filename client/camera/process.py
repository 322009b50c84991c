"""`CameraProcess`: the camera in a process of its own, behind `CameraSource`'s interface.

Why a process: in a thread of the call's process the tracker and the
estimator hold the GIL for a few milliseconds a frame (MediaPipe's results
become Python objects, the fit is numpy on small arrays), and the call's
event loop, which paces and sends the audio, waits for it each time: a 1 ms
timer beside the tracking ran at a third of its rate. The analysis and the
drawing are in processes of their own for the same reason (README, "Three
processes a party").

The child (started with ``spawn``: the parent has threads and an event loop)
runs a `CameraSource` on its own: its thread reads, paces and tracks, ten
nice steps below the call. The call's media time reaches it through shared
memory (two doubles: the media time and the monotonic time it was set at),
so setting it never blocks; readings come back through a pipe, read by a
thread of the parent, which also hands each frame's head pose on (`on_pose`).
Expression events are made in the parent, as `CameraSource.advance` makes
them, so both behave alike to the call.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from .envelopes import CameraExpressions, CameraUpdate
from .expression import Reading
from .frames import FrameSpec
from .pose import HeadPose
from .source import CLOCK_RUN_ON, MAX_FPS, CameraSource, CameraStats, MediaClock


class SharedClock(MediaClock):
    """The parent's media clock read in the child: (media time, monotonic time) in shared memory."""

    def __init__(self, cells: Any) -> None:
        super().__init__()
        self._cells = cells

    def set(self, media_time: float) -> None:
        self._cells[1] = time.monotonic()
        self._cells[0] = media_time

    def now(self) -> float | None:
        media, at = float(self._cells[0]), float(self._cells[1])
        if media < 0.0:
            return None
        return media + min(max(time.monotonic() - at, 0.0), CLOCK_RUN_ON)


def _child(conn: Connection, spec: FrameSpec, cells: Any, late: float, max_fps: float) -> None:
    """Track in a `CameraSource` here; readings and what it says go back up the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    lock = threading.Lock()

    def send(message: tuple[object, ...]) -> None:
        with lock, contextlib.suppress(OSError, ValueError):
            conn.send(message)

    source = CameraSource(
        spec, on_state=lambda text: send(("say", text)), late=late, max_fps=max_fps, clock=SharedClock(cells)
    )
    closing = threading.Event()

    def watch() -> None:
        with contextlib.suppress(EOFError, OSError):
            conn.recv()  # ("close",), or the parent went away
        closing.set()

    threading.Thread(target=watch, name="camera-close", daemon=True).start()
    source.start()
    told_ready = False
    while not closing.is_set():
        if not told_ready and source.ready.is_set():
            send(("ready",))
            told_ready = True
        readings = source.drain()
        if readings:
            send(("readings", readings))
        elif not source.running:
            break
        closing.wait(0.01)
    source.close(summary=False)
    readings = source.drain()
    if readings:
        send(("readings", readings))
    send(("stats", source.stats))


class CameraProcess:
    """Frames of `spec` tracked in a child process; `advance` hands the call its events."""

    def __init__(
        self,
        spec: FrameSpec,
        *,
        on_state: Callable[[str], None] | None = None,
        late: float = 0.05,
        max_fps: float = MAX_FPS,
        on_pose: Callable[[float, float, float, float], None] | None = None,
    ) -> None:
        self.spec = spec
        self.on_state = on_state or (lambda text: None)
        self.late = late
        self.max_fps = max_fps
        self.on_pose = on_pose
        self.envelopes = CameraExpressions()
        self.stats = CameraStats()
        self.latest: Reading | None = None
        self.taken: deque[tuple[float, Reading]] = deque(maxlen=4096)
        self.poses: deque[tuple[float, HeadPose]] = deque(maxlen=256)
        self._ctx = multiprocessing.get_context("spawn")
        self._cells = self._ctx.Array("d", [-1.0, 0.0], lock=False)
        self._clock = SharedClock(self._cells)
        self._lock = threading.Lock()
        self._readings: list[Reading] = []
        self._conn: Connection | None = None
        self._process: Any = None
        self._reader: threading.Thread | None = None
        self._events = 0
        self.ready = threading.Event()

    def start(self) -> None:
        if self._process is not None:
            return
        self._conn, child_conn = self._ctx.Pipe()
        self._process = self._ctx.Process(
            target=_child,
            args=(child_conn, self.spec, self._cells, self.late, self.max_fps),
            name="lipsynch-camera",
            daemon=True,
        )
        self._process.start()
        child_conn.close()
        self._reader = threading.Thread(target=self._read, name="camera-reader", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            self._read_messages()
        finally:
            self.ready.set()  # a child that has gone is nothing to wait for

    def _read_messages(self) -> None:
        assert self._conn is not None
        while True:
            try:
                kind, *rest = self._conn.recv()
            except (EOFError, OSError):
                return
            if kind == "ready":
                self.ready.set()
            elif kind == "readings":
                readings: list[Reading] = rest[0]
                with self._lock:
                    self._readings += readings
                if self.on_pose is not None:
                    for r in readings:
                        if r.pose is not None:
                            self.on_pose(r.t, r.pose.yaw, r.pose.pitch, r.pose.roll)
            elif kind == "say":
                self.on_state(str(rest[0]))
            elif kind == "stats":
                events = self.stats.events
                self.stats = rest[0]
                self.stats.events = events
                return

    def advance(self, media_time: float) -> list[CameraUpdate]:
        """The call's media time is now `media_time`: the camera's frames that changed something."""
        self._clock.set(media_time)
        with self._lock:
            readings, self._readings = self._readings, []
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

    @property
    def running(self) -> bool:
        return self._process is not None and self._process.is_alive()

    def close(self, timeout: float = 3.0) -> None:
        if self._process is None:
            return
        if self._conn is not None:
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(("close",))
        if self._reader is not None:
            self._reader.join(timeout)
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(1.0)
        if self._conn is not None:
            self._conn.close()
        st = self.stats
        self.on_state(
            f"camera: {st.tracked} frames tracked ({st.faces} with one face, {st.skipped} skipped "
            f"as late), {st.events} expression events"
        )
        self._process = None
