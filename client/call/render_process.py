"""`ProcessSink`: the face rendered (and recorded, or shown) in a process of its own.

Why a process: moderngl holds the GIL while llvmpipe draws and the pixels
are read back. Rendered from a thread, every frame froze the event loop
that receives, relays and plays the audio: measured, a 2 ms timer beside a
render thread overshot by 5 ms at the median and 23 ms at p95, which the
jitter buffer saw as network jitter and answered with more delay. In a
child process the renderer shares nothing with the call but a pipe.

A child that dies (killed, a crash in the GL driver) is replaced from the
next frame, at most `MAX_RESTARTS` times a call; the sound never waits for
it. The replacement is a standby: a second child started once the first has
drawn (beside it, the two shared the CPU the call's start waits for), and
paused while the peer's fitted face is built (`PAUSE_AT_MOST`), which
builds what it draws with (imports, the default head, its GL context
or a hidden window, a first frame) and then idles, given the peer's face,
the drawing's size and the mark as they change; taking over costs it only
its sink (``activate``). A new standby is started `STANDBY_AFTER` seconds
after a takeover; with none left, a child is started from nothing, as
before (1-2 s on two busy cores, the face frozen meanwhile). A recording
goes on in a new file beside the first (``call.1.mp4``: the old one ends
where its process died), from the death on: the sound heard while the new
child took over, over the last picture (frozen meanwhile, as on a screen).

The child builds the real sink from a `SinkSpec` (an MP4 `RecordingSink`
or a GLFW `WindowSink`) and obeys commands in order: ``prepare``,
``render`` (answered with ``rendered`` once drawn, so the parent still
measures when a frame was ready), ``show`` (write or present a frame drawn
earlier), ``audio`` (heard PCM, for the recording), ``face_data`` (the
peer's `.face` bytes: built here, beside the drawing, and shown from the
frame after; answered with ``face_ready``), ``face`` (a built face, or None:
the default head), ``scale`` (the drawing's size), ``mark`` (a mark about the
peer, "microphone muted": a window's title shows it), ``own_face`` (the
caller's own `.face` bytes, for the self-view: an inset drawn in the pose
each ``render`` carries beside the peer's, `face.inset`), ``activate`` (a
standby takes over), ``close``. A window's keys and its close button travel
back as messages. The parent's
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
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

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
#: The nice steps of the numpy work of a standby started mid-call (its thread only, on Linux): idle
#: CPU, never the call's. The first standby, started with the sink and built while the call begins,
#: is not niced: on two cores at load 6, niced, it was not ready 10 s later, when the first process
#: was killed.
STANDBY_NICE = 10
#: Seconds after a standby took over before the next is started: the restart's first seconds are
#: the drawing's, and the call's, to catch up in.
STANDBY_AFTER = 2.0
#: A standby still starting when the peer's fitted face is announced (its hello's face "fitted") or
#: arrives is paused (SIGSTOP) until that face is built, at most this many seconds: the build, which
#: the call's start waits for, shared two busy cores with it (a 3 s loopback with --photo at load
#: 3.4-6.3: built in 0.58-2.01 s beside it, 0.31-1.17 s with it paused).
PAUSE_AT_MOST = 6.0
#: After a pipe error, how long a child is given to show as gone: its end of the pipe closes as the
#: kernel tears it down, a moment before `is_alive` can tell, and that moment is long under load.
DEATH_WAIT = 1.0
#: New poses a second for the self-view's inset (between them it is copied as last drawn): a new one
#: costs 12-18 ms of one core (the mesh's vertices at any size), a copy next to nothing; the page
#: draws at most 12.
INSET_RATE = 12.0


@dataclass(frozen=True)
class SinkSpec:
    """What to build in the child: a recording (``path``) or a window (``title``)."""

    kind: Literal["recording", "window"]
    width: int = 640
    height: int = 480
    fps: float = 30.0
    path: str | None = None
    title: str = "lipsynch"


def _build(spec: SinkSpec, send: Callable[[tuple[str, Any]], None], built: Any = None) -> Any:
    """The sink `spec` asks for, around `built` (a standby's renderer or hidden window) if given."""
    from .sinks import RecordingSink, WindowSink

    if spec.kind == "recording":
        assert spec.path is not None
        return RecordingSink(spec.path, width=spec.width, height=spec.height, fps=spec.fps, renderer=built)
    return WindowSink(
        width=spec.width,
        height=spec.height,
        title=spec.title,
        on_key=lambda key: send(("key", key)),
        on_close=lambda: send(("closed", None)),
        window=built,
    )


def _nice_this_thread(nice: int) -> None:
    """`nice` steps down for the calling thread alone (Linux's nice is per thread; elsewhere it would
    be the whole process's, so nothing is done there)."""
    if nice and sys.platform == "linux":
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)


