"""Where a render process's start goes: a child started from nothing, step by step, and `ProcessSink`'s.

    .venv/bin/python scripts/bench_render_start.py [--runs 3] [--json out.json]

Each run starts one child (spawned, as `ProcessSink` starts its own) that does what a recording
party's render process does before its first frame, timing each step: the interpreter's start and
the imports, the EGL context, the default head's mesh, its muscle fields, the texture atlas, the GL
objects (shader compile, buffers, texture upload), the first frame drawn and read back, the
encoder opened, and what a peer's face is built from (`warm_face_builds`: what the render process
warms after its first frame). Then a real `ProcessSink` for a recording: its ``prepare`` (what a
call waits for before it connects: the first child's first frame) and when its standby was ready,
from the sink's start; then the same with a peer's fitted face (the test photo's) announced and sent
`FACE_AFTER` s after that first frame: how long from then until it was built and shown, the standby
still starting meanwhile (it is paused for the build: `render_process.PAUSE_AT_MOST`). Prints a
table, seconds per run; the default head's cache (`derived_cache`) is used as a call uses it, so
the first run after a change to the face's code builds it.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import queue
import sys
import tempfile
import time
from multiprocessing.connection import Connection
from pathlib import Path

PHOTO = Path(__file__).resolve().parent.parent / "tests" / "data" / "photos" / "astronaut.jpg"
STEPS = (
    ("spawn", "process spawn (interpreter, to the child's first line)"),
    ("imports", "imports (numpy, moderngl, renderer, sinks)"),
    ("context", "EGL/moderngl context"),
    ("mesh", "default head: mesh"),
    ("fields", "default head: muscle fields, FaceModel"),
    ("atlas", "default head: texture atlas"),
    ("scene", "GL objects (shader compile, buffers, texture)"),
    ("draw", "first frame drawn and read"),
    ("encoder", "encoder open (PyAV, MP4)"),
    ("warm", "peer face builds warmed"),
    ("total", "child total, spawn to the end"),
)


def _child(conn: Connection, started: float, out: str) -> None:
    marks = {"spawn": time.monotonic() - started}
    at = time.monotonic()

    def mark(name: str) -> None:
        nonlocal at
        now = time.monotonic()
        marks[name] = now - at
        at = now

    os.environ.setdefault("LP_NUM_THREADS", "1")
    import numpy  # noqa: F401

    from lipsynch.client.call import sinks  # noqa: F401 - what the render process imports first
    from lipsynch.client.face import model as face_model
    from lipsynch.client.face.camera import Camera
    from lipsynch.client.face.renderer import create_headless_context
    from lipsynch.client.face.scene import FaceScene
    from lipsynch.client.face.texture import face_texture

    mark("imports")
    ctx = create_headless_context()
    fbo = ctx.simple_framebuffer((640, 480), components=3)
    mark("context")
    face_model._default()
    mark("mesh")
    model = face_model.FaceModel()
    mark("fields")
    texture = face_texture()
    mark("atlas")
    scene = FaceScene(ctx, model, texture)
    mark("scene")
    positions = model.deform({})
    scene.draw(fbo, positions, model.normals(positions), Camera())
    fbo.read(components=3)
    mark("draw")
    from lipsynch.client.video import Mp4Writer

    writer = Mp4Writer(Path(out), fps=30.0, width=640, height=480, audio_rate=16000)
    mark("encoder")
    from lipsynch.client.call.face_transfer import warm_face_builds

    warm_face_builds()
    mark("warm")
    marks["total"] = time.monotonic() - started
    writer.close()
    conn.send(marks)


def child_run(folder: Path) -> dict[str, float]:
    ctx = multiprocessing.get_context("spawn")
    ours, theirs = ctx.Pipe()
    started = time.monotonic()
    process = ctx.Process(target=_child, args=(theirs, started, str(folder / "child.mp4")))
    process.start()
    theirs.close()
    marks: dict[str, float] = ours.recv()
    process.join(30.0)
    return marks


#: In the fitted run, the peer's hello and its face come this long after the first frame (a caller
#: joining as the call connects: in a loopback with --photo, 1-3 s, the standby still starting).
FACE_AFTER = 0.5


def sink_run(folder: Path, face: bytes | None = None) -> dict[str, float]:
    """A `ProcessSink`'s start; with `face`, a fitted face announced and sent `FACE_AFTER` seconds
    after its first frame, and how long its build took to be shown."""
    from lipsynch.client.call.render_process import ProcessSink, SinkSpec

    began = time.monotonic()
    sink = ProcessSink(SinkSpec("recording", path=str(folder / "sink.mp4")))
    try:
        sink.prepare()
        prepared = time.monotonic() - began
        figures = {"prepare": prepared}
        if face is not None:
            built: queue.Queue[str | None] = queue.Queue()
            time.sleep(FACE_AFTER)
            expect = getattr(sink, "expect_face", None)  # (an older render process has none)
            if expect is not None:
                expect(True)
            sent = time.monotonic()
            sink.load_face(face, lambda failure, seconds: built.put(failure))
            if built.get(timeout=120) is not None:
                raise SystemExit("bench_render_start: the fitted face was not built")
            figures["face"] = time.monotonic() - sent
        standby = sink._standby  # noqa: SLF001 - measured from outside: when it said it was ready
        ready = None
        if standby is not None and standby.ready.wait(60.0) and standby.ready_at is not None:
            ready = standby.ready_at - began
        figures["standby"] = float("nan") if ready is None else ready
        return figures
    finally:
        sink.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    runs: list[dict[str, float]] = []
    from lipsynch.client.face.photo import face_from_photo

    face = face_from_photo(PHOTO).data
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.runs):
            run = child_run(Path(tmp))
            run.update(sink_run(Path(tmp)))
            run.update({f"fitted_{k}": v for k, v in sink_run(Path(tmp), face).items()})
            runs.append(run)
    rows = [
        *STEPS,
        ("prepare", "ProcessSink.prepare (a recording)"),
        ("standby", "its standby ready"),
        ("fitted_prepare", "with a fitted face: ProcessSink.prepare"),
        ("fitted_face", f"  the face built and shown (sent {FACE_AFTER:g} s later)"),
        ("fitted_standby", "  its standby ready"),
    ]
    print(f"render process start, seconds (load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    print(f"{'step':<52}" + "".join(f"{'run ' + str(i + 1):>9}" for i in range(len(runs))))
    for key, label in rows:
        print(f"{label:<52}" + "".join(f"{run.get(key, float('nan')):>9.3f}" for run in runs))
    if args.json:
        Path(args.json).write_text(json.dumps({"load": load, "runs": runs}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
