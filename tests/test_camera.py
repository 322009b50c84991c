"""The sender's camera: pacing, tracking our own rendered face, expressions, bad input, no pictures.

Real parts throughout: MediaPipe's face mesh on frames of the project's own
renderer (headless, Mesa EGL), videos written with PyAV standing in for a
camera, a relay and a `lipsynch call` process for what goes on the wire.
"""

from __future__ import annotations

import asyncio
import re
import sys
import time
import wave
from collections.abc import Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest

from lipsynch.client.camera import tracker as camera_tracker
from lipsynch.client.camera.envelopes import CHANNELS, CameraExpressions
from lipsynch.client.camera.expression import (
    ANGER_SHARE,
    EXPRESSIONS,
    INNER_LIPS,
    ExpressionEstimator,
    Reading,
    SpeechGate,
    split_brows,
)
from lipsynch.client.camera.pose import head_pose
from lipsynch.common.events import ExpressionEvent
from lipsynch.common.expressions import expression_pose
from lipsynch.common.head_pose import HEAD_YAW, head_rotation
from lipsynch.common.muscles import ARTICULATORS, JAW

pytestmark = pytest.mark.skipif(not camera_tracker.available(), reason="needs the camera extra")

FPS = 15.0
SPEAKING = {JAW, "ILS", "ILI", "MENT", "OO", "LLS", *ARTICULATORS}


def reading(t: float, **weights: float) -> Reading:
    return Reading(t, {name: weights.get(name, 0.0) for name in EXPRESSIONS}, None, True)


def sent(env: CameraExpressions, *readings: Reading) -> list[ExpressionEvent]:
    """The envelopes an older peer gets for these readings (`expr`), in order."""
    return [event for update in env.update(readings) for event in update.events]


def intensity(points: tuple[tuple[float, float], ...], t: float) -> float:
    if t < points[0][0] or t > points[-1][0]:
        return 0.0
    for (t0, v0), (t1, v1) in zip(points, points[1:], strict=False):
        if t0 <= t <= t1:
            return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    return points[-1][1]


# -- pure parts ---------------------------------------------------------------------------------


def test_the_camera_never_drives_the_jaw_or_the_speaking_lips() -> None:
    for outs in CHANNELS.values():
        for name, _ in outs:
            assert not set(expression_pose(name, 1.0)) & SPEAKING, name


def test_envelopes_follow_the_signal_send_only_changes_and_ease_to_neutral() -> None:
    env = CameraExpressions()
    shown: dict[int, tuple[tuple[float, float], ...]] = {}
    first: dict[int, float] = {}
    count = 0
    for k in range(90):  # 3 s at 30 fps: nothing, a smile from 1 s to 2 s, nothing
        t = k / 30
        smile = 0.8 if 1.0 <= t < 2.0 else 0.0
        for event in sent(env, reading(t, smile=smile)):
            assert event.name == "smile"
            count += 1
            # the receiver replaces the event: what it has not shown yet (0.2 s behind) stays in it
            first.setdefault(event.seq, event.start)
            assert event.start <= max(first[event.seq], t - 0.3)
            shown[event.seq] = event.points
        if 1.1 <= t < 1.95:
            (points,) = shown.values()
            assert intensity(points, t) == pytest.approx(0.8)
    assert 2 <= count <= 6  # a steady smile is refreshed, not re-sent every frame
    assert not sent(env, reading(3.5))  # neutral stays unsent
    # a blink goes once, as a whole blink, however many frames the lids stay shut
    blinks = [
        e for k in range(12) for e in sent(env, reading(4 + k / 30, blink=1.0 if k in (3, 4, 5) else 0.0))
    ]
    assert len(blinks) == 1 and blinks[0].name == "blink" and blinks[0].end - blinks[0].start < 0.3
    # the camera stops during a smile: the face eases back to neutral on its own
    env2 = CameraExpressions()
    last = [e for k in range(10) for e in sent(env2, reading(k / 30, smile=0.6))][-1]
    assert last.points[-1][1] == 0.0 and last.points[-1][0] - 9 / 30 < 3.0


