"""The page's own camera: its port of the camera's reading, and a page whose camera is a video.

- The port (js/page_camera_*.js, run by Node) reads a landmark sequence as the
  Python camera does: the same head pose, calibration, weights, expression
  events and head-pose messages.
- Headless Chromium's fake camera plays a video of the default head (rendered
  here: facing, turned 15 degrees each way, smiling); the page tracks it with
  MediaPipe's face mesh from the relay's npm install, in a worker, and a Python
  party (a bare websocket that keeps every frame the relay forwards) gets head
  poses that follow the video's yaw, a smile, and no picture.
- With no tracker at the relay the page says the camera is not available and
  sends only what it sent before: its voice's FUs and audio.
"""

from __future__ import annotations

import asyncio
import json
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lipsynch.client.call.head_pose_sender import HeadPoseFilter
from lipsynch.client.camera.envelopes import CameraExpressions
from lipsynch.client.camera.expression import EXPRESSIONS, FEATURE_POINTS, ExpressionEstimator, default_basis
from lipsynch.common.face_params import FaceParamsDecoder
from lipsynch.common.head_pose import head_rotation
from lipsynch.server.web import vendor
from tests.test_camera import PARAMETER_MESSAGES as CALLER_MESSAGES
from tests.test_camera import image_signatures

from .camera_video import write_head_video

STATIC = Path(vendor.__file__).parent / "static"


def landmark_sequence(seed: int = 3) -> list[tuple[float, np.ndarray | None]]:
    """Frames of the canonical face at 15 fps: still, smiling, turning, surprised, blinking, lost."""
    basis = default_basis()
    can = basis.canonical
    eye = float(np.linalg.norm(can[263, :2] - can[33, :2]))
    centre = can.mean(axis=0)
    flip = np.array([1.0, -1.0, -1.0])
    rng = np.random.default_rng(seed)
    frames: list[tuple[float, np.ndarray | None]] = []
    for k in range(120):
        t = k / 15
        w = dict.fromkeys(basis.columns, 0.0)
        w["smile"] = 0.8 if 2.2 <= t < 3.6 else 0.0
        w["surprise"] = 0.7 if 5.0 <= t < 5.8 else 0.0
        w["blink"] = 1.0 if k in (70, 71) else 0.0
        w["jaw"] = 0.5 * abs(np.sin(3 * t))
        yaw = 14.0 * np.sin(2 * np.pi * (t - 3.8) / 2.4) if 3.8 <= t < 6.2 else 0.0
        pitch, roll = (-6.0, 4.0) if 6.2 <= t < 7.0 else (0.0, 0.0)
        if 7.2 <= t < 7.5:
            frames.append((t, None))  # the face lost for a moment
            continue
        pts = can.copy()
        moved = basis.matrix @ np.array([w[c] for c in basis.columns])
        pts[list(FEATURE_POINTS), :2] += moved.reshape(-1, 2) * eye
        rot = np.array(head_rotation(yaw, pitch, roll))
        pts = ((pts - centre) * flip) @ rot.T * flip * 1.1 + centre + np.array([4.0, -3.0, 0.0])
        pts += rng.normal(0.0, 0.3, pts.shape)
        frames.append((t, pts))
    return frames


def python_reading(frames: list[tuple[float, np.ndarray | None]]) -> dict[str, Any]:
    estimator = ExpressionEstimator()
    expressions = CameraExpressions()
    head = HeadPoseFilter()
    readings, events, heads = [], [], []
    for t, pts in frames:
        r = estimator.update(t, pts)
        readings.append(
            [r.weights[n] for n in EXPRESSIONS] + ([r.pose.yaw, r.pose.pitch, r.pose.roll] if r.pose else [])
        )
        for u in expressions.update([r]):
            events += [[e.name, e.seq - 5_000_000, [list(p) for p in e.points]] for e in u.events]
        if r.pose is not None:
            heads += [
                [list(s) for s in m.samples] for m in head.push(t, r.pose.yaw, r.pose.pitch, r.pose.roll)
            ]
    return {"readings": readings, "events": events, "heads": heads}


