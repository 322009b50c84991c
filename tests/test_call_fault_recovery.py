"""A call through the fault proxy recovers: the sound resumes and the face moves with the voice again.

A relay on 127.0.0.1, party A a `lipsynch call` process sending two LibriVox
clips joined (12.4 s), party B in the test recording its view; B's link
through the fault proxy, the fault 3 s into A's speech; one call also kills
and stops the parties' processes for real (`process_faults`). The bounds
are what would be a bug on any machine, however busy: a call that ends at a
stall, no sound after the link came back, a face that stopped following it
or moving, a process not started again, audio played twice. One test kills
render processes alone: each time the standby, built beforehand, takes over
with the peer's face and draws the next frame.
"""

from __future__ import annotations

import os
import queue
import signal
import time
import wave
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lipsynch.client.call import render_process
from lipsynch.client.call.render_process import ProcessSink, SinkSpec
from lipsynch.client.face import FaceRenderer
from lipsynch.client.measurement.fault_call import (
    FaultCall,
    FaultCallOptions,
    fault_figures,
    fault_window,
    run_fault_call,
)
from lipsynch.client.measurement.fault_proxy import Drop, FaultPlan, Stall
from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
from lipsynch.client.measurement.process_faults import ProcessFault
from lipsynch.client.measurement.sync_check import read_mp4, scan_mp4

from .call_bounds import drawn_enough_to_follow
from .conftest import LIBRIVOX

CLIPS = [LIBRIVOX / f"sense_and_sensibility_01_austen_64kb-{n}.wav" for n in ("0870", "0890")]
FAULT_AT = 3.0
#: the mouth's correlation with the sound's envelope below which the face does not follow the voice
#: (a frozen or unrelated mouth scores about 0)
FOLLOWS = 0.2