def _warm_caches(kind: str, nice: int) -> None:
    """The numpy half of a standby's start (the default head's mesh, muscle fields and painted atlas,
    the encoder's imports), `nice` steps down for this thread only: the drawing beside it, and the
    call, keep the CPU they need; the thread ends with it, the process keeps its priority."""
    _nice_this_thread(nice)
    from lipsynch.client.face.model import FaceModel
    from lipsynch.client.face.texture import face_texture

    if kind == "recording":
        from lipsynch.client.video import Mp4Writer  # noqa: F401 - imported ahead
    FaceModel()
    face_texture()


def _warm(spec: SinkSpec, nice: int) -> Any:
    """What a standby draws with once it takes over, built now: a headless renderer or a hidden
    window that has drawn a frame, with a self-view inset (its default head: a call may show it).
    The GL part is made in this (the drawing) thread, as it must be."""
    warming = threading.Thread(target=_warm_caches, args=(spec.kind, nice), name="lipsynch-warm", daemon=True)
    warming.start()
    warming.join()
    if spec.kind == "recording":
        from lipsynch.client.face.renderer import FaceRenderer

        renderer = FaceRenderer(spec.width, spec.height, backend="headless")
        renderer.render({}, stretch=False)
        renderer.render({"jaw": 100.0}, stretch=False, inset={})  # a mouth moved: what deforming builds
        return renderer
    from lipsynch.client.face.window import FaceWindow

    window = FaceWindow(spec.width, spec.height, title=spec.title, visible=False)
    window.show({"jaw": 100.0}, inset={})
    return window


def _same_pose(a: Pose | None, b: Pose) -> bool:
    return a is not None and a.keys() == b.keys() and all(abs(a[k] - b[k]) < 1e-4 for k in b)


def _same_poses(a: tuple[Pose, Pose | None], b: tuple[Pose, Pose | None]) -> bool:
    """The same face and the same inset (both without one, or both in the same pose)."""
    if (a[1] is None) != (b[1] is None):
        return False
    return _same_pose(a[0], b[0]) and (b[1] is None or _same_pose(a[1], b[1]))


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

    #: the thread warming what a face is built from (`warm_beside`), which a build waits for
    warming: ClassVar[threading.Thread | None] = None

    def __init__(self) -> None:
        self.wanted: int | None = None  # the build whose result is shown (None: no build wanted)
        self.done: queue.Queue[tuple[int, object, float]] = queue.Queue()

    @staticmethod
    def warm() -> None:
        """What any peer's face is built from (a tenth of a second or two, once): done while the
        call connects (`warm_beside`), it is not done beside the first build, where it would double
        that build."""
        from .face_transfer import warm_face_builds

        try:
            warm_face_builds()
        except Exception:  # noqa: BLE001, S110 - only a head start: a build does the same and reports
            pass

    @classmethod
    def warm_beside(cls, nice: int = 0) -> None:
        """`warm` in a thread of its own, `nice` steps down, so that what asked for it (the first
        frame's ``prepared``, a standby's readiness: what a call waits for before it connects) does
        not wait for it; a build started meanwhile waits for it rather than doing its work beside it."""

        def run() -> None:
            _nice_this_thread(nice)
            cls.warm()

        cls.warming = threading.Thread(target=run, name="lipsynch-warm", daemon=True)
        cls.warming.start()

    def start(self, gen: int, data: bytes) -> None:
        self.wanted = gen
        threading.Thread(target=self._build, args=(gen, data), name="lipsynch-face", daemon=True).start()

    def _build(self, gen: int, data: bytes) -> None:
        from .face_transfer import build_peer_face

        began = time.perf_counter()
        warming = _FaceBuilds.warming
        if warming is not None:
            warming.join()
        try:
            result: object = build_peer_face(data)
        except Exception as exc:  # noqa: BLE001 - any failure leaves the default head, reported in one line
            result = f"the peer's face model could not be built ({type(exc).__name__}: {exc})"
        self.done.put((gen, result, time.perf_counter() - began))

    @property
    def pending(self) -> bool:
        return self.wanted is not None


