"""`ProcessSink`: the face rendered (and recorded, or shown) in a process of its own.

Why a process: moderngl holds the GIL while llvmpipe draws and the pixels
are read back. Rendered from a thread, every frame froze the event loop
that receives, relays and plays the audio: measured, a 2 ms timer beside a
render thread overshot by 5 ms at the median and 23 ms at p95, which the
jitter buffer saw as network jitter and answered with more delay. In a
child process the renderer shares nothing with the call but a pipe.

A child that dies (killed, a crash in the GL driver) is started again
from the next frame, at most `MAX_RESTARTS` times a call; the sound never
waits for it. The new child shows the peer's face again (its bytes are
kept and built once more) and draws at the same size; a recording goes on
in a new file beside the first (``call.1.mp4``: the old one ends where its
process died), from the death on: the sound heard while the new child
started, over the last picture (frozen meanwhile, as on a screen).

The child builds the real sink from a `SinkSpec` (an MP4 `RecordingSink`
or a GLFW `WindowSink`) and obeys commands in order: ``prepare``,
``render`` (answered with ``rendered`` once drawn, so the parent still
measures when a frame was ready), ``show`` (write or present a frame drawn
earlier), ``audio`` (heard PCM, for the recording), ``face_data`` (the
peer's `.face` bytes: built here, beside the drawing, and shown from the
frame after; answered with ``face_ready``), ``face`` (a built face, or None:
the default head), ``scale`` (the drawing's size), ``mark`` (a mark about the
peer, "microphone muted": a window's title shows it), ``close``. A window's
keys and its close button travel back as messages. The parent's
`ProcessSink` has the `FrameSink` interface, so the playout is unchanged.

Why the peer's face is built here: this process has already built the
default head (its mesh, muscle fields and painted atlas, which the fitted
one starts from) to draw it, and the fitted model, a few megabytes of
arrays, would otherwise cross a pipe to get here. It is built in a thread,
so frames go on being drawn meanwhile; it is handed to the sink between two
frames, in the thread that draws.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing
import os
import queue
import signal
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from lipsynch.common.errors import RenderError
from lipsynch.common.muscles import Pose

if TYPE_CHECKING:
    from .face_transfer import PeerFace

log = logging.getLogger("lipsynch.call")

#: Frames drawn and not yet shown that the child keeps (the writer runs a little behind the drawing).
KEEP_FRAMES = 8
START_TIMEOUT = 60.0
#: How many times a call's render process is started again before the call fails with it.
MAX_RESTARTS = 3
#: The drawing's CPU priority against the call's (nice steps). Measured in a duplex loopback on two
#: cores, +3 cost a quarter of the frame rate for no gain in lip sync once the settling pass (the
#: analysis's one heavy burst) ran at +10; a machine too slow for 30 fps shows
#: fewer frames (`receiver.pacing`).
NICE_STEPS = 0


@dataclass(frozen=True)
class SinkSpec:
    """What to build in the child: a recording (``path``) or a window (``title``)."""

    kind: Literal["recording", "window"]
    width: int = 640
    height: int = 480
    fps: float = 30.0
    path: str | None = None
    title: str = "lipsynch"


def _build(spec: SinkSpec, send: Callable[[tuple[str, Any]], None]) -> Any:
    from .sinks import RecordingSink, WindowSink

    if spec.kind == "recording":
        assert spec.path is not None
        return RecordingSink(spec.path, width=spec.width, height=spec.height, fps=spec.fps)
    return WindowSink(
        width=spec.width,
        height=spec.height,
        title=spec.title,
        on_key=lambda key: send(("key", key)),
        on_close=lambda: send(("closed", None)),
    )


def _same_pose(a: Pose | None, b: Pose) -> bool:
    return a is not None and a.keys() == b.keys() and all(abs(a[k] - b[k]) < 1e-4 for k in b)


#: OpenBLAS threads in the child. Its numpy work is small (a fitted face's 113-point warp, the
#: drawing's matrices); measured on two busy cores, a threaded 113 x 113 solve took 110-190 ms
#: waiting for its second thread, against 0.1-0.4 ms on one. Read when the child loads numpy,
#: so it is set in its environment as it starts.
BLAS_THREADS = "1"


@contextlib.contextmanager
def _blas_threads_for_the_child() -> Iterator[None]:
    names = ("OPENBLAS_NUM_THREADS",)
    kept = {name: os.environ.get(name) for name in names}
    for name in names:
        os.environ.setdefault(name, BLAS_THREADS)
    try:
        yield
    finally:
        for name, value in kept.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class _FaceBuilds:
    """The peer's faces being built in a thread of the child; the newest asked for is the one kept."""

    def __init__(self) -> None:
        self.wanted: int | None = None  # the build whose result is shown (None: no build wanted)
        self.done: queue.Queue[tuple[int, object, float]] = queue.Queue()

    @staticmethod
    def warm() -> None:
        """What any peer's face is built from (a tenth of a second or two, once): done before the
        call connects, it is not done beside the first build, where it would double that build."""
        from .face_transfer import warm_face_builds

        try:
            warm_face_builds()
        except Exception:  # noqa: BLE001, S110 - only a head start: a build does the same and reports
            pass

    def start(self, gen: int, data: bytes) -> None:
        self.wanted = gen
        threading.Thread(target=self._build, args=(gen, data), name="lipsynch-face", daemon=True).start()

    def _build(self, gen: int, data: bytes) -> None:
        from .face_transfer import build_peer_face

        began = time.perf_counter()
        try:
            result: object = build_peer_face(data)
        except Exception as exc:  # noqa: BLE001 - any failure leaves the default head, reported in one line
            result = f"the peer's face model could not be built ({type(exc).__name__}: {exc})"
        self.done.put((gen, result, time.perf_counter() - began))

    @property
    def pending(self) -> bool:
        return self.wanted is not None