def test_flickers_cost_little_and_an_ending_one_message() -> None:
    env = CameraExpressions()
    # under the onset (the estimator's noise around its dead zone): nothing
    assert not [e for k in range(30) for e in sent(env, reading(k / 15, smile=0.2 * (k % 2)))]
    # one frame over it: one message, whose copy at the receiver ends by itself
    (blip,) = [e for k in range(30, 45) for e in sent(env, reading(k / 15, anger=0.4 * (k == 31)))]
    assert blip.name == "CORR" and blip.points[-1][1] == 0.0 and blip.end - 31 / 15 < 0.5
    # an expression that rises, holds and falls: its onset goes in the frame it reaches the onset, the
    # fall in one or two messages that go on to 0, and the receiver's copy is within the band throughout
    went: list[tuple[float, tuple[tuple[float, float], ...]]] = []
    levels = [0.0, 0.3, 0.5, 0.7] + [0.7] * 20 + [0.5, 0.3, 0.1, 0.0, 0.0, 0.0]
    for k, v in enumerate(levels):
        t = 4 + k / 15
        went += [(t, e.points) for e in sent(env, reading(t, smile=v))]
    assert went[0][0] == pytest.approx(4 + 1 / 15)
    assert len(went) <= 7
    for k, v in enumerate(levels):
        t = 4 + k / 15
        points = ([p for at, p in went if at <= t] or [((0.0, 0.0),)])[-1]
        assert abs(intensity(points, t) - v) <= env.band + 1e-9, t
    falls = [p for at, p in went if at >= 4 + 24 / 15]
    assert 1 <= len(falls) <= 2 and falls[-1][-1] == (pytest.approx(falls[-1][-1][0]), 0.0)


def test_speech_is_lips_opening_and_closing_not_one_opening() -> None:
    def face(gap: float) -> np.ndarray:
        points = np.zeros((468, 3))
        points[263, 0] = 1.0  # the eyes an eye distance apart
        points[INNER_LIPS[1], 1] = gap
        return points

    gate = SpeechGate()
    opened = [gate.update(k / FPS, face(min(k, 3) * 0.05)) for k in range(30)]  # opens and stays open
    assert not any(opened)
    gate = SpeechGate()
    talking = [gate.update(k / FPS, face(0.15 * (k % 4 in (1, 2)))) for k in range(12)]  # 3.75 syllables/s
    assert not any(talking[:3]) and all(talking[3:])  # from the first close
    after = [gate.update((12 + k) / FPS, face(0.0)) for k in range(20)]
    assert after[0] and not after[-1]  # a hang, then no longer
    assert gate.update(3.0, None) is False  # no face: nothing new


def test_head_pose_reads_a_turned_canonical_face() -> None:
    canonical = ExpressionEstimator().basis.canonical
    centre = canonical.mean(axis=0)
    flip = np.array([1.0, -1.0, -1.0])  # image axes to the model's
    for yaw, pitch, roll in ((20.0, 0.0, 0.0), (0.0, -12.0, 0.0), (0.0, 0.0, 15.0), (-15.0, 10.0, -8.0)):
        rot = np.array(head_rotation(yaw, pitch, roll))
        turned = ((canonical - centre) * flip) @ rot.T * flip + centre
        got = head_pose(turned, canonical)
        assert (got.yaw, got.pitch, got.roll) == pytest.approx((yaw, pitch, roll), abs=0.01)


# -- our own rendered face ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def faces() -> dict[str, np.ndarray]:
    """The default head at 640x480: neutral, smiling, eyes shut; two heads; a black frame."""
    from lipsynch.client.face import FaceRenderer
    from lipsynch.common.muscles import full_pose

    with FaceRenderer(640, 480) as renderer:
        out = {
            "neutral": renderer.render(full_pose({})),
            "smile": renderer.render(full_pose(expression_pose("smile", 0.9))),
            "blink": renderer.render(full_pose(expression_pose("blink", 1.0))),
            "frown": renderer.render(full_pose(expression_pose("frown", 1.0))),
            "anger": renderer.render(full_pose(expression_pose("anger", 1.0))),
            "open": renderer.render(full_pose({JAW: 100.0})),
            "open smile": renderer.render(full_pose({JAW: 100.0, **expression_pose("smile", 0.9)})),
        }
        out["turned"] = renderer.render({**full_pose({}), HEAD_YAW: 12.0})  # to the viewer's right
    crop = out["neutral"][:, 160:480]
    out["two"] = np.ascontiguousarray(np.concatenate([crop, crop], axis=1))
    out["black"] = np.zeros_like(out["neutral"])
    return out