NODE_SCRIPT = """
import { readFileSync } from "node:fs";
const js = process.argv[2];
const { Basis, ExpressionEstimator, EXPRESSIONS } = await import(js + "/page_camera_expression.js");
const { CameraExpressions } = await import(js + "/page_camera_envelopes.js");
const { HeadPoseFilter } = await import(js + "/page_camera_head.js");
const basis = new Basis(JSON.parse(readFileSync(process.argv[3], "utf8")));
const frames = JSON.parse(readFileSync(process.argv[4], "utf8"));
const estimator = new ExpressionEstimator(basis);
const expressions = new CameraExpressions(), head = new HeadPoseFilter();
const readings = [], events = [], heads = [];
for (const [t, pts] of frames) {
  const r = estimator.update(t, pts === null ? null : Float64Array.from(pts));
  const pose = r.pose ? [r.pose.yaw, r.pose.pitch, r.pose.roll] : [];
  readings.push([...EXPRESSIONS.map((n) => r.weights[n]), ...pose]);
  for (const u of expressions.update([r])) for (const e of u.events) events.push([e.name, e.seq, e.points]);
  if (r.pose) for (const m of head.push(t, r.pose.yaw, r.pose.pitch, r.pose.roll)) heads.push(m.samples);
}
const { CameraCore } = await import(js + "/page_camera.js");
const sent = {};
for (const params of [false, true]) {
  const core = new CameraCore(basis, { seqBase: 0 });
  const one = ([t, pts]) => core.frame(t, pts === null ? null : Float64Array.from(pts), { params });
  sent[params] = frames.flatMap(one);
}
console.log(JSON.stringify({ readings, events, heads, sent }));
"""


def test_the_page_reads_landmarks_as_the_python_camera_does(tmp_path: Path) -> None:
    if shutil.which("node") is None:
        pytest.skip("node is not installed")
    frames = landmark_sequence()
    expected = python_reading(frames)
    data = tmp_path / "frames.json"
    data.write_text(json.dumps([[t, None if p is None else p.reshape(-1).tolist()] for t, p in frames]))
    script = tmp_path / "port.mjs"
    script.write_text(NODE_SCRIPT)
    basis_file = vendor.basis_file()
    assert basis_file is not None
    done = subprocess.run(
        ["node", str(script), (STATIC / "js").as_uri(), str(basis_file), str(data)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert len(got["readings"]) == len(expected["readings"])
    for k, (a, b) in enumerate(zip(got["readings"], expected["readings"], strict=True)):
        assert a == pytest.approx(b, abs=1e-6), k
    # the sequence exercises what it should: a calibrated smile, a turn, a surprise, a blink
    peaks = np.max(np.array([r[:6] for r in expected["readings"]]), axis=0)
    assert peaks[EXPRESSIONS.index("smile")] > 0.5 and peaks[EXPRESSIONS.index("blink")] > 0.5
    assert {e[0] for e in expected["events"]} >= {"smile", "FRONT_IN", "blink"}
    assert len(got["events"]) == len(expected["events"])
    for a, b in zip(got["events"], expected["events"], strict=True):
        assert a[0] == b[0] and a[1] == b[1], (a, b)
        assert np.allclose(np.array(a[2]), np.array(b[2]), atol=1e-9), (a, b)
    # what the page sends: to an older peer the same envelopes as expr and the head as head messages; to a
    # peer that reads face_params, frames from which Python's decoder builds those very envelopes
    samples = [s for m in expected["heads"] for s in m]
    old, compact = got["sent"]["false"], got["sent"]["true"]
    assert {m["type"] for m in old} == {"expr", "head"}
    assert "face_params" in {m["type"] for m in compact} <= {"face_params", "head"}
    assert [[m["name"], m["seq"], m["points"]] for m in old if m["type"] == "expr"] == got["events"]
    assert np.allclose([s for m in old if m["type"] == "head" for s in m["samples"]], samples, atol=1e-9)
    decoder, rebuilt, carried = FaceParamsDecoder(), [], []
    for m in compact:
        if m["type"] == "face_params":
            channels = [(c, lv, bool(o)) for c, lv, o in m["channels"]]
            rebuilt += [
                [e.name, [list(p) for p in e.points]]
                for e in decoder.decode(m["time"], m["step"], channels, m["blink"])
            ]
        carried += m["head"] if m["type"] == "face_params" else m["samples"]
    assert len(rebuilt) == len(expected["events"])
    for a, b in zip(rebuilt, expected["events"], strict=True):
        assert a[0] == b[0] and np.allclose(np.array(a[1]), np.array(b[2]), atol=1e-9), (a, b)
    assert np.allclose(sorted(map(tuple, carried)), sorted(map(tuple, samples)), atol=1e-9)
    assert max(abs(s[1]) for s in samples) > 10  # the turn went as head samples
    assert [len(m) for m in got["heads"]] == [len(m) for m in expected["heads"]]
    assert np.allclose(
        [s for m in got["heads"] for s in m], [s for m in expected["heads"] for s in m], atol=1e-9
    )


# -- a page whose camera is a video ---------------------------------------------------------------

#: The video the fake camera plays (and loops): (seconds, yaw, smiling) spans of the default head.
SCRIPT: tuple[tuple[float, float, bool], ...] = (
    (2.0, 0.0, False),
    (2.0, 15.0, False),
    (2.0, -15.0, False),
    (0.8, 0.0, False),
    (2.2, 0.0, True),
)
VIDEO_FPS = 10
#: What a Python party announces (client/call/participant.py): it turns a head, reads face_params.
PYTHON_PARTY = ("audio:opus", "fu", "expr", "probe", "head", "face_params")
#: What may reach the peer from a page with its camera on: a Python caller's parameters (the camera
#: test's list), the page's mute and its answers to probes; never a picture.
PARAMETER_MESSAGES = CALLER_MESSAGES | {"mute", "pong"}


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, np.ndarray]]]:
    """The SCRIPT as a y4m file (what Chromium's fake camera plays), and its distinct frames."""
    path = tmp_path_factory.mktemp("camera") / "head.y4m"
    images = write_head_video(path, SCRIPT, VIDEO_FPS)
    yield path, images
    path.unlink()


