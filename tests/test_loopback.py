"""The headless loopback call end to end: relay, two parties, recording, reports, and the MP4 check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.cli import main
from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
from lipsynch.client.measurement.sync_check import read_mp4, scan_mp4

from .call_bounds import (
    DRAWING_FPS,
    assert_delay_bounded,
    delivered_in_time,
    drawn_enough_to_time,
    in_step_lag,
)

CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0890.wav"


PHOTO = Path(__file__).parent / "data" / "photos" / "astronaut.jpg"


@pytest.fixture(scope="module", params=["default", "photo"])
def loopback(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The call with the default head, made by the demo command (the loopback's defaults on a clip of
    its choosing), and with party A's own face fitted to the test photo, by the loopback command."""
    out = tmp_path_factory.mktemp("loop")
    if request.param == "photo":
        argv = ["loopback", "--audio", str(CLIP), "--headless", "--out", str(out), "--photo", str(PHOTO)]
    else:
        argv = ["demo", "--audio", str(CLIP), "--out", str(out)]
    assert main(argv) == 0
    return out


@pytest.mark.slow
def test_writes_every_file(loopback: Path) -> None:
    for name in ("call.mp4", "latency.json", "latency.png", "bitrate.json"):
        assert (loopback / name).stat().st_size > 200, name
    with Image.open(loopback / "latency.png") as image:
        assert image.size == (900, 1040)


def drawn_frame_ms(report: dict) -> float:
    """The time between the frames this run drew: what a picture's lag is bounded by on a busy machine."""
    return 1000.0 / max(report["display_fps"], 1.0)


@pytest.mark.slow
def test_latency_report(loopback: Path) -> None:
    """The report is whole and adds up. The figures against their targets are `scripts/bench.sh`'s."""
    report = json.loads((loopback / "latency.json").read_text())
    m2e, av = report["mouth_to_ear_ms"], report["av_sync_ms"]
    # every packet of the 5.3 s clip was probed and played, but those skipped to give back the start's wait
    assert m2e["count"] >= 250 - report["playout"]["skipped"]
    # Past the jitter buffer's cap (300 ms) and the encode and network stages a delay is a bug, but for
    # what the start waited for A's face (caught up within a second or two), where this machine delivered
    # the packets in time (call_bounds.py).
    held = json.loads((loopback / "bitrate.json").read_text())["start_held_s"]
    assert 20 <= m2e["p50"] <= m2e["p95"] <= m2e["p99"]
    assert_delay_bounded(report, 400, held)
    timeline = report["timeline"]
    assert len(timeline["media_s"]) == len(timeline["mouth_to_ear_ms"]) == m2e["count"]
    assert timeline["media_s"] == sorted(timeline["media_s"]) and timeline["media_s"][-1] > 5.0
    # It kept drawing (30 fps on a quiet machine, the benchmark's figure); never more than the slots.
    assert DRAWING_FPS <= report["display_fps"] <= 31.0
    playout = report["playout"]
    assert playout["frames_shown"] >= DRAWING_FPS * 5.0
    assert av["count"] >= DRAWING_FPS * 5.0 and 0 <= av["p50"] <= av["p95"]  # a sample a shown frame
    # Each frame is posed for the media time heard at its slot: off by at most a drawn frame or two,
    # never by the playout delay (165 ms) a frame posed at its arrival would show.
    assert av["p50"] <= max(45.0, 2 * drawn_frame_ms(report))
    stages = report["stages_ms"]
    for stage in ("encode", "uplink", "downlink", "jitter_buffer", "render"):
        assert stages[stage]["count"] > 0, stage
    # The stages add up to the whole: their means, over nearly the same packets (those skipped were encoded
    # and sent but never played). Their medians need not, when a loaded machine shifts the delay between
    # the stages over the call (175.7 against a p50 of 255.4 ms at load 10-15).
    parts = sum(stages[stage]["mean"] for stage in ("encode", "network", "jitter_buffer", "device"))
    assert parts == pytest.approx(m2e["mean"], abs=40)  # 562.7 against 551.8 at load 8