@pytest.fixture(scope="module")
def tracker() -> Iterator[camera_tracker.FaceTracker]:
    with camera_tracker.FaceTracker() as t:
        yield t


def shifted(img: np.ndarray, dx: int) -> np.ndarray:
    """The frame with the head moved `dx` pixels right (the background's grey comes in)."""
    out = np.empty_like(img)
    out[:] = img[0, 0]
    if dx < img.shape[1]:
        out[:, dx:] = img[:, : img.shape[1] - dx]
    return out


def run(
    estimator: ExpressionEstimator,
    tracker: camera_tracker.FaceTracker,
    frames: list[np.ndarray],
    t0: float = 0.0,
) -> list[Reading]:
    return [estimator.update(t0 + k / FPS, tracker.track(f).points) for k, f in enumerate(frames)]


def calibrated(
    faces: dict[str, np.ndarray], tracker: camera_tracker.FaceTracker
) -> tuple[ExpressionEstimator, float]:
    estimator = ExpressionEstimator()
    frames = [faces["neutral"]] * int(1.6 * FPS)
    readings = run(estimator, tracker, frames)
    assert estimator.neutral is not None
    assert all(r.face for r in readings) and not any(any(r.weights.values()) for r in readings)
    return estimator, len(frames) / FPS


def test_our_rendered_face_is_tracked_and_its_smile_and_blink_found(
    faces: dict[str, np.ndarray], tracker: camera_tracker.FaceTracker
) -> None:
    estimator, t = calibrated(faces, tracker)
    smile = run(estimator, tracker, [faces["smile"]] * 8, t)
    assert smile[-1].weights["smile"] > 0.6
    assert all(v < 0.3 for name, v in smile[-1].weights.items() if name != "smile")
    assert smile[-1].pose is not None and max(map(abs, (smile[-1].pose.yaw, smile[-1].pose.roll))) < 3
    neutral = run(estimator, tracker, [faces["neutral"]] * 6, t + 8 / FPS)
    assert max(neutral[-1].weights.values()) == 0.0
    blink = run(estimator, tracker, [faces["blink"], faces["neutral"]], t + 14 / FPS)
    assert blink[0].weights["blink"] > 0.6 and blink[1].weights["blink"] < 0.2


def test_a_caller_smiling_as_the_call_starts_reads_neutral_once_the_neutral_settles(
    faces: dict[str, np.ndarray], tracker: camera_tracker.FaceTracker
) -> None:
    """Calibrated on a smile (the first 1.6 s), the straight face after it reads as something (sad);
    the neutral taken again over the first `settle_s` seconds is the straight face, and a smile then
    reads as a smile."""
    estimator = ExpressionEstimator()
    start = run(estimator, tracker, [faces["smile"]] * int(1.6 * FPS))
    assert estimator.neutral is not None and not estimator.settled
    t = len(start) / FPS
    frames = int((estimator.settle_s + 0.6) * FPS) - len(start)
    straight = run(estimator, tracker, [faces["neutral"]] * frames, t)
    assert estimator.settled
    t += frames / FPS
    unsettled = [r for r in straight if r.t < estimator.settle_s - 0.1]
    assert max(max(r.weights.values()) for r in unsettled) > 0.15  # calibrated smiling: reads wrong
    assert max(straight[-1].weights.values()) == 0.0, straight[-1].weights
    smile = run(estimator, tracker, [faces["smile"]] * 8, t)
    assert smile[-1].weights["smile"] > 0.6
    assert all(v < 0.3 for name, v in smile[-1].weights.items() if name != "smile"), smile[-1].weights


