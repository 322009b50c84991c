"""The render process's standby makes room for the peer's fitted face: paused while it is built.

Real render processes (a recording, drawn headless) and the face fitted to the test photo. The
standby is stopped from when the peer's hello announces a fitted face until that face is built,
then goes on and gets ready; with the default head announced it is never stopped.
"""

from __future__ import annotations

import queue
import time
from pathlib import Path
from typing import Any

from lipsynch.client.call.render_process import ProcessSink, SinkSpec


def _stopped(pid: int) -> bool:
    """Whether the kernel shows the process stopped, once a signal sent to it has been delivered
    (a signal takes effect when the process is next scheduled: on a busy machine, a while)."""
    deadline = time.monotonic() + 10
    while True:
        stat = Path(f"/proc/{pid}/stat").read_text()
        stopped = stat.rsplit(")", 1)[1].split()[0] == "T"
        if time.monotonic() > deadline:
            return stopped
        if stopped:
            return True
        time.sleep(0.01)


def _wait_ready(sink: ProcessSink) -> None:
    deadline = time.monotonic() + 120
    while not sink.standby_ready:  # built, with the peer's face given and built there too
        assert time.monotonic() < deadline, "no standby was ready within 120 s"
        sink.show(sink.render({"jaw": 50.0}))  # (the standby is given what changed between frames)
        time.sleep(0.05)


def test_a_starting_standby_is_paused_while_the_announced_fitted_face_is_built(
    fitted_face: Any, tmp_path: Path
) -> None:
    sink = ProcessSink(SinkSpec("recording", 160, 120, path=str(tmp_path / "r.mp4")))
    answers: queue.Queue[str | None] = queue.Queue()
    try:
        sink.prepare()
        standby = sink._standby
        assert standby is not None and standby.process.pid is not None
        assert not standby.ready.is_set()  # (just started: its imports alone take longer)
        sink.expect_face(True)
        assert standby.paused and _stopped(standby.process.pid)
        sink.load_face(fitted_face.data, lambda failure, seconds: answers.put(failure))
        assert answers.get(timeout=120) is None  # built in the drawing process, the standby stopped
        assert not standby.paused
        _wait_ready(sink)  # (it went on)
        assert sink.standby_pid == standby.process.pid
    finally:
        sink.close()


def test_a_standby_goes_on_when_the_peer_has_the_default_head(tmp_path: Path) -> None:
    sink = ProcessSink(SinkSpec("recording", 160, 120, path=str(tmp_path / "r.mp4")))
    try:
        sink.prepare()
        standby = sink._standby
        assert standby is not None and standby.process.pid is not None
        sink.expect_face(False)
        assert not standby.paused
        _wait_ready(sink)
    finally:
        sink.close()