def _child(conn: Connection, spec: SinkSpec) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # One llvmpipe thread: measured 15 ms of one core a frame at 640x480, against 13 ms of wall
    # time on two; in a call the other core is the peer's, the analysis's and the encoder's.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    if NICE_STEPS:
        try:
            os.nice(NICE_STEPS)
        except OSError:
            pass
    frames: OrderedDict[int, object] = OrderedDict()
    sink: Any = None
    last: tuple[Pose, object] | None = None
    # Encoding (libx264 releases the GIL) runs beside the drawing, on the other core.
    writes: queue.Queue[tuple[Callable[[Any], None], object] | None] = queue.Queue()
    failed: list[BaseException] = []

    def write() -> None:
        while (item := writes.get()) is not None:
            if not failed:
                try:
                    item[0](item[1])
                except BaseException as exc:  # reported at close
                    failed.append(exc)

    writer = threading.Thread(target=write, name="lipsynch-encode", daemon=True)
    writer.start()
    builds = _FaceBuilds()

    def built() -> None:
        """Show a face the thread has built (if it is still the one wanted), between two frames."""
        nonlocal last
        while True:
            try:
                gen, result, seconds = builds.done.get_nowait()
            except queue.Empty:
                return
            if gen != builds.wanted:
                continue  # replaced or withdrawn meanwhile
            builds.wanted = None
            if isinstance(result, str):
                conn.send(("face_ready", (gen, result, seconds)))
                continue
            sink.set_face(result)
            sink.prepare()  # the face's GL objects made now, not in the next frame's time
            last = None
            conn.send(("face_ready", (gen, None, seconds)))

    try:
        sink = _build(spec, conn.send)
        while True:
            if builds.pending:
                while not conn.poll(0.01):
                    built()
                built()
            op, arg = conn.recv()
            if op == "render":
                fid, pose = arg
                if spec.kind == "recording" and last is not None and _same_pose(last[0], pose):
                    frames[fid] = last[1]  # a still face (a pause) is the same picture: not drawn again
                else:
                    frames[fid] = sink.render(pose)
                    last = (pose, frames[fid])
                while len(frames) > KEEP_FRAMES:
                    frames.popitem(last=False)
                conn.send(("rendered", fid))
            elif op == "show":
                writes.put((sink.show, frames[arg]))
            elif op == "audio":
                writes.put((sink.audio, np.frombuffer(arg, dtype=np.int16)))
            elif op == "mark":  # a mark about the peer: a window shows it in its title
                if hasattr(sink, "set_mark"):
                    sink.set_mark(arg)
            elif op == "scale":  # draw at this share of each side from the next frame
                sink.set_render_scale(arg)
            elif op == "face_data":  # the peer's .face bytes: built beside the drawing
                builds.start(*arg)
            elif op == "face":  # the peer's own face (or None: the default head), from the next frame
                builds.wanted = None
                sink.set_face(arg)
                last = None
            elif op == "prepare":
                sink.prepare()
                builds.warm()
                conn.send(("prepared", None))
            elif op == "close":
                writes.put(None)
                writer.join()
                if failed:
                    raise failed[0]
                sink.close()
                sink = None
                conn.send(("closed_ok", None))
                return
    except (EOFError, BrokenPipeError):  # the parent went away
        pass
    except BaseException as exc:
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except (OSError, ValueError):
            pass
    finally:
        if sink is not None:
            try:
                sink.close()
            except Exception:  # noqa: BLE001 - closing after a failure: the first error is the one reported
                pass