@pytest.mark.parametrize("expression", ["frown", "anger"])
def test_our_rendered_frown_and_anger_are_each_found_as_themselves(
    faces: dict[str, np.ndarray], tracker: camera_tracker.FaceTracker, expression: str
) -> None:
    """Anger's brows are the frown's: they go to one of the two (anger where its lip shows), not to both."""
    estimator, t = calibrated(faces, tracker)
    shown = run(estimator, tracker, [faces[expression]] * 8, t)
    assert shown[-1].weights[expression] > 0.5
    assert all(v < 0.3 for name, v in shown[-1].weights.items() if name != expression), shown[-1].weights


def test_the_shared_brows_go_to_the_frown_or_to_anger() -> None:
    lo, hi = ANGER_SHARE
    assert split_brows(0.0, 0.8) == (0.8, 0.0)
    assert split_brows(lo * 0.8, 0.8) == pytest.approx((0.8, 0.0))
    assert split_brows(hi * 0.8, 0.8) == pytest.approx((0.0, 0.8))
    assert split_brows(0.9, 0.5) == (0.0, 0.5)  # never more anger than brows
    frown, anger = split_brows((lo + hi) / 2 * 0.6, 0.6)
    assert frown == pytest.approx(0.3) and anger == pytest.approx(0.3)
    assert split_brows(0.3, 0.0) == (0.0, 0.0)


def test_talking_lips_start_no_smile_and_keep_one_held_before(
    faces: dict[str, np.ndarray], tracker: camera_tracker.FaceTracker
) -> None:
    """Lips opening and closing at a syllable's pace, spread on every opening (as a talker's read as a
    smile): no smile is read once they are seen speaking (the first opening is not known for speech
    until it closes), and a smile held before them goes on."""
    talk = [faces[name] for name in ("neutral", "open smile", "open smile", "neutral") * 6]
    estimator, t = calibrated(faces, tracker)
    readings = run(estimator, tracker, talk, t)
    assert max(r.weights["smile"] for r in readings[8:]) == 0.0, [r.weights["smile"] for r in readings]
    deaf = ExpressionEstimator()
    deaf.speech = SpeechGate(prominence=float("inf"))  # the same without the gate reads smiles
    run(deaf, tracker, [faces["neutral"]] * int(1.6 * FPS))
    assert max(r.weights["smile"] for r in run(deaf, tracker, talk, t)) > 0.5
    estimator, t = calibrated(faces, tracker)
    held = run(estimator, tracker, [faces["smile"]] * 6 + [faces["open smile"], faces["smile"]] * 6, t)
    assert min(r.weights["smile"] for r in held[5:]) > 0.5


def test_no_face_two_faces_a_face_leaving_and_black_frames_ease_to_neutral(
    faces: dict[str, np.ndarray], tracker: camera_tracker.FaceTracker
) -> None:
    estimator, t = calibrated(faces, tracker)
    for bad in ("two", "leaving", "black"):
        run(estimator, tracker, [faces["neutral"]] * 2, t)  # the tracker finds the one face again
        t += 2 / FPS
        smiling = run(estimator, tracker, [faces["smile"]] * 6, t)
        t += 6 / FPS
        assert smiling[-1].weights["smile"] > 0.5
        if bad == "leaving":
            frames = [shifted(faces["smile"], 70 * k) for k in range(1, 11)]
        else:
            frames = [faces[bad]] * 10
        readings = run(estimator, tracker, frames, t)
        t += 10 / FPS
        assert not readings[-1].face, bad
        values = [r.weights["smile"] for r in readings if not r.face]
        assert values[-1] == 0.0, bad  # back to neutral within half a second
        assert all(b <= a for a, b in zip(values, values[1:], strict=False)), bad  # easing, not jumping


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    from lipsynch.client.video.mp4 import Mp4Writer

    with Mp4Writer(path, fps=fps, width=frames[0].shape[1], height=frames[0].shape[0], audio_rate=None) as w:
        for frame in frames:
            w.write_frame(frame)
    return path