def joined(out: Path) -> Path:
    frames = []
    for path in CLIPS:
        with wave.open(str(path), "rb") as w:
            assert (w.getnchannels(), w.getsampwidth(), w.getframerate()) == (1, 2, 16000)
            frames.append(w.readframes(w.getnframes()))
    with wave.open(str(out), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(b"".join(frames))
    return out


async def call_with(
    tmp_path: Path, plan: FaultPlan, process_faults: tuple[ProcessFault, ...] = ()
) -> tuple[FaultCall, dict[str, Any]]:
    options = FaultCallOptions(
        joined(tmp_path / "speech.wav"),
        tmp_path / "call",
        plan,
        width=320,
        height=240,
        process_faults=process_faults,
    )
    call = await run_fault_call(options)
    return call, fault_figures(call)


def audio_after(call: FaultCall, back: float) -> float:
    """Seconds of audio B played after the link came back."""
    return sum(0.02 for at, kind, _, _ in call.frames if kind == "audio" and at >= call.origin + back)


SUMMARY = ("longest_gap_ms", "media_lost_ms", "mouth_corr_before", "mouth_corr_after", "face_follows_after_s")


def assert_recovered(call: FaultCall, figures: dict[str, Any]) -> None:
    _, back = fault_window(call)
    summary = {key: figures[key] for key in SUMMARY}
    assert call.ended_by in ("peer left", "peer stream ended")
    # Most of what A said after the link was back is heard (8.4 s of speech left when it is back at 4 s,
    # 9 s played; a loaded machine's reconnect took until 7.5 s, 4.9 s left and 3.5 s played); a sound
    # that never came back plays none of it.
    with wave.open(str(call.options.audio), "rb") as w:
        left = w.getnframes() / w.getframerate() - back
    played = audio_after(call, back)
    assert played > 0.4 * left, (
        f"the sound did not resume after the fault: {played:.1f} of {left:.1f} s {summary}"
    )
    assert figures["played_twice"] == 0 and figures["duplicates_received"] == 0
    # a starved machine's few frames cannot follow a voice
    if not drawn_enough_to_follow(call.report["display_fps"]):
        return
    assert figures["mouth_corr_before"] is not None and figures["mouth_corr_before"] > FOLLOWS, summary
    assert figures["mouth_corr_after"] is not None and figures["mouth_corr_after"] > FOLLOWS, summary
    assert figures["face_follows_after_s"] is not None, (
        f"no window after the fault where it follows: {summary}"
    )


@pytest.mark.slow
async def test_a_stall_of_half_a_second_costs_some_sound_and_the_face_follows_the_voice_again(
    tmp_path: Path,
) -> None:
    call, figures = await call_with(tmp_path, FaultPlan((Stall(FAULT_AT, 0.5),)))
    assert_recovered(call, figures)
    assert figures["reconnects"] == 0 and figures["proxy_drops"] == 0  # a stall is not a drop
    assert figures["longest_gap_ms"] is not None and figures["longest_gap_ms"] < 2500


@pytest.mark.slow
async def test_a_dropped_connection_is_made_again_and_the_face_follows_the_voice_again(
    tmp_path: Path,
) -> None:
    call, figures = await call_with(tmp_path, FaultPlan((Drop(FAULT_AT, refuse_for=1.0),)))  # down for 1 s
    assert figures["proxy_drops"] == 1 and figures["reconnects"] >= 1
    assert call.proxy.refused >= 1 and call.proxy.accepted_after(FAULT_AT + 1.0) is not None
    assert_recovered(call, figures)


def audio_between(call: FaultCall, a: float, b: float) -> float:
    """Seconds of audio B played between `a` and `b` on the plan's clock."""
    return sum(0.02 for at, kind, _, _ in call.frames if kind == "audio" and a <= at - call.origin < b)


@pytest.mark.slow
async def test_a_3_s_stall_and_processes_killed_or_starved_do_not_end_the_call(tmp_path: Path) -> None:
    # One call, B with the default idle_end (1.5 s): B's link stalled for 3 s (a live link silent
    # that long is stalled, not ended), A's analysis and B's render process killed during the
    # stall, then B starved of CPU for 2 s (its call and render processes stopped together)
    stall = Stall(1.5, 3.0)
    faults = (
        ProcessFault("kill-analysis", 1.5),
        ProcessFault("kill-render", 2.0),
        ProcessFault("starve", 6.5, 2.0),
    )
    call, figures = await call_with(tmp_path, FaultPlan((stall,)), faults)  # A's failure would raise here
    log = call.options.process_log
    summary = {
        key: figures.get(key)
        for key in (*SUMMARY, "process_faults", "analysis_back_after_s", "render_back_after_s")
    }
    assert call.ended_by in ("peer left", "peer stream ended")  # once A had sent everything
    heard = max(m for _, kind, _, m in call.frames if kind == "audio")
    assert heard > 12.0, f"the call ended at {heard:.1f} s of A's 12.4 s: {summary}"
    back = stall.at + stall.duration
    assert audio_between(call, back, 6.5) > 0.5, f"the sound did not resume after the stall: {summary}"
    assert figures["proxy_drops"] == 0  # a stall is not a drop
    # The relay's keepalive waits 4 s for a pong: the 3 s stall leaves 1 s to drain what it held back,
    # which this process (relay, proxy and B in one) did not always manage at load 11-16, and the relay
    # closed B once ('keepalive ping timeout'; B's own keepalive no longer gives up on a pong it reads
    # late). Once is the relay doing its job on a starved machine; more is a link that does not settle.
    assert figures["reconnects"] <= 1, summary
    made = {kind: (at, over) for kind, at, over in log.done}
    assert audio_between(call, made["starve"][1], 60.0) > 2.0, f"no sound after the starvation: {summary}"
    assert figures["played_twice"] == 0 and figures["duplicates_received"] == 0
    assert log.analysis_back_after is not None, f"A's analysis was not started again: {summary}"
    killed = call.origin + made["kill-analysis"][0] + log.analysis_back_after
    assert any(t > killed for t, _ in call.latency.fu_heard), f"no FU came after the restart: {summary}"
    assert log.render_back_after is not None and len(log.segments) == 2, log.segments
    assert call.render_taken_over == [True], "the render process's standby did not take over"
    assert log.segments[1][1] is not None, f"the new render process showed no frame: {summary}"
    # the face moves again in the new process's recording (whether in step with the voice is the
    # benchmark's figure: on a machine this busy the restart alone can take most of the call)
    openings, _, _, _ = scan_mp4(log.segments[1][0], mouth_opening_px)
    assert max(openings) - min(openings) >= 3, f"the mouth did not move after the restart: {summary}"


def test_a_killed_render_process_gives_way_to_its_standby_which_draws_the_same_face(
    fitted_face: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two kills: each time the standby (built beforehand, given the peer's face) draws the next frame,
    the same picture as the process it replaces; a new standby follows each takeover."""
    monkeypatch.setattr(render_process, "STANDBY_AFTER", 0.0)  # the next standby at once
    answers: queue.Queue[str | None] = queue.Queue()
    path = tmp_path / "r.mp4"
    sink = ProcessSink(SinkSpec("recording", 320, 240, path=str(path)))
    pose = {"jaw": 100.0}
    try:
        sink.prepare()
        sink.load_face(fitted_face.data, lambda failure, seconds: answers.put(failure))
        assert answers.get(timeout=120) is None
        sink.show(sink.render(pose))
        for _ in range(2):
            deadline = time.monotonic() + 120
            while not sink.standby_ready:  # built, and the peer's face built there too
                assert time.monotonic() < deadline, "no standby was ready within 120 s"
                sink.show(sink.render(pose))  # frames go on meanwhile (a new standby starts from one)
                time.sleep(0.05)
            standby, killed = sink.standby_pid, sink.pid
            assert killed is not None
            os.kill(killed, signal.SIGKILL)
            while sink._child.alive:
                time.sleep(0.01)
            # What other threads send between the death and the next frame goes to nobody, and does
            # not end the call (a scale change here, under load, did): the restart carries it over.
            sink.set_render_scale(1.0)
            sink.set_mark(None)
            sink.audio(np.zeros(320, np.int16))
            sink.show(sink.render(pose))  # drawn by the standby
            assert sink.pid == standby != killed
        sink.audio(np.zeros(1600, np.int16))  # (a recording has its sound)
    finally:
        sink.close()
    assert sink.taken_over == [True, True] and len(sink.segments) == 3
    seen = read_mp4(sink.segments[-1][0])[0][-1].astype(int)  # (the killed ones' files are cut short)
    with FaceRenderer(320, 240) as r:
        default = r.render(pose).astype(int)
    with FaceRenderer(320, 240, model=fitted_face.model(), texture=fitted_face.texture()) as r:
        own = r.render(pose).astype(int)
    assert np.abs(seen - own).mean() + 3 < np.abs(seen - default).mean()  # the peer's face, not the default


def test_a_render_process_that_died_after_the_last_frame_does_not_fail_the_call_s_end(tmp_path: Path) -> None:
    """The call ends before a frame comes to start another child: closing has nothing to flush."""
    sink = ProcessSink(SinkSpec("recording", 160, 120, path=str(tmp_path / "r.mp4")), standby=False)
    sink.prepare()
    sink.show(sink.render({"jaw": 100.0}))
    killed = sink.pid
    assert killed is not None
    os.kill(killed, signal.SIGKILL)
    while sink._child.alive:
        time.sleep(0.01)
    sink.close()  # before: "the render process is gone (Broken pipe)", which ended the call with an error
    assert sink.restarts == 0