@pytest.mark.slow
def test_bitrate_report(loopback: Path) -> None:
    bitrate = json.loads((loopback / "bitrate.json").read_text())
    assert 0 < bitrate["fu_expr_bps"] < bitrate["audio_bps"]
    assert 10_000 <= bitrate["audio_bps"] <= 40_000
    assert bitrate["paper_keyframe_bound_bps"] == pytest.approx(
        bitrate["paper_keyframe_bits"] * bitrate["keyframes_per_s"], rel=0.01
    )
    if (loopback / "a.face").exists():  # sent once, and only the model's own bytes
        file_bytes = (loopback / "a.face").stat().st_size  # the messages carry the file and a few bytes more
        assert file_bytes < bitrate["model_bytes"] <= file_bytes + 64 * bitrate["messages"]["face"]
        assert 5_000 < bitrate["model_bytes"] <= 60_000
        assert bitrate["messages"]["face"] == -(-bitrate["model_bytes"] // 16384)
    else:
        assert bitrate["model_bytes"] == 0 and "face" not in bitrate["messages"]


@pytest.mark.slow
def test_the_peer_sees_the_callers_own_face(loopback: Path) -> None:
    """B shows A's fitted face (built in B's render process while the call starts: from the first frame
    when it was ready by then, else from when it was; never only after the call), or the default head
    when A sent none."""
    from lipsynch.client.face import FaceRenderer
    from lipsynch.client.face.photo import OwnFace

    frames, fps, _, _ = read_mp4(loopback / "call.mp4")
    late = frames[-15].astype(int)
    bitrate = json.loads((loopback / "bitrate.json").read_text())
    ready = bitrate["model_ready_s"]
    with FaceRenderer(640, 480) as r:
        default = r.render({}).astype(int)
    eyes = (slice(150, 240), slice(200, 440))  # the eyes and brows: no speech moves them much
    if (loopback / "a.face").exists():
        assert ready is not None and bitrate["model_from_start"] is not None
        face = OwnFace.from_bytes((loopback / "a.face").read_bytes())
        with FaceRenderer(640, 480, model=face.model(), texture=face.texture()) as r:
            own = r.render({}).astype(int)
        shown = [late] + ([frames[0].astype(int)] if bitrate["model_from_start"] else [])
        for frame in shown:
            assert np.abs(frame[eyes] - own[eyes]).mean() + 5 < np.abs(frame[eyes] - default[eyes]).mean()
    else:
        assert ready is None
        assert np.abs(late[eyes] - default[eyes]).mean() < 6


SHORT_CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"


@pytest.mark.slow
def test_the_peer_sees_the_callers_own_face_from_the_first_frame(face_file: Path, tmp_path: Path) -> None:
    """A's face is sent as A joins and built in B's render process while the call starts; B's playout
    waits for it (here up to 30 s, so that a loaded machine cannot change the outcome; the call's
    default is 1 s: how long it takes is the benchmark's), and every frame of the call shows it."""
    from lipsynch.client.face import FaceRenderer
    from lipsynch.client.face.photo import OwnFace

    argv = ["loopback", "--audio", str(SHORT_CLIP), "--headless", "--out", str(tmp_path)]
    # no blinks or brow raises: the eyes and brows then stay as still as the renders compared with
    argv += ["--model", str(face_file), "--face-wait", "30", "--no-auto-expressions", "--no-check"]
    assert main(argv) == 0
    bitrate = json.loads((tmp_path / "bitrate.json").read_text())
    assert bitrate["model_bytes"] > 0 and bitrate["model_from_start"] is True
    frames, fps, audio, rate = read_mp4(tmp_path / "call.mp4")
    # the 3.0 s clip, less what the catching up after the wait skipped
    assert len(frames) / fps == pytest.approx(len(audio) / rate, abs=0.15) and len(frames) >= 2.0 * fps
    face = OwnFace.from_bytes(face_file.read_bytes())
    with FaceRenderer(640, 480) as r:
        default = r.render({}).astype(int)
    with FaceRenderer(640, 480, model=face.model(), texture=face.texture()) as r:
        own = r.render({}).astype(int)
    eyes = (slice(150, 240), slice(200, 440))  # the eyes and brows: no speech moves them much
    assert np.abs(own[eyes] - default[eyes]).mean() > 15  # the two heads are told apart here
    for i, frame in enumerate(frames):
        seen = frame.astype(int)[eyes]
        to_own, to_default = np.abs(seen - own[eyes]).mean(), np.abs(seen - default[eyes]).mean()
        assert to_own + 5 < to_default, f"frame {i} of {len(frames)} ({to_own:.1f} vs {to_default:.1f})"


@pytest.mark.slow
def test_the_video_shows_the_face_talking_in_step_with_its_audio(loopback: Path) -> None:
    openings, fps, audio, rate = scan_mp4(loopback / "call.mp4", mouth_opening_px)
    assert fps == 30
    seconds = len(openings) / fps
    assert seconds == pytest.approx(len(audio) / rate, abs=0.15)
    report = json.loads((loopback / "latency.json").read_text())
    assert seconds >= 5.0 - 0.02 * report["playout"]["skipped"]  # what giving back the start's wait skipped
    opening = np.array(openings)
    assert opening[:2].max() <= 1.0  # closed before the first word
    assert np.percentile(opening, 90) >= 5.0  # and open while it speaks
    check = report["mp4_check"]
    assert check["frames"] == len(openings)
    if not drawn_enough_to_time(report["display_fps"]):
        return  # too few frames drawn to measure the lips against the sound (call_bounds.py)
    assert check["model_correlation"] > 0.3
    # From the file alone, the lips follow the sound (45 ms on a quiet machine: the benchmark's target),
    # and agree with what latency.json claims, within what the frames this run drew allow.
    frame = drawn_frame_ms(report)
    lag = in_step_lag(check)
    assert lag is not None and abs(lag) <= max(45.0, 2 * frame), check
    frames_allowed = 2 if (loopback / "a.face").exists() else 1  # the face swap can hold a frame
    allowed = max(frames_allowed * 1000 / 30, 1.5 * frame)
    assert abs(lag - report["av_sync_signed_ms"]["p50"]) <= allowed, check


@pytest.mark.slow
def test_a_loopback_call_keeps_its_sound_and_its_budget(loopback: Path) -> None:
    report = json.loads((loopback / "latency.json").read_text())
    bitrate = json.loads((loopback / "bitrate.json").read_text())
    # A stall now and then when the machine does not schedule A in time; a stream of them is a bug where
    # the packets came in time (a starved machine's late packets underrun: 133 at load 10, call_bounds.py).
    if delivered_in_time(report):
        assert report["playout"]["underruns"] <= 25  # of 265 packets
    assert bitrate["audio_bps"] <= 24_000  # the encoder's setting: no load changes it
    assert bitrate["fu_expr_bps"] <= 1_000


def test_demo_clip_is_bundled_and_readable() -> None:
    from lipsynch.client.audio.files import read_audio_file
    from lipsynch.client.commands.demo import demo_clip

    clip = demo_clip()
    assert clip.exists() and (clip.parent / "LICENSE.pocketsphinx").exists()
    assert len(read_audio_file(clip)) / 16000 == pytest.approx(6.05, abs=0.05)


PEER_CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0920.wav"


@pytest.fixture(scope="module")
def duplex(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("duplex")
    assert (
        main(
            [
                "loopback",
                "--audio",
                str(CLIP),
                "--peer-audio",
                str(PEER_CLIP),
                "--headless",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out


@pytest.mark.slow
def test_duplex_both_parties_send_and_both_record(duplex: Path) -> None:
    for view, clip in ((duplex, CLIP), (duplex / "peer", PEER_CLIP)):
        report = json.loads((view / "latency.json").read_text())
        m2e = report["mouth_to_ear_ms"]
        assert m2e["count"] >= 150, view  # every packet of the other party's clip was probed and played
        # A call a second behind is the bug (the bench holds the 250 ms target): two parties drawing and
        # analysing on two cores starve each other's stages now and then, and the jitter buffer's cap
        # (300 ms) is not the whole delay then: p99 396, 428 and 623 ms in quiet runs (149-264 in most),
        # the code before the render standby too. Bounded where the packets came in time (call_bounds.py).
        assert_delay_bounded(report, 1000, what=view)
        # Two renderers on two cores draw the face smaller when they cannot keep 30 fps at full size:
        # measured 28.6-29.4 fps that way, 22.8-25.2 without (README).
        # both kept drawing (the rate: the README's duplex row)
        assert report["display_fps"] >= DRAWING_FPS, view
        sizes = report["playout"]["render_scale"]
        assert sum(sizes["frames_at"].values()) == pytest.approx(1.0, abs=1e-3), view
        if report["display_fps"] < 27:
            assert sizes["smallest"] < 1.0, view  # it fell behind and did not draw smaller
        check = report["mp4_check"]
        # The target is 45 ms; with two renderers on two cores this test's MP4s measured 2.5-88 ms in
        # eight runs (README): the bound catches a picture that falls behind, not the target.
        lag_bound = max(3 * 1000 / 30, 2 * drawn_frame_ms(report))
        if drawn_enough_to_time(report["display_fps"]):  # else too few frames to measure (call_bounds.py)
            lag = in_step_lag(check)
            assert lag is not None and abs(lag) <= lag_bound, (view, check)
        openings, fps, audio, rate = scan_mp4(view / "call.mp4", mouth_opening_px)
        assert len(audio) / rate >= 0.9 * len(read_audio_file(clip)) / 16000
        opening = np.array(openings)
        assert np.percentile(opening, 90) >= 5.0, view  # each side saw the other talk


@pytest.mark.slow
@pytest.mark.parametrize("loopback", ["default"], indirect=True)
def test_the_demo_command_runs_the_loopback(loopback: Path) -> None:
    """The default case's call is the demo command's (the fixture): it wrote the loopback's files."""
    report = json.loads((loopback / "latency.json").read_text())
    assert report["mouth_to_ear_ms"]["count"] > 100 and "mp4_check" in report