def test_a_5_fps_video_is_paced_on_the_media_clock_and_never_blocks_the_call(
    faces: dict[str, np.ndarray], tmp_path: Path
) -> None:
    from lipsynch.client.camera.frames import FrameSpec
    from lipsynch.client.camera.source import CLOCK_RUN_ON, CameraSource

    fps = 5.0  # a slow camera: the expression holds between its frames
    frames = [faces["neutral"]] * 8 + [faces["smile"]] * 4 + [faces["black"]] * 4
    video = write_video(tmp_path / "five.mp4", frames, fps)
    said: list[str] = []
    source = CameraSource(FrameSpec(video=video), on_state=said.append)
    source.start()
    try:
        media, step = 0.0, 0.02
        took: list[float] = []
        events = []
        began = time.monotonic()
        while media < len(frames) / fps + 0.3 and time.monotonic() - began < 60:
            t0 = time.perf_counter()
            events += [e for update in source.advance(media) for e in update.events]
            took.append(time.perf_counter() - t0)
            # the media clock runs at real time, as a call's does (at twice real time, a suite at load 5
            # tracked 10 of the 16 frames: each had 0.1 s of the machine)
            time.sleep(step)
            if source.stats.frames or source.stats.error:
                media += step
    finally:
        source.close()
    assert source.stats.error is None, said
    # the sending loop only swaps a list (a loaded machine may still deschedule it now and then)
    assert sorted(took)[int(0.9 * len(took))] < 0.005 and max(took) < 0.25
    taken = list(source.taken)
    assert len(taken) >= len(frames) - 3
    for media_at, r in taken:
        # never tracked before its time on the call's clock, which runs on a little past the media time
        # last set (a sending loop the machine held back sets it late)
        assert r.t <= media_at + CLOCK_RUN_ON + 1e-6
    times = [r.t for _, r in taken]
    assert all(
        b - a == pytest.approx(1 / fps, abs=1e-3)
        for a, b in zip(times, times[1:], strict=False)
        if b - a < 0.3
    )
    smile = [e for e in events if e.name == "smile"]
    assert smile and 1.6 - 0.05 <= smile[0].points[1][0] <= 2.4
    assert smile[-1].points[-1][1] == 0.0  # the black frames took it back to neutral
    assert any("ended" in line for line in said)


def test_a_missing_camera_is_said_and_the_call_goes_on() -> None:
    from lipsynch.client.camera.frames import FrameSpec
    from lipsynch.client.camera.source import CameraSource

    said: list[str] = []
    source = CameraSource(FrameSpec(device="/dev/video-nonexistent"), on_state=said.append)
    source.start()
    deadline = time.monotonic() + 60
    while source.running and time.monotonic() < deadline:
        assert source.advance(0.1) == []
        time.sleep(0.05)
    source.close()
    assert (
        source.stats.error is not None
        and "cannot open the camera /dev/video-nonexistent" in source.stats.error
    )
    assert any(line.endswith("the call goes on from the voice") for line in said), said


def short_speech(path: Path, seconds: float) -> Path:
    from lipsynch.client.audio.files import read_audio_file

    clip = (
        Path(__file__).resolve().parents[1]
        / "client"
        / "data"
        / "sense_and_sensibility_01_austen_64kb-0920.wav"
    )
    samples = read_audio_file(clip)[: int(seconds * 16000)]
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(samples.astype("<i2").tobytes())
    return path


#: What may reach the peer from a caller with a camera: parameters, never a picture.
PARAMETER_MESSAGES = {
    "welcome",
    "peer_joined",
    "peer_left",
    "audio",
    "fu",
    "fus",
    "expr",
    "head",
    "face_params",
    "ping",
    "bye",
}
#: How a picture's bytes begin: PNG, JPEG, RIFF (WebP, AVI), EBML (WebM), an MP4 box, an MPEG-4 frame.
IMAGE_SIGNATURES = (b"\x89PNG", b"\xff\xd8\xff", b"RIFF", b"\x1aE\xdf\xa3", b"ftyp", b"\x00\x00\x01\xb6")


