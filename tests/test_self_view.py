"""The self-view: the caller's own face as the peer sees it, drawn small in a corner, and hidden.

A pure check of `SelfView` (the FU stream as sent, read back and posed on
the caller's capture clock), then a real call: a relay on 127.0.0.1, party
B a `lipsynch call` process sending a clip, party A in the test sending a
shorter clip with the self-view on and recording what it shows. In A's
recording the inset must be there, its mouth moving with A's own speech
(the mouth's pixels against A's own clip) and resting once A is silent, and
gone after the key that hides it.
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.call.self_view import SelfView
from lipsynch.common import wire
from lipsynch.common.events import FuEvent
from lipsynch.common.fu_stream import FuStreamEncoder
from lipsynch.common.muscles import JAW_CLOSED

from .call_bounds import drawn_enough_to_follow, drawn_enough_to_time
from .conftest import LIBRIVOX
from .test_call_fault_recovery import joined

A_CLIP = LIBRIVOX / "sense_and_sensibility_01_austen_64kb-0920.wav"  # 6.4 s
#: How long A stays silent after its speech, its inset at rest (on A's capture clock).
SILENCE_S = 2.5


def test_the_self_view_poses_what_was_sent_on_the_callers_capture_clock() -> None:
    view = SelfView(30.0)
    assert view.pose(0.0) == view.scheduler.pose(0.0)  # nothing captured yet: at rest
    encoder = FuStreamEncoder()
    events = [FuEvent("rest", 0.0, None, 0, 0, 0.09), FuEvent("AA", 0.5, None, 1, 0, 0.59)]
    events.append(FuEvent("rest", 1.0, 1.2, 2, 0, 1.09))
    for event in events:  # each sent 90 ms after its start, as the recogniser emits it
        view.sent(
            wire.FuBatch(tuple(encoder.encode([event], final=event.end is not None))),
            10.0 + event.start + 0.09,
        )
    view.captured(0.7, 10.7)  # the block ending at 0.7 s of media time was captured at 10.7 s
    delay = view.scheduler.playout_delay
    assert 0.05 < delay < 0.2
    shown = view.media_time(10.7)
    assert shown is not None and abs(shown - (0.7 - delay)) < 1e-9  # captured, less the look-ahead
    open_pose = view.pose(10.7)
    assert open_pose is not None and open_pose["jaw"] > JAW_CLOSED + 3  # the AA from 0.5 s
    assert view.media_time(10.75) == pytest.approx(0.75 - delay)  # runs on between captures
    assert view.media_time(30.0) == pytest.approx(0.7)  # no capture: runs on to it, as a peer's, and holds
    # the source stopped: past the newest block the clock holds, and the mouth eases to rest as a
    # peer's receiver shows a stream with nothing left to play (`StallRest`)
    assert view.pose(11.0)["jaw"] > JAW_CLOSED + 1  # type: ignore[index]  # within the grace: as it was
    assert view.pose(11.6)["jaw"] == JAW_CLOSED  # type: ignore[index]
    assert not view.toggle() and view.pose(10.7) is None  # hidden: nothing drawn
    assert view.toggle() and view.pose(10.7) is not None


async def _speaker(url: str, token: str, clip: Path) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "lipsynch.client.cli", "call", "--server", url, "--room", "sv",
        f"--token={token}", "--party", "B", "--audio", str(clip), "--headless",
        stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip


@pytest.mark.slow
async def test_the_callers_own_face_is_drawn_in_a_corner_moving_with_its_speech_and_hides(
    tmp_path: Path,
) -> None:
    from lipsynch.client.analysis.process import start_analysis
    from lipsynch.client.audio.files import read_audio_file
    from lipsynch.client.audio.sources import FileAudioSource
    from lipsynch.client.call.participant import Participant, ParticipantOptions
    from lipsynch.client.call.render_process import ProcessSink, SinkSpec
    from lipsynch.client.face.inset import inset_rect
    from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
    from lipsynch.client.measurement.sync_check import audio_envelope, best_lag, scan_mp4
    from lipsynch.client.video.png import write_png
    from lipsynch.server.config import ServerConfig
    from lipsynch.server.relay import RelayServer

    mp4 = tmp_path / "a.mp4"
    async with RelayServer(ServerConfig(port=0)) as server:
        token = server.token_for("sv")
        a = Participant(
            ParticipantOptions(server.url, "sv", token, party="A", self_view=True, auto_expressions=False),
            source=FileAudioSource(A_CLIP, realtime=True),
            analysis=start_analysis,
            sink=ProcessSink(SinkSpec("recording", 640, 480, 30.0, path=str(mp4)), standby=False),
        )
        assert a.self_view is not None
        first: list[tuple[float, float]] = []  # (media end, pacing time) of A's first captured block
        captured = a.self_view.captured

        def capture(media_end: float, at: float) -> None:
            if not first:
                first.append((media_end, at))
            captured(media_end, at)

        a.self_view.captured = capture  # type: ignore[method-assign]  # records, then does the same
        sent: list[tuple[wire.Message, float]] = []  # what A sent, when: the inset's script
        send = a.self_view.sent

        def keep(message: wire.Message, at: float) -> None:
            sent.append((message, at))
            send(message, at)

        a.self_view.sent = keep  # type: ignore[method-assign]
        speaker = await _speaker(server.url, token, joined(tmp_path / "b.wav"))
        calling = asyncio.create_task(a.run())
        said = len(read_audio_file(A_CLIP)) / 16000
        while a.result.media_seconds_sent < said - 0.05 and not calling.done():
            await asyncio.sleep(0.05)
        # A silent for a while, its inset at rest: until A's capture clock is 2.5 s past its speech (the
        # sending may lag the capture on a loaded machine, which left 4 silent frames after a fixed wait;
        # with 1.2 s, a suite's loaded run still drew speech's 3-4 px in all 18 frames of the silence)
        silent_until = first[0][1] + said + SILENCE_S - first[0][0] if first else a.now() + SILENCE_S
        while a.now() < silent_until and not calling.done():
            await asyncio.sleep(0.05)
        hidden_at = a.now()
        a.press_key("self-view")
        drawn = a.receiver.stats.frames_shown
        while a.receiver.stats.frames_shown < drawn + 15 and not calling.done():
            await asyncio.sleep(0.05)  # frames drawn after the key (a busy machine draws few)
        await asyncio.wait_for(calling, 60)
        _, err = await asyncio.wait_for(speaker.communicate(), 30)
    assert speaker.returncode == 0, err.decode()
    assert a.playout is not None and a.playout.t0 is not None and first

    x, y, w, h = inset_rect(640, 480)
    kept: dict[int, np.ndarray] = {}  # every 15th frame, for a look at them
    count = [0]

    def measure(frame: np.ndarray) -> tuple[float, float]:
        """(the inset's border brightness above it, the inset's mouth opening in pixels)."""
        if count[0] % 15 == 0:
            kept[count[0]] = frame
        count[0] += 1
        border = float(frame[y - 2 : y, x + 10 : x + w - 10].mean())
        return border, float(mouth_opening_px(frame[y : y + h, x : x + w]))

    measures, fps, _, _ = scan_mp4(mp4, measure)
    border = np.array([m[0] for m in measures])
    opening = np.array([m[1] for m in measures])
    t0 = a.playout.t0
    times = t0 + np.arange(len(measures)) / fps  # each frame's pacing time
    # A's media time each frame showed: captured then (the first block ends at `first` then), less
    # the look-ahead (about 0.1 s; the best lag below takes what it was)
    media = first[0][0] + times - first[0][1]
    # shown: before the key, less a frame or three (a frame is drawn at or after its slot, so one whose
    # slot came just before the key may be drawn after it, hidden: border 110 in the last such frame)
    shown = times < hidden_at - 0.1
    speaking = shown & (media > 0.3) & (media < said)
    silent = shown & (media > said + 0.5)
    after = times > hidden_at + 0.2
    summary = f"{speaking.sum()} frames speaking, {silent.sum()} silent, {after.sum()} after hiding"
    assert speaking.sum() > 45 and silent.sum() > 10 and after.sum() > 15, summary
    assert border[shown].min() > 170, "the inset's border is missing while it is shown"
    gone = border[after] < 150
    # hidden from the first frame drawn after the key (the frames before may stand for later slots)
    assert gone.sum() >= 5 and gone[int(np.argmax(gone)) :].all(), f"the inset is not hidden: {border[after]}"
    span = opening[speaking].max() - opening[speaking].min()
    drawn_fps = a.playout.display_fps
    summary += f", {drawn_fps:.1f} frames drawn a second"
    # A mouth that moves opens 4 px or more at its peaks; a starved render process's few frames (2 a
    # second beside two busy loops) may miss them (3 px), but not every movement.
    follows = drawn_enough_to_follow(drawn_fps)
    assert span >= (4 if follows else 1), (
        f"the inset's mouth hardly moves while A speaks ({span} px): {summary}"
    )
    # At rest once A is silent, and staying so. A loaded machine's render process falls behind and its
    # last frames of speech stand for the first slots of the silence (17 frames at 3 px, then rest, beside
    # two busy loops), so the silence's start may still move; a mouth held open never rests.
    quiet = opening[silent] <= 2
    rests = int(np.argmax(quiet)) if quiet.any() else len(quiet)
    assert quiet[-5:].all() and quiet[rests:].all(), (
        f"the inset's mouth is not at rest in silence: {opening[silent]}"
    )
    # What the inset should show: A's FUs as sent, scheduled afresh, the jaw at each frame's media
    # time. (Against the clip's loudness the inset's mouth correlated only 0.12-0.27: a small face,
    # posed 12 times a second, against an envelope that is a loose guide to the jaw.)
    script = SelfView(fps)
    for message, at in sent:
        script.sent(message, at)
    jaw = np.array([script.scheduler.pose(float(m))["jaw"] for m in media[speaking]])
    lag, corr = best_lag(opening[speaking], jaw, fps, 0.6)
    samples = read_audio_file(A_CLIP)
    envelope = audio_envelope(samples, 16000, fps, int(said * fps))
    index = np.clip(np.round(media * fps).astype(int), 0, len(envelope) - 1)
    _, loud = best_lag(opening[speaking], envelope[index[speaking]], fps, 0.4)
    print(
        f"self-view: {summary}; mouth span {span} px, correlation {corr:.2f} with the jaw sent at lag "
        f"{lag:.2f} s ({loud:.2f} with the clip's loudness)"
    )
    # (0.61-0.82 on a quiet machine; 0.47-0.66 beside two busy loops, and 0.36-0.40 in a suite with a
    # browser test beside it, where the render process falls behind and a drawn frame stands for several
    # slots; a mouth that did not follow would be near 0: held to 0.3 where three frames a syllable were
    # drawn, as the loopback calls' are, and to 0.1 at 10-15 frames a second, where loopback calls
    # measured 0.20-0.26 and a suite's self-view 0.26 at 12 frames a second). Too few frames drawn to
    # follow a voice say nothing either way (call_bounds.py).
    timed = drawn_enough_to_time(drawn_fps)
    if follows:
        assert corr > (0.3 if timed else 0.1), (
            f"the inset's mouth does not follow the FUs A sent (correlation {corr:.2f}): {summary}"
        )
    if timed:  # the lag read from the peak needs three frames a syllable
        # `media` is what was captured, so the inset lags it by the look-ahead and the drawing (measured
        # 0.24-0.27 s); never ahead of it, and not so far behind that the caller would see an echo (at
        # 13.9 frames a second in a busy suite the peak came out at 0.50 s)
        assert -0.05 <= lag <= 0.4, f"the inset's mouth is {lag:.2f} s behind the FUs A sent"
    for i, frame in kept.items():  # for a look at them
        write_png(tmp_path / f"frame-{i:03d}.png", frame)