def _child(conn: Connection, spec: SinkSpec, standby: bool = False, nice: int = 0) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # One llvmpipe thread: measured 15 ms of one core a frame at 640x480, against 13 ms of wall
    # time on two; in a call the other core is the peer's, the analysis's and the encoder's.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    if NICE_STEPS:
        try:
            os.nice(NICE_STEPS)
        except OSError:
            pass
    from .sinks import set_own_face, set_peer_face

    frames: OrderedDict[int, object] = OrderedDict()
    sink: Any = None
    warm: Any = None  # a standby's renderer or hidden window, until it takes over
    held: dict[str, Any] = {}  # the scale and mark a standby was given, for its sink
    last: tuple[tuple[Pose, Pose | None], object] | None = None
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
    own = _FaceBuilds()  # the caller's own face, for the self-view inset

    def show_face(face: Any) -> None:
        if sink is not None:
            sink.set_face(face)
        else:  # a standby: on what it will draw with, so that taking over costs nothing
            set_peer_face(warm, face)

    def show_own() -> None:
        nonlocal last
        try:
            gen, result, _ = own.done.get_nowait()
        except queue.Empty:
            return
        if gen != own.wanted:
            return
        own.wanted = None
        if isinstance(result, str):  # the inset keeps the default head
            conn.send(("own_face_failed", result.replace("the peer's", "your own")))
        elif sink is not None:
            sink.set_own_face(result)
        else:
            set_own_face(warm, result)  # type: ignore[arg-type]  # a built PeerFace (not a str)
        last = None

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
            show_face(result)
            if sink is not None:
                sink.prepare()  # the face's GL objects made now, not in the next frame's time
            last = None
            conn.send(("face_ready", (gen, None, seconds)))

    try:
        if standby:
            warm = _warm(spec, nice)
            conn.send(("standby_ready", None))
            _FaceBuilds.warm_beside(STANDBY_NICE)  # a head start for the peer's face, on idle CPU
        else:
            sink = _build(spec, conn.send)
        while True:
            if builds.pending or own.pending:
                while not conn.poll(0.01):
                    built()
                    show_own()
                built()
                show_own()
            op, arg = conn.recv()
            if op == "render":
                fid, pose, inset = arg
                if spec.kind == "recording" and last is not None and _same_poses(last[0], (pose, inset)):
                    frames[fid] = last[1]  # a still face (a pause) is the same picture: not drawn again
                else:
                    frames[fid] = sink.render(pose, inset) if inset is not None else sink.render(pose)
                    last = ((pose, inset), frames[fid])
                while len(frames) > KEEP_FRAMES:
                    frames.popitem(last=False)
                conn.send(("rendered", fid))
            elif op == "show":
                writes.put((sink.show, frames[arg]))
            elif op == "audio":
                writes.put((sink.audio, np.frombuffer(arg, dtype=np.int16)))
            elif op == "mark":  # a mark about the peer: a window shows it in its title
                if sink is None:
                    held["mark"] = arg
                elif hasattr(sink, "set_mark"):
                    sink.set_mark(arg)
            elif op == "scale":  # draw at this share of each side from the next frame
                if sink is None:
                    held["scale"] = arg
                else:
                    sink.set_render_scale(arg)
            elif op == "face_data":  # the peer's .face bytes: built beside the drawing
                builds.start(*arg)
            elif op == "own_face":  # the caller's own .face bytes, for the self-view: the same way
                own.start(*arg)
            elif op == "face":  # the peer's own face (or None: the default head), from the next frame
                builds.wanted = None
                show_face(arg)
                last = None
            elif op == "activate":  # a standby takes over: its sink, around what it built
                spec, warm, sink = arg, None, _build(arg, conn.send, warm)
                if "scale" in held:
                    sink.set_render_scale(held["scale"])
                if held.get("mark") is not None and hasattr(sink, "set_mark"):
                    sink.set_mark(held["mark"])
                sink.prepare()
                conn.send(("prepared", None))
            elif op == "prepare":
                sink.prepare()
                conn.send(("prepared", None))
                _FaceBuilds.warm_beside()  # while the call connects
            elif op == "close":
                writes.put(None)
                writer.join()
                if failed:
                    raise failed[0]
                if sink is not None:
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
        for left in (sink, warm):
            if left is not None:
                try:
                    left.close()
                except Exception:  # noqa: BLE001 - closing after a failure: the first error is the one reported
                    pass