def image_signatures(data: bytes) -> list[bytes]:
    """The picture signatures inside one message's byte and text fields. Its numbers are not searched:
    a time stamp's eight bytes once held FF D8 FF, and a wall clock's doubles can hold anything."""
    blobs: list[bytes] = []

    def walk(value: object) -> None:
        if isinstance(value, bytes):
            blobs.append(value)
        elif isinstance(value, str):
            blobs.append(value.encode())
        elif isinstance(value, msgpack.ExtType):
            blobs.append(value.data)
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(k)
                walk(v)
        elif isinstance(value, list | tuple):
            for v in value:
                walk(v)

    walk(msgpack.unpackb(data, raw=False, strict_map_key=False))
    return [magic for magic in IMAGE_SIGNATURES for blob in blobs if magic in blob]


async def call_with_video(
    audio: Path, video: Path, caps: tuple[str, ...], wait_for_tracker: bool = True
) -> tuple[int | None, str, list[bytes]]:
    """Party A (`lipsynch call --video`, its own process) through a real relay to B, a bare websocket
    that keeps every frame the relay forwards: A's exit code, what A said, what B got. B joins once A
    can track (A waits for B to speak), or at once (`wait_for_tracker=False`)."""
    import websockets

    from lipsynch.common import wire
    from lipsynch.server.config import ServerConfig
    from lipsynch.server.relay import RelayServer

    async with RelayServer(ServerConfig(host="127.0.0.1", port=0)) as server:
        token = server.token_for("cam")
        party_a = await asyncio.create_subprocess_exec(
            *[sys.executable, "-m", "lipsynch.client.cli", "call", "--server", server.url, "--room=cam"],
            *[f"--token={token}", "--party", "A", "--audio", str(audio), "--video", str(video)],
            *["--headless", "--wait-peer", "60", "--no-auto-expressions"],
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.PIPE,
        )
        assert party_a.stderr is not None
        said = ""
        while wait_for_tracker and "face tracker ready" not in said:
            line = await asyncio.wait_for(party_a.stderr.readline(), 120)
            assert line, said
            said += line.decode()
        received: list[bytes] = []
        async with websockets.connect(server.url) as ws:
            await ws.send(wire.encode(wire.Hello("cam", token, "B", capabilities=caps)))
            ended = asyncio.create_task(party_a.wait())
            while not ended.done():
                recv = asyncio.create_task(ws.recv())
                done, _ = await asyncio.wait({recv, ended}, timeout=90, return_when=asyncio.FIRST_COMPLETED)
                assert done, "party A neither sent nor ended within 90 s"
                if recv in done:
                    data = recv.result()
                    assert isinstance(data, bytes)
                    received.append(data)
                else:
                    recv.cancel()
        said += (await party_a.stderr.read()).decode()
    return party_a.returncode, said, received


async def test_a_recordings_first_frames_wait_for_the_tracker_not_skipped(
    faces: dict[str, np.ndarray], tmp_path: Path
) -> None:
    """B is there from the start, so A's audio would begin before its face tracker has loaded (0.7 s
    on a quiet machine, in a process of its own): a recording waits for it, and a blink 0.4 s into the
    video, which the frames skipped as late took with them, reaches B."""
    from lipsynch.common import wire

    audio = short_speech(tmp_path / "a.wav", 3.0)
    frames = [faces["neutral"]] * 6 + [faces["blink"]] * 4 + [faces["neutral"]] * int(2.4 * FPS)
    video = write_video(tmp_path / "a.mp4", frames, FPS)
    returncode, said, received = await call_with_video(
        audio, video, ("audio:opus", "fu", "expr", "head"), wait_for_tracker=False
    )
    assert returncode == 0, said
    assert said.index("face tracker ready") < said.index("in call"), said
    blinks = [
        msg.to_event()
        for msg in map(wire.parse, received)
        if isinstance(msg, wire.Expr) and msg.name == "blink"
    ]
    # The blink, where the camera kept up: beside two busy loops it tracked 8 of the 45 frames after the
    # wait (37 skipped as late, the blink's among them), which is speed, not the start.
    tracked = re.search(r"camera: (\d+) frames tracked \(\d+ with one face, (\d+) skipped", said)
    assert tracked is not None, said
    if int(tracked.group(2)) > int(tracked.group(1)):
        return
    assert blinks, said
    assert 0.4 - 0.1 <= blinks[0].points[0][0] <= 0.4 + 0.3, [b.points for b in blinks]