class ProcessSink:
    """A `FrameSink` whose drawing, encoding and window live in a child process."""

    def __init__(
        self,
        spec: SinkSpec,
        *,
        on_key: Callable[[str], None] | None = None,
        on_close: Callable[[], None] | None = None,
    ) -> None:
        self.spec = spec
        self.shows_at_slot = spec.kind == "recording"
        self.path = Path(spec.path) if spec.path else None
        self.on_key = on_key or (lambda key: None)
        self.on_close = on_close or (lambda: None)
        self._send_lock = threading.Lock()
        self._next_id = 0
        self._closed = False
        self.frames = 0
        self._face_gen = 0
        self._face_done: dict[int, Callable[[str | None, float], None]] = {}
        #: the peer's face as last sent (its `.face` bytes, or a built face), sent again to a new child
        self._face_sent: tuple[str, object] | None = None
        self._scale = 1.0
        self._mark: str | None = None
        self.restarts = 0
        #: every restart: (monotonic time the death was seen, time the new child was ready)
        self.restarted: list[tuple[float, float]] = []
        #: each recording file and the monotonic time its start stands for (None: nothing shown yet)
        self.segments: list[tuple[Path, float | None]] = [(self.path, None)] if self.path else []
        self._first_fid = 0  # frames drawn before this, by a child that died, are not shown
        self._held_audio: list[bytes] = []  # heard while a new process starts (the writer thread's)
        self._segment_t0 = 0.0
        self._segment_started = True
        self._spawn(spec)

    def _spawn(self, spec: SinkSpec) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child_conn = ctx.Pipe()
        self._process = ctx.Process(
            target=_child, args=(child_conn, spec), name="lipsynch-render", daemon=True
        )
        with _blas_threads_for_the_child():
            self._process.start()
        child_conn.close()
        self._replies: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._reader = threading.Thread(
            target=self._read,
            args=(self._conn, self._replies, self._process),
            name="lipsynch-render-out",
            daemon=True,
        )
        self._reader.start()

    @property
    def pid(self) -> int | None:
        """The render process's id (a new one after a restart)."""
        return self._process.pid

    def _read(self, conn: Connection, replies: queue.Queue[tuple[str, Any]], process: Any) -> None:
        try:
            while True:
                kind, arg = conn.recv()
                if kind == "key":
                    self.on_key(arg)
                elif kind == "closed":
                    self.on_close()
                elif kind == "face_ready":
                    gen, failure, seconds = arg
                    done = self._face_done.pop(gen, None)
                    if done is not None:
                        done(failure, seconds)
                else:
                    replies.put((kind, arg))
        except (EOFError, OSError):
            process.join(1.0)
            replies.put(("error", f"the render process exited (code {process.exitcode})"))

    def _gone(self) -> bool:
        return not self._closed and not self._process.is_alive()

    def _restart(self) -> None:
        """Start a new child in place of one that died (in the GL thread, between two frames)."""
        code = self._process.exitcode
        if self.restarts >= MAX_RESTARTS:
            raise RenderError(f"the render process exited (code {code}), {self.restarts} restarts already")
        self.restarts += 1
        died = time.monotonic()
        log.warning(
            "the render process exited (code %s); starting it again (restart %d of %d)",
            code,
            self.restarts,
            MAX_RESTARTS,
        )
        spec = self.spec
        if self.path is not None:
            path = self.path.with_name(f"{self.path.stem}.{self.restarts}{self.path.suffix}")
            spec = dataclasses.replace(spec, path=str(path))
            self.segments.append((path, None))
        with self._send_lock:
            self._conn.close()
            self._first_fid = self._next_id
            self._segment_t0 = died  # the new recording starts here: its sound is held from now
            self._segment_started = False
            self._spawn(spec)
        self.prepare()
        if self._scale != 1.0:
            self._send("scale", self._scale)
        if self._mark is not None:
            self._send("mark", self._mark)
        if self._face_sent is not None:
            op, arg = self._face_sent
            if op == "face_data":
                self._face_gen += 1
                arg = (self._face_gen, arg)
            self._send(op, arg)
        self.restarted.append((died, time.monotonic()))
        log.warning("the render process is back (restart %d of %d)", self.restarts, MAX_RESTARTS)

    def _send(self, op: str, arg: object) -> None:
        try:
            with self._send_lock:
                self._conn.send((op, arg))
        except (OSError, ValueError) as exc:
            raise RenderError(f"the render process is gone ({exc})") from None

    def _wait(self, expected: str, timeout: float | None = None) -> Any:
        try:
            kind, arg = self._replies.get(timeout=timeout)
        except queue.Empty:
            raise RenderError(f"the render process did not answer within {timeout:.0f} s") from None
        if kind == "error":
            self._replies.put((kind, arg))  # every later call fails the same way
            raise RenderError(f"rendering failed: {arg}")
        if kind != expected:
            raise RenderError(f"the render process answered {kind!r}, expected {expected!r}")
        return arg

    def prepare(self) -> None:
        self._send("prepare", None)
        self._wait("prepared", START_TIMEOUT)

    def render(self, pose: Pose) -> object:
        if self._gone():
            self._restart()
        fid = self._next_id
        self._next_id += 1
        try:
            self._send("render", (fid, dict(pose)))
            self._wait("rendered")
        except RenderError:
            if not self._gone():
                raise
            self._restart()  # it died drawing this frame: the new one draws it
            fid = self._next_id
            self._next_id += 1
            self._send("render", (fid, dict(pose)))
            self._wait("rendered")
        return fid

    def show(self, frame: object) -> None:
        if isinstance(frame, int) and frame < self._first_fid:
            return  # drawn by a render process that died
        try:
            if not self._segment_started:
                # A new recording: the sound heard while its process started, then this frame, which
                # stands for the slots the restart took (the picture froze meanwhile), as a slow
                # frame does; so its frames and its audio both start where the old one stopped.
                for pcm in self._held_audio:
                    self._send("audio", pcm)
                self._held_audio = []
            self._send("show", frame)
        except RenderError:
            if not self._gone():
                raise
            return  # the drawing thread starts a new one
        if not self._segment_started:
            self._segment_started = True
            path, _ = self.segments[-1] if self.segments else (None, None)
            if path is not None:
                self.segments[-1] = (path, self._segment_t0)
        self.frames += 1

    def set_render_scale(self, scale: float) -> None:
        """Draw at `scale` of each side from the next frame (`face.reduced`)."""
        self._scale = float(scale)
        self._send("scale", float(scale))

    def set_mark(self, mark: str | None) -> None:
        """A mark about the peer ("microphone muted"), or None: a window's title shows it."""
        self._mark = mark
        self._send("mark", mark)

    def set_face(self, face: PeerFace | None) -> None:
        """Show the peer's own face (a `PeerFace`, pickled across) or the default head, from the next
        frame on; a face being built (`load_face`) is dropped."""
        self._face_done.clear()
        self._face_sent = ("face", face)
        self._send("face", face)

    def load_face(self, data: bytes, done: Callable[[str | None, float], None]) -> None:
        """Build the peer's face from its `.face` bytes in the render process and show it from the
        frame after; `done(failure, seconds)` is called (from a thread of this sink) once it is shown,
        failure None, or with the one-line reason the default head stays. Replaces a build under way."""
        self._face_gen += 1
        self._face_done.clear()
        self._face_done[self._face_gen] = done
        self._face_sent = ("face_data", bytes(data))
        self._send("face_data", (self._face_gen, bytes(data)))

    def audio(self, samples: np.ndarray) -> None:
        pcm = np.ascontiguousarray(samples, dtype=np.int16).tobytes()
        if not self._segment_started:
            self._held_audio.append(pcm)  # a new process is starting: its recording gets it
            return
        try:
            self._send("audio", pcm)
        except RenderError:
            if not self._gone():
                raise

    def close(self) -> None:
        """Flush and close the recording or window, then let the child exit."""
        if self._closed:
            return
        self._closed = True
        try:
            self._send("close", None)
            self._wait("closed_ok", 60.0)
        finally:
            self._process.join(10.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(2.0)
            self._conn.close()