@pytest.fixture(scope="module")
def python_yaws(video: tuple[Path, dict[str, np.ndarray]]) -> dict[float, tuple[float, float]]:
    """What the Python camera reads on the same frames, facing and then turned each way as the video
    turns (MediaPipe's video mode, frame after frame): yaw -> (lowest, highest) reading."""
    from lipsynch.client.camera import tracker

    if not tracker.available():
        return {}
    _, images = video
    estimator = ExpressionEstimator()
    seen: dict[float, list[float]] = {}
    with tracker.FaceTracker() as track:
        for k, yaw in enumerate([0.0] * 20 + [15.0] * 6 + [-15.0] * 6 + [0.0] * 4):
            reading = estimator.update(k / 10, track.track(images[f"{yaw:+.0f}"]).points)
            if reading.pose is not None and k >= 20:
                seen.setdefault(yaw, []).append(reading.pose.yaw)
    return {yaw: (min(v), max(v)) for yaw, v in seen.items()}


async def keep_frames(ws: Any, into: list[bytes]) -> None:
    """Every frame the relay forwards to the Python party, until the socket closes."""
    try:
        async for data in ws:
            assert isinstance(data, bytes)
            into.append(data)
    except Exception:  # the socket closing at the test's end
        return


async def page_in_call(
    pw: Any, relay: Any, video_file: Path | None, room: str
) -> tuple[Any, Any, Any, list[bytes]]:
    """(browser, page, the Python party's socket, the frames it got): the page with its fake camera and
    microphone in a call with a Python party that announces head."""
    import websockets

    from lipsynch.common import wire

    from .browser import launch_chromium_async
    from .web_support import CLIP

    token = relay.token_for(room)
    ws = await websockets.connect(relay.url)
    hello = wire.Hello(room, token, "B", capabilities=PYTHON_PARTY)
    await ws.send(wire.encode(hello))
    received: list[bytes] = []
    reader = asyncio.create_task(keep_frames(ws, received))
    extra = ("--use-fake-ui-for-media-stream",) + (
        (f"--use-file-for-fake-video-capture={video_file}",) if video_file else ()
    )
    browser = await launch_chromium_async(pw, fake_audio=CLIP, extra_args=extra)
    page = await browser.new_page()
    await page.goto(f"{relay.http}/?room={room}&token={token}&name=A")
    from .web_support import wait_for

    await wait_for(page, "s.state === 'in call' && s.sent_packets > 20", 30)
    ws.reader = reader  # type: ignore[attr-defined]
    return browser, page, ws, received


async def camera(page: Any) -> dict[str, Any]:
    return await page.evaluate("window.lipsynch.call.controls.summary().camera")  # type: ignore[no-any-return]


def parsed(received: list[bytes]) -> list[Any]:
    from lipsynch.common import wire

    out = []
    for data in received:
        msg = wire.parse(data)
        assert msg.TYPE in PARAMETER_MESSAGES, msg.TYPE
        if msg.TYPE != "audio":  # (Opus packets are noise-like: any three bytes turn up at times)
            assert len(data) < 400, (msg.TYPE, len(data))  # a 640x480 frame is 900 kB raw, kilobytes coded
            assert not image_signatures(data), (msg.TYPE, data)
        out.append(msg)
    return out