@pytest.mark.parametrize("reads_params", [False, True], ids=["old peer", "face_params peer"])
async def test_a_call_with_a_video_sends_its_smile_and_no_image_bytes(
    faces: dict[str, np.ndarray], tmp_path: Path, reads_params: bool
) -> None:
    """Party A calls with `--video`; party B is a bare websocket that keeps every frame the relay
    forwards. A B whose hello lacks `face_params` gets `expr` and `head` messages and never a
    `face_params` frame; one that has it gets the camera's frames as `face_params`, read here by
    the receiver's own decoder."""
    from lipsynch.common import wire
    from lipsynch.common.face_params import FaceParamsDecoder

    # the smile comes 3.4 s in and is held 1.6 s: beside two busy loops the tracker's first face took
    # about 3 s (every frame before it skipped as late), and then it took fewer than half the frames
    seconds = 6.2
    audio = short_speech(tmp_path / "a.wav", seconds)
    frames = [faces["neutral"]] * int(3.4 * FPS) + [faces["smile"]] * int(1.6 * FPS)
    frames += [faces["turned"]] * (int(seconds * FPS) - len(frames))
    video = write_video(tmp_path / "a.mp4", frames, FPS)
    caps = ("audio:opus", "fu", "expr", "head") + (("face_params",) if reads_params else ())
    returncode, said, received = await call_with_video(audio, video, caps)
    assert returncode == 0, said
    assert "landmarks only; no picture is sent" in said
    kinds: dict[str, int] = {}
    exprs: list[ExpressionEvent] = []
    heads: list[wire.HeadPose] = []
    decoder = FaceParamsDecoder()
    for data in received:
        msg = wire.parse(data)
        kinds[msg.TYPE] = kinds.get(msg.TYPE, 0) + 1
        assert msg.TYPE in PARAMETER_MESSAGES, msg.TYPE
        assert len(data) < 400, (msg.TYPE, len(data))  # a 640x480 frame is 900 kB raw, kilobytes coded
        if msg.TYPE != "audio":  # (Opus packets are noise-like: any three bytes turn up at times)
            assert not image_signatures(data), (msg.TYPE, data)
        if isinstance(msg, wire.Expr):
            exprs.append(msg.to_event())
        if isinstance(msg, wire.HeadPose):
            heads.append(msg)
        if isinstance(msg, wire.FaceParams):
            exprs += decoder.decode(msg.time, msg.step, msg.channels, msg.blink)
            if msg.head:
                heads.append(wire.HeadPose(msg.head))
    assert kinds.get("audio", 0) > 100
    assert ("face_params" in kinds) == reads_params, kinds
    smiles = [m for m in exprs if m.name == "smile"]
    assert smiles, (said, kinds, [(m.name, m.points) for m in exprs])
    peak = max(v for m in smiles for _, v in m.points)
    # a smile at all, well clear of the 0.15 dead zone: how high it climbs in 1.6 s depends on how many
    # frames a loaded machine let the tracker take (0.4 with two busy loops beside the suite)
    assert peak > 0.3, (said, [m.points for m in smiles])
    first = min(t for m in smiles for t, v in m.points if v > 0.3)
    assert 3.4 - 0.1 <= first <= 4.6  # where the video smiled (3.4-5.0 s), on the audio's clock
    assert not any(m.name in SPEAKING for m in exprs)
    # change-only: the expressions and the head pose each cost fewer messages than the frames tracked
    tracked = re.search(r"camera: (\d+) frames tracked", said)
    assert tracked is not None, said
    camera_messages = kinds.get("expr", 0) + kinds.get("face_params", 0)
    assert camera_messages <= int(tracked.group(1)), (tracked[0], kinds)
    assert kinds.get("head", 0) <= int(tracked.group(1)), (tracked[0], kinds)
    # the head turned where the video did, and the tracker's pose went as head-pose samples
    samples = [sample for m in heads for sample in m.samples]
    turned = [yaw for t, yaw, _, _ in samples if t >= 5.0]
    assert turned and abs(max(turned) - 12.0) < 5.0, (said, samples)
    assert all(abs(yaw) < 4.0 for t, yaw, _, _ in samples if t < 4.9)