#: What a standby has been given: (scale, mark, the peer's face as sent, the caller's own face).
_Given = tuple[float, str | None, tuple[str, object] | None, bytes | None]


class _RenderChild:
    """One render process as the parent holds it: its pipe, and a thread reading its replies."""

    def __init__(
        self,
        spec: SinkSpec,
        standby: bool,
        on_message: Callable[[_RenderChild, str, Any], bool],
        nice: int = 0,
    ) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child_conn = ctx.Pipe()
        self.process = ctx.Process(
            target=_child, args=(child_conn, spec, standby, nice), name="lipsynch-render", daemon=True
        )
        with _blas_threads_for_the_child():
            self.process.start()
        child_conn.close()
        self.standby = standby
        self.started = time.monotonic()
        #: a standby has built what it draws with and reads its pipe (at `ready_at`, monotonic)
        self.ready = threading.Event()
        self.ready_at: float | None = None
        self.replies: queue.Queue[tuple[str, Any]] = queue.Queue()
        #: what a standby has been given: (scale, mark, the `_face_sent` entry, the caller's own face)
        self.given: _Given = (1.0, None, None, None)
        #: the build of the peer's face it was given (its number), and whether it is done
        self.face_gen: int | None = None
        self.face_built = True
        self._on_message = on_message
        self._pause_lock = threading.Lock()
        self.paused = False  # stopped by SIGSTOP (`pause`) until `resume`
        #: its pipe reached its end: the child is gone or going, however long the kernel takes to say so
        self.pipe_closed = False
        threading.Thread(target=self._read, name="lipsynch-render-out", daemon=True).start()

    def _read(self) -> None:
        try:
            while True:
                kind, arg = self.conn.recv()
                if kind == "standby_ready":
                    self.ready_at = time.monotonic()
                    self.ready.set()
                elif not self._on_message(self, kind, arg):
                    self.replies.put((kind, arg))
        except (EOFError, OSError):
            self.pipe_closed = True
            self.process.join(1.0)
            self.replies.put(("error", f"the render process exited (code {self.process.exitcode})"))

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def pause(self) -> bool:
        """Stop the process where it is (SIGSTOP; where there is none, nothing); whether it was."""
        stop = getattr(signal, "SIGSTOP", None)
        with self._pause_lock:
            if not self.paused and stop is not None and self.process.pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.process.pid, stop)
                    self.paused = True
            return self.paused

    def resume(self) -> None:
        with self._pause_lock:
            if self.paused and self.process.pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.process.pid, signal.SIGCONT)
            self.paused = False

    def stop(self, timeout: float = 5.0) -> None:
        """End a process that has nothing to flush (a standby): asked to close, then terminated."""
        self.resume()  # (a stopped process neither reads its pipe nor dies of SIGTERM)
        with contextlib.suppress(OSError, ValueError):
            self.conn.send(("close", None))
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2.0)
        self.conn.close()