def heads_and_smile(msgs: list[Any]) -> tuple[list[tuple[float, float, float, float]], list[float]]:
    """The head samples a peer got (alone or riding in face_params), and the smile's levels."""
    heads = [s for m in msgs if m.TYPE == "head" for s in m.samples]
    heads += [s for m in msgs if m.TYPE == "face_params" for s in m.head]
    smile = [
        level / 20 for m in msgs if m.TYPE == "face_params" for code, level, _ in m.channels if code == 0
    ]
    return sorted(heads), smile


def seen_all(found: tuple[list[tuple[float, float, float, float]], list[float]]) -> bool:
    """A turn right, a turn left after it, and a smile over 0.3."""
    heads, smile = found
    right = [t for t, y, _, _ in heads if y > 10.0]
    return (
        bool(right)
        and any(y < -10.0 and t > right[0] for t, y, _, _ in heads)
        and max(smile, default=0) > 0.3
    )


@pytest.mark.slow
async def test_the_page_camera_sends_the_head_and_a_smile_and_no_picture(
    video: tuple[Path, dict[str, np.ndarray]], python_yaws: dict[float, tuple[float, float]], tmp_path: Path
) -> None:
    from playwright.async_api import async_playwright

    from .web_support import RelayProcess

    video_file, _ = video
    if vendor.face_mesh_dir() is None:
        pytest.skip("@mediapipe/face_mesh is not installed beside the relay (scripts/bootstrap.sh)")
    async with RelayProcess(tmp_path) as relay, async_playwright() as pw:
        browser, page, ws, received = await page_in_call(pw, relay, video_file, "cam")
        try:
            assert (await camera(page))["state"] == "off"  # off until asked for
            await page.keyboard.press("c")
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 90
            while (state := await camera(page))["state"] in ("off", "starting"):
                assert loop.time() < deadline, state
                await asyncio.sleep(0.2)
            assert state["state"] == "on", state
            # back to back: this test bounds what the peer gets, not the tracker's share of a busy machine
            await page.evaluate("window.lipsynch.call.controls.camera.share = 1")
            assert await page.get_attribute("#camera", "aria-pressed") == "true"
            assert "no picture is sent" in (await page.text_content("#camera-state") or "")
            on_at = len(received)
            # until the peer has had the turn to the right, then the left, and the smile (the video loops:
            # a turn a slow first frame missed comes again); at most twice the video and a bit
            deadline = loop.time() + 2 * sum(s for s, _, _ in SCRIPT) + 5.0
            while not seen_all(heads_and_smile(parsed(received[on_at:]))) and loop.time() < deadline:
                await asyncio.sleep(0.25)
            state = await camera(page)
            # the page's own inset shows what the peer gets: the camera's head and expressions too
            inset = await page.evaluate(
                "(() => { const v = window.lipsynch.call.selfView;"
                " return v && { head: v.head.active, expressions: v.stats.expressions }; })()"
            )
        finally:
            await browser.close()
            await ws.close()
    assert inset is not None and inset["head"] and inset["expressions"] > 0, inset
    msgs = parsed(received[on_at:])
    heads = sorted(
        s
        for m in msgs
        if m.TYPE in ("head", "face_params")
        for s in (m.samples if m.TYPE == "head" else m.head)
    )
    smile = [
        level / 20 for m in msgs if m.TYPE == "face_params" for code, level, _ in m.channels if code == 0
    ]
    summary = {k: v for k, v in state.items() if k != "log"}
    print("page camera:", summary)
    print("head samples:", [(round(t, 2), yaw) for t, yaw, _, _ in heads])
    print("tracked:", [(round(t, 2), f, None if y is None else round(y, 1)) for t, f, y in state["log"]])
    # (the test stops once the peer has had what it looks for: a busy machine may track only a few frames)
    assert state["frames_tracked"] >= 3 and state["faces"] >= 0.9 * state["frames_tracked"], summary
    assert state["calibrated"], summary
    # every head sample is one of the video's three yaws: within 3 degrees of what the Python camera reads
    # on those frames, and within 7 of the rendered yaw (the first frame after a 15-degree jump reads
    # 19.7-20.2 in Python too, the next ones 17-18: the tracker, not the port); pitch and roll stay level
    print("the Python camera on the same frames:", python_yaws)
    levels = (0.0, 15.0, -15.0)
    assert heads, summary
    for t, yaw, pitch, roll in heads:
        level = min(levels, key=lambda v: abs(yaw - v))
        assert abs(yaw - level) < 7.0, (t, yaw)
        if level in python_yaws:
            low, high = python_yaws[level]
            assert low - 3.0 < yaw < high + 3.0, (t, yaw, python_yaws)
        assert abs(pitch) < 5.0 and abs(roll) < 5.0, (t, pitch, roll)
    # in the video's order: turned right for 2 s, then left (the first frame of each seen up to a tracked
    # frame or two late: 0.3-1 s on a busy machine)
    assert seen_all((heads, smile)), (heads, smile)
    right = [t for t, y, _, _ in heads if y > 10.0]
    left = [t for t, y, _, _ in heads if y < -10.0 and t > right[0]]
    assert 1.0 < left[0] - right[0] < 4.5, heads
    # the smile, once calibrated on the facing frames, and nothing of the mouth that speaks
    assert smile and max(smile) > 0.3, smile
    # a peer that reads face_params gets the camera's channels in those alone (the page's blinks are expr)
    assert not any(m.TYPE == "expr" and m.seq >= 50000 for m in msgs)


async def test_without_the_tracker_the_page_says_so_and_sends_its_voice_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from playwright.async_api import async_playwright

    from .web_support import RelayProcess

    monkeypatch.setenv("LIPSYNCH_NPM_DIR", str(tmp_path / "no-npm"))  # the relay's process inherits it
    assert vendor.face_mesh_dir() is None
    async with RelayProcess(tmp_path) as relay, async_playwright() as pw:
        browser, page, ws, received = await page_in_call(pw, relay, None, "nocam")
        try:
            await page.click("#camera")
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 20
            while (state := await camera(page))["state"] in ("off", "starting"):
                assert loop.time() < deadline, state
                await asyncio.sleep(0.1)
            said = await page.text_content("#camera-state") or ""
            pressed = await page.get_attribute("#camera", "aria-pressed")
            log = await page.text_content("#messages") or ""
            at = len(received)
            await asyncio.sleep(2.0)
        finally:
            await browser.close()
            await ws.close()
    assert state["state"] == "unavailable" and "no face tracker" in state["detail"], state
    assert "camera is not available" in said and "voice only" in said, said
    assert "camera is not available" in log, log
    assert pressed == "false"
    later = parsed(received[at:])
    assert sum(m.TYPE == "audio" for m in later) > 50  # the voice goes on
    assert not any(m.TYPE in ("head", "face_params") or (m.TYPE == "expr" and m.seq >= 50000) for m in later)


def test_the_relay_serves_the_tracker_only_from_its_npm_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lipsynch.server.web import static_files

    package = tmp_path / "node_modules" / "@mediapipe" / "face_mesh"
    package.mkdir(parents=True)
    for name in (
        "face_mesh.js",
        "face_mesh_solution_simd_wasm_bin.wasm",
        "face_mesh.binarypb",
        "package.json",
    ):
        (package / name).write_bytes(b"x" * 3)
    monkeypatch.setenv("LIPSYNCH_NPM_DIR", str(tmp_path / "node_modules"))
    kinds = {
        "/vendor/face_mesh/face_mesh.js": "text/javascript; charset=utf-8",
        "/vendor/face_mesh/face_mesh_solution_simd_wasm_bin.wasm": "application/wasm",
        "/vendor/face_mesh/face_mesh.binarypb": "application/octet-stream",
        "/vendor/camera_basis.json": "application/json",
    }
    for path, kind in kinds.items():
        found = static_files.respond(path)
        assert found.status == 200 and found.content_type == kind, path
    assert json.loads(static_files.respond("/vendor/camera_basis.json").body)["columns"][0] == "smile"
    refused = (
        "/vendor/face_mesh/package.json",  # not a file the page loads
        "/vendor/face_mesh/../face_mesh/face_mesh.js",
        "/vendor/x.js",
        "/vendor/face_mesh/face_mesh_solution_packed_assets.data",  # not installed here
        "/vendor/face_mesh/",
    )
    for path in refused:
        assert static_files.respond(path).status == 404, path
    monkeypatch.setenv("LIPSYNCH_NPM_DIR", str(tmp_path / "nothing"))
    assert vendor.face_mesh_dir() is None
    assert static_files.respond("/vendor/face_mesh/face_mesh.js").status == 404