class ProcessSink:
    """A `FrameSink` whose drawing, encoding and window live in a child process.

    With `standby` (the default) a second process is kept built and idle beside it (`STANDBY_NICE`
    for its numpy work, nothing drawn), given the peer's face, the scale and the mark as they
    change; when the first dies it takes over between two frames, and a new standby is started
    `STANDBY_AFTER` seconds later. Measured on two busy cores, a process started from nothing took
    1.3-4 s to draw when it built the default head (its mesh, fields and atlas 1.2-4 s of it); loaded
    from the face's cache (`face.derived_cache`), 0.95-1.15 s at load 3, 1.3-2.0 s at 6-10, with its
    encoder open and the face builds warmed (`scripts/bench_render_start.py`).
    """

    def __init__(
        self,
        spec: SinkSpec,
        *,
        on_key: Callable[[str], None] | None = None,
        on_close: Callable[[], None] | None = None,
        standby: bool = True,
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
        #: the self-view: the inset's pose now (None: hidden), and the caller's own `.face` bytes
        self._inset_pose: Callable[[], Pose | None] | None = None
        self._inset_last: tuple[float, Pose | None] = (-1e9, None)  # (when asked, the pose then)
        self._own_face: bytes | None = None
        self.restarts = 0
        #: every restart: (monotonic time the death was seen, time the new child was ready)
        self.restarted: list[tuple[float, float]] = []
        #: per restart, whether a standby took over (False: a process was started from nothing)
        self.taken_over: list[bool] = []
        #: each recording file and the monotonic time its start stands for (None: nothing shown yet)
        self.segments: list[tuple[Path, float | None]] = [(self.path, None)] if self.path else []
        self._first_fid = 0  # frames drawn before this, by a child that died, are not shown
        self._held_audio: list[bytes] = []  # heard while a new process starts (the writer thread's)
        self._segment_t0 = 0.0
        self._segment_started = True
        #: shows of a new recording's first frame left out: the slots its render stood for before the
        #: death was seen, whose sound went to the dead process (`render`)
        self._skip_first = 0
        self._use_standby = standby
        self._standby: _RenderChild | None = None
        self._standby_due: float | None = None  # when to start a standby (None: not now)
        self._child = _RenderChild(spec, False, self._message)
        #: the first standby is started once the first child has drawn (`prepare`), or at the first
        #: frame without one: started beside it, the two shared the CPU the call waits for (a
        #: recording's ``prepare`` took 2.1-5.0 s with it, at load 6-9), and it is built while the
        #: call connects instead
        self._first_standby = standby

    @property
    def pid(self) -> int | None:
        """The render process's id (a new one after a restart)."""
        return self._child.process.pid

    @property
    def standby_pid(self) -> int | None:
        """The standby's process id (None: there is none now)."""
        return self._standby.process.pid if self._standby is not None else None

    @property
    def standby_ready(self) -> bool:
        """Whether a standby is ready to take over with what is drawn now (the peer's face built)."""
        standby = self._standby
        return (
            standby is not None
            and standby.ready.is_set()
            and standby.given[2] is self._face_sent
            and standby.face_built
        )

    @property
    def pids(self) -> list[int]:
        """Every render process of this sink: the one drawing and its standby."""
        children = [self._child, *([self._standby] if self._standby is not None else [])]
        return [c.process.pid for c in children if c.process.pid is not None]

    def _message(self, child: _RenderChild, kind: str, arg: Any) -> bool:
        """A message of a child that is not a reply: a key, the window closed, a face shown."""
        if kind == "key":
            self.on_key(arg)
        elif kind == "closed":
            self.on_close()
        elif kind == "own_face_failed":
            log.warning("%s; the self-view shows the default head", arg)
        elif kind == "face_ready":
            gen, failure, seconds = arg
            if gen == child.face_gen:
                child.face_built = True
            done = self._face_done.pop(gen, None)  # (a standby's builds are nobody's to wait for)
            if done is not None:
                self._resume_standby()
                done(failure, seconds)
        else:
            return False
        return True

    def _gone(self) -> bool:
        return not self._closed and not self._child.alive

    def _dying(self) -> bool:
        """After a pipe error: is the child dead, or dying (given `DEATH_WAIT` to show it)? One whose
        pipe has closed is, though it may not show it yet: killed beside two busy loops, a render
        process still showed alive (exit code None) 2 s after its pipe closed, and the call ended."""
        self._child.process.join(DEATH_WAIT)
        if self._child.alive and self._child.pipe_closed:
            self._child.process.kill()  # (it can draw no more: make sure it is gone)
            return True
        return not self._child.alive

    def _send(self, op: str, arg: object) -> None:
        """Send to the drawing child. To one that died, nothing is sent and nothing raised: what the
        message set (scale, mark, faces) is kept here, and the drawing thread's restart gives it to
        the next child; a frame asked of it fails in `_wait`, which the restart answers too. A scale
        change just after a kill, under load, ended the call before."""
        try:
            with self._send_lock:
                self._child.conn.send((op, arg))
        except (OSError, ValueError) as exc:
            if not self._dying():
                raise RenderError(f"the render process is gone ({exc})") from None

    def _wait(self, expected: str, timeout: float | None = None) -> Any:
        replies = self._child.replies
        try:
            kind, arg = replies.get(timeout=timeout)
        except queue.Empty:
            raise RenderError(f"the render process did not answer within {timeout:.0f} s") from None
        if kind == "error":
            replies.put((kind, arg))  # every later call fails the same way
            raise RenderError(f"rendering failed: {arg}")
        if kind != expected:
            raise RenderError(f"the render process answered {kind!r}, expected {expected!r}")
        return arg

    # -- the standby ---------------------------------------------------------------------------

    def _standby_work(self) -> None:
        """In the GL thread, between two frames: start a standby when one is due, and give a ready
        one what changed (a face only once no build is waited for: two at once would share the CPU)."""
        if self._standby is None:
            if self._standby_due is not None and time.monotonic() >= self._standby_due:
                self._standby_due = None
                self._standby = _RenderChild(self.spec, True, self._message, STANDBY_NICE)
            return
        standby = self._standby
        if not standby.alive:
            self._standby = None
            standby.stop(0.0)
            if standby.ready.is_set():  # it died idle (killed): another, as after a takeover
                self._standby_due = time.monotonic() + STANDBY_AFTER
            return  # (one that failed to start is not tried again: a restart starts from nothing)
        if standby.ready.is_set():
            self._give(standby)

    def _give(self, standby: _RenderChild) -> None:
        """Send a ready standby the scale, the mark and the peer's face it has not been given."""
        scale, mark, face, own = standby.given
        face_now = face if self._face_done else self._face_sent
        if (scale, mark, own) == (self._scale, self._mark, self._own_face) and face_now is face:
            return  # (a face: the same one)
        try:
            with self._send_lock:
                if scale != self._scale:
                    standby.conn.send(("scale", self._scale))
                if mark != self._mark:
                    standby.conn.send(("mark", self._mark))
                if face_now is not face and face_now is not None:
                    op, arg = face_now
                    built = op != "face_data"  # (a built face is shown from the next frame)
                    if not built:
                        self._face_gen += 1
                        arg = (-self._face_gen, arg)  # a build nobody waits for
                    standby.face_gen, standby.face_built = None if built else -self._face_gen, built
                    standby.conn.send((op, arg))
                if own is not self._own_face and self._own_face is not None:
                    self._face_gen += 1
                    standby.conn.send(("own_face", (self._face_gen, self._own_face)))
        except (OSError, ValueError):
            return  # it died: seen at the next frame
        standby.given = (self._scale, self._mark, face_now, self._own_face)

    # -- a restart -----------------------------------------------------------------------------

    def _restart(self) -> None:
        """Put a new child in place of one that died (in the GL thread, between two frames): the
        standby, or one started from nothing."""
        code = self._child.process.exitcode
        if self.restarts >= MAX_RESTARTS:
            raise RenderError(f"the render process exited (code {code}), {self.restarts} restarts already")
        self.restarts += 1
        died = time.monotonic()
        standby = self._standby
        self._standby = None
        if standby is not None:
            standby.resume()  # (paused for a build: it is the one needed now)
        if standby is not None and not (standby.alive and standby.ready.wait(START_TIMEOUT)):
            standby.stop(0.0)
            standby = None
        how = "starting it again"
        if standby is not None:
            assert standby.ready_at is not None
            how = f"its standby takes over (ready {standby.ready_at - standby.started:.1f} s after its start"
            how += f", {standby.ready_at - died:.2f} s after the death)" if standby.ready_at > died else ")"
        log.warning(
            "the render process exited (code %s); %s (restart %d of %d)",
            code,
            how,
            self.restarts,
            MAX_RESTARTS,
        )
        spec = self.spec
        if self.path is not None:
            path = self.path.with_name(f"{self.path.stem}.{self.restarts}{self.path.suffix}")
            spec = dataclasses.replace(spec, path=str(path))
            self.segments.append((path, None))
        with self._send_lock:
            self._child.conn.close()
            self._first_fid = self._next_id
            self._segment_t0 = died  # the new recording starts here: its sound is held from now
            self._segment_started = False
            self._skip_first = 0
            self._child = standby if standby is not None else _RenderChild(spec, False, self._message)
        if standby is not None:
            self._give(standby)  # what changed since it was last given anything
            self._send("activate", spec)
            self._wait("prepared", START_TIMEOUT)
            given = standby.given[2]
        else:
            self.prepare()
            if self._scale != 1.0:
                self._send("scale", self._scale)
            if self._mark is not None:
                self._send("mark", self._mark)
            if self._own_face is not None:
                self._face_gen += 1
                self._send("own_face", (self._face_gen, self._own_face))
            given = None
        if self._face_sent is not None and (self._face_done or given is not self._face_sent):
            op, arg = self._face_sent
            if op == "face_data":  # the build the participant waits for (if any) is this one now
                self._face_gen += 1
                waiting = list(self._face_done.values())
                self._face_done.clear()
                if waiting:
                    self._face_done[self._face_gen] = waiting[-1]
                arg = (self._face_gen, arg)
            self._send(op, arg)
        self.restarted.append((died, time.monotonic()))
        self.taken_over.append(standby is not None)
        if self._use_standby:
            self._standby_due = time.monotonic() + STANDBY_AFTER
        log.warning(
            "the render process is back (restart %d of %d, %.2f s)",
            self.restarts,
            MAX_RESTARTS,
            self.restarted[-1][1] - died,
        )

    # -- the FrameSink -------------------------------------------------------------------------

    def prepare(self) -> None:
        self._send("prepare", None)
        self._wait("prepared", START_TIMEOUT)
        self._start_first_standby()

    def _start_first_standby(self) -> None:
        if self._first_standby:
            self._first_standby = False
            self._standby = _RenderChild(self.spec, True, self._message)  # (not niced: see `STANDBY_NICE`)

    def render(self, pose: Pose) -> object:
        if self._gone():
            self._restart()
        self._start_first_standby()
        self._standby_work()
        drawn = (dict(pose), self._inset())
        began = time.monotonic()
        fid = self._next_id
        self._next_id += 1
        try:
            self._send("render", (fid, *drawn))
            self._wait("rendered")
        except RenderError:
            if not self._dying():
                raise
            self._restart()  # it died drawing this frame: the new one draws it
            # The playout will show the next frame for every slot since this render began; the new
            # recording's sound starts at the death seen (`_segment_t0`), so its picture does too.
            self._skip_first = int((self._segment_t0 - began) * self.spec.fps)
            fid = self._next_id
            self._next_id += 1
            self._send("render", (fid, *drawn))
            self._wait("rendered")
        return fid

    def _inset(self) -> Pose | None:
        """The self-view's pose for this frame: a new one at most `INSET_RATE` times a second."""
        if self._inset_pose is None:
            return None
        now = time.monotonic()
        at, pose = self._inset_last
        if now - at >= 1.0 / INSET_RATE:
            got = self._inset_pose()
            self._inset_last = (now, None if got is None else dict(got))
        elif pose is not None and self._inset_pose() is None:
            self._inset_last = (now, None)  # hidden: from this frame
        return self._inset_last[1]

    def set_self_view(self, pose: Callable[[], Pose | None], own_face: bytes | None = None) -> None:
        """Draw the self-view from the next frame: the caller's own face (its `.face` bytes, built in
        the render process; None: the default head) small in a corner, in the pose `pose()` gives
        as each frame is drawn (None: hidden)."""
        self._inset_pose = pose
        if own_face is not None:
            self._own_face = bytes(own_face)
            self._face_gen += 1
            self._send("own_face", (self._face_gen, self._own_face))

    def show(self, frame: object) -> None:
        # The check and the sends hold the lock a restart swaps the process under: a frame the dead
        # one drew, checked before a swap and sent after it, reached the new one, which never drew
        # it (a KeyError there ended the call; seen once in four kill-render runs with a standby).
        try:
            with self._send_lock:
                if isinstance(frame, int) and frame < self._first_fid:
                    return  # drawn by a render process that died
                if frame == self._first_fid and self._skip_first > 0:
                    self._skip_first -= 1  # a slot before the death was seen (`render`)
                    return
                conn = self._child.conn
                starts = not self._segment_started
                if starts:
                    # A new recording: the sound heard while its process started, then this frame,
                    # which stands for the slots the restart took (the picture froze meanwhile), as
                    # a slow frame does; so its frames and its audio both start where the old one
                    # stopped.
                    for pcm in self._held_audio:
                        conn.send(("audio", pcm))
                    self._held_audio = []
                conn.send(("show", frame))
                self._segment_started = True
        except (OSError, ValueError) as exc:
            if not self._dying():
                raise RenderError(f"the render process is gone ({exc})") from None
            return  # the drawing thread starts a new one
        if starts:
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
        self._resume_standby()

    def load_face(self, data: bytes, done: Callable[[str | None, float], None]) -> None:
        """Build the peer's face from its `.face` bytes in the render process and show it from the
        frame after; `done(failure, seconds)` is called (from a thread of this sink) once it is shown,
        failure None, or with the one-line reason the default head stays. Replaces a build under way."""
        self._face_gen += 1
        self._face_done.clear()
        self._face_done[self._face_gen] = done
        self._face_sent = ("face_data", bytes(data))
        self._pause_standby()
        self._send("face_data", (self._face_gen, bytes(data)))

    def expect_face(self, fitted: bool) -> None:
        """The peer's hello said whether its fitted face follows (face "fitted"): if so, a standby
        still starting is paused now, the warming that the build waits for then has the CPU too."""
        if fitted:
            self._pause_standby()

    def _pause_standby(self) -> None:
        """Pause a standby that is still starting until the peer's face is built (`PAUSE_AT_MOST`)."""
        standby = self._standby
        if standby is None or standby.ready.is_set() or standby.paused:
            return
        if standby.pause():
            log.debug("the render process's standby waits for the peer's face to be built")
            timer = threading.Timer(PAUSE_AT_MOST, standby.resume)
            timer.daemon = True
            timer.start()

    def _resume_standby(self) -> None:
        standby = self._standby
        if standby is not None:
            standby.resume()

    def audio(self, samples: np.ndarray) -> None:
        pcm = np.ascontiguousarray(samples, dtype=np.int16).tobytes()
        try:
            with self._send_lock:  # (as in `show`: not to a standby before it has taken over)
                if not self._segment_started:
                    self._held_audio.append(pcm)  # a new process is starting: its recording gets it
                    return
                self._child.conn.send(("audio", pcm))
        except (OSError, ValueError) as exc:
            if not self._dying():
                raise RenderError(f"the render process is gone ({exc})") from None

    def close(self) -> None:
        """Flush and close the recording or window, then let the child exit (and the standby).

        A child that died after the last frame (no frame came to start another) has nothing left to
        flush: its recording plays to its last second, and the call ends as it would have."""
        if self._closed:
            return
        self._closed = True
        standby, self._standby = self._standby, None
        try:
            if standby is not None:
                standby.stop(5.0 if standby.ready.is_set() else 0.0)
            try:
                self._send("close", None)
                self._wait("closed_ok", 60.0)
            except RenderError:
                if not self._dying():
                    raise
                log.warning(
                    "the render process had exited (code %s) when the call ended; its recording stops "
                    "at its last whole second",
                    self._child.process.exitcode,
                )
        finally:
            process = self._child.process
            process.join(10.0)
            if process.is_alive():
                process.terminate()
                process.join(2.0)
            self._child.conn.close()
