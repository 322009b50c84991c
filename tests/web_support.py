"""Helpers of the web participant's browser tests: a page in a call, its stats, its pixels."""

from __future__ import annotations

import asyncio
import base64
import io
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

LIPSYNCH = [sys.executable, "-m", "lipsynch.client.cli"]
CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0870.wav"


def node_json(script: str, *args: str) -> Any:
    """What an ES-module `script` run in Node prints as JSON (`args` in its process.argv[1:]); the
    test is skipped where Node is not installed."""
    import shutil

    import pytest

    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    done = subprocess.run(
        [node, "--input-type=module", "-e", script, *args], capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


async def stats(page: Any) -> dict[str, Any]:
    return await page.evaluate("window.lipsynch.stats()")  # type: ignore[no-any-return]


async def wait_for(page: Any, condition: str, timeout: float = 15.0) -> dict[str, Any]:
    """Poll the page's stats until `condition` (a JS expression over `s`) holds; the stats then."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        s = await stats(page)
        if await page.evaluate(f"(s) => Boolean({condition})", s):
            return s
        if loop.time() > deadline:
            raise AssertionError(f"page never reached {condition!r}: {s}")
        await asyncio.sleep(0.1)


def opening_of_png(png: bytes) -> float:
    """The mouth opening in pixels of a face image (the measure `lipsynch face` frames get)."""
    from PIL import Image

    from lipsynch.client.measurement.mouth_pixels import mouth_opening_px

    return mouth_opening_px(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")))


async def face_opening(page: Any) -> tuple[float, float]:
    """(media time the face was posed for, its mouth opening in pixels) from a capture of the canvas."""
    shot = await page.evaluate("window.lipsynch.snapshot()")
    if shot is None:
        raise AssertionError("the page has no face to capture")
    png = base64.b64decode(shot["png"].split(",", 1)[1])
    return shot["media"], opening_of_png(png)


async def screenshot_opening(page: Any) -> float:
    """The mouth opening in a real screenshot of the face element (what a person sees)."""
    return opening_of_png(await page.locator("#face").screenshot())


async def start(*args: str) -> asyncio.subprocess.Process:
    """A `lipsynch` command; its output goes to a file (PocketSphinx says a lot: a pipe would fill)."""
    log = tempfile.NamedTemporaryFile(prefix="lipsynch-", suffix=".log", delete=False)  # noqa: SIM115
    proc = await asyncio.create_subprocess_exec(*LIPSYNCH, *args, stdout=log, stderr=subprocess.STDOUT)
    proc.log_path = Path(log.name)  # type: ignore[attr-defined]
    log.close()
    return proc


def output(proc: asyncio.subprocess.Process) -> str:
    text: str | None = getattr(proc, "log_text", None)  # kept once the process has finished
    if text is None:
        path: Path = proc.log_path  # type: ignore[attr-defined]
        text = path.read_text(errors="replace")
    return "\n".join(line for line in text.splitlines() if not line.startswith("INFO: "))


def _keep_output(proc: asyncio.subprocess.Process) -> None:
    """The finished process's output read into memory and its file removed (no logs left behind)."""
    path: Path = proc.log_path  # type: ignore[attr-defined]
    if getattr(proc, "log_text", None) is None:
        proc.log_text = path.read_text(errors="replace")  # type: ignore[attr-defined]
    path.unlink(missing_ok=True)


async def finish(proc: asyncio.subprocess.Process, timeout: float = 30.0) -> str:
    try:
        await asyncio.wait_for(proc.wait(), timeout)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        _keep_output(proc)
        raise AssertionError(f"lipsynch did not finish within {timeout:.0f} s:\n{output(proc)}") from None
    _keep_output(proc)
    return output(proc)


async def stop(proc: asyncio.subprocess.Process) -> str:
    if proc.returncode is None:
        proc.terminate()
    return await finish(proc, 15.0)


class RelayProcess:
    """`lipsynch server` in a process of its own on 127.0.0.1 (the test's event loop stays out of
    the relay's way: image checks in the test would otherwise hold up relayed packets)."""

    def __init__(self, folder: Path, port: int | None = None) -> None:
        from .conftest import free_port

        self.secret_file = folder / "secret"
        if not self.secret_file.exists():
            self.secret_file.write_text("k1 0123456789abcdef0123456789abcdef-web-tests\n")
        self.port = port if port is not None else free_port()
        self.proc: asyncio.subprocess.Process | None = None

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/ws"

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def token_for(self, room: str) -> str:
        from lipsynch.server.auth.keys import load_key_source
        from lipsynch.server.auth.tokens import mint_token

        return mint_token(load_key_source(self.secret_file).ring.signing_key(), room)

    async def start(self) -> RelayProcess:
        import urllib.request

        self.proc = await start(
            "server",
            "--host",
            "127.0.0.1",
            "--port",
            str(self.port),
            "--key-file",
            str(self.secret_file),
            "--quiet",
        )
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 20
        while True:
            try:
                await asyncio.to_thread(urllib.request.urlopen, f"{self.http}/healthz", None, 1.0)
                return self
            except OSError:
                if loop.time() > deadline or self.proc.returncode is not None:
                    raise AssertionError(f"the relay did not start:\n{output(self.proc)}") from None
                await asyncio.sleep(0.1)

    async def stop(self) -> None:
        if self.proc is not None:
            await stop(self.proc)
            self.proc = None

    async def __aenter__(self) -> RelayProcess:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


async def start_recording(page: Any) -> float:
    """Start recording what the page shows and plays; the audio context time it started at."""
    return float(await page.evaluate("window.lipsynch.record()"))


async def play_sync_pattern(page: Any, late: float = 0.0) -> dict[str, Any]:
    """The page's known case (tone bursts, the mouth open while each is heard or `late` seconds after),
    played to its end: its context times."""
    return await page.evaluate("(late) => window.lipsynch.syncTest(late)", late)  # type: ignore[no-any-return]


async def stop_recording(page: Any, path: Path) -> Path:
    """Stop the page's recording and write it (WebM) to `path`, and beside it (.frames.json) the page's
    log of the frames it drew meanwhile ([speaker clock, jaw opening])."""
    recording = await page.evaluate("window.lipsynch.stopRecording()")
    path.write_bytes(base64.b64decode(recording["webm"]))
    path.with_suffix(".frames.json").write_text(json.dumps(recording["frames"]))
    return path


def recording_against_drawn(path: Path, recorded_at: float, start: float = 0.0) -> tuple[float, float]:
    """(lag ms, correlation) of a recording's picture (the mouth in pixels) against the page's log of what
    it drew (`stop_recording`), from `start` s into the recording: a recording that shows each frame when
    it was drawn measures about 0, whatever the page's speed."""
    from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
    from lipsynch.client.measurement.sync_check import GRID_HZ, best_lag, held, scan_timed

    log = json.loads(path.with_suffix(".frames.json").read_text())
    frames = np.array(log, dtype=np.float64).reshape(-1, 2)
    openings, times, _, audio, rate, audio_start = scan_timed(path, mouth_opening_px)
    order = np.argsort(times, kind="stable")
    grid = np.arange(start, audio.size / rate, 1 / GRID_HZ)
    recorded = held(times[order] - audio_start, np.array(openings, dtype=np.float64)[order], grid)
    drawn = held(frames[:, 0] - recorded_at, frames[:, 1], grid)
    lag, correlation = best_lag(recorded, drawn, GRID_HZ)
    return 1000 * lag, correlation


def page_sync(path: Path, recorded_at: float, patterns: list[dict[str, Any]]) -> tuple[list[Any], Any]:
    """(each known pattern's check, the call's check) from one recording of the page that played the
    patterns and then the call: a pattern's lag (its tones against its mouth) shows the method's own
    error; the call's is the picture's lag behind the sound."""
    from lipsynch.client.measurement.sync_check import check_page_recording

    known, end = [], 0.0
    for pattern in patterns:
        start = pattern["start"] - recorded_at  # seconds into the recording's audio
        end = start + pattern["duration"] + pattern["late"]
        known.append(check_page_recording(path, max(0.0, start - 0.1), end, model=False))
    return known, check_page_recording(path, end + 0.2)


def drawn_sync(pattern: dict[str, Any], shown_after: float = 1 / 30) -> tuple[float, float, float]:
    """(lag ms, correlation, longest gap between frames ms) of what the page drew for a known pattern
    (its own log: each frame's speaker clock and whether the mouth was open) against its tones, by the
    recording's method (`check_page_recording`: the picture held between frames, seen `shown_after`
    after it is drawn, on its grid). A recording of the page must measure the same: the page's own
    lateness (a busy machine draws fewer, later frames) is then told from the recording's error."""
    from lipsynch.client.measurement.sync_check import GRID_HZ, best_lag, held

    frames = np.array(pattern["frames"], dtype=np.float64).reshape(-1, 2)
    if len(frames) < 2:
        raise AssertionError(f"the page drew {len(frames)} frames for its pattern")
    start = pattern["start"]
    grid = start - 0.1 + np.arange(int((pattern["duration"] + pattern["late"] + 0.1) * GRID_HZ)) / GRID_HZ
    picture = held(frames[:, 0] + shown_after, frames[:, 1], grid)
    tone = np.array([any(a <= t - start < b for a, b in pattern["spans"]) for t in grid], dtype=np.float64)
    lag, correlation = best_lag(picture, tone, GRID_HZ)
    return 1000 * lag, correlation, 1000 * float(np.diff(frames[:, 0]).max())


def probe_figures(report: dict[str, Any], sent: list[list[float]]) -> dict[str, Any]:
    """What a browser sender's probes gave its Python peer (`--stats` report) and how the page stamped
    them (`window.lipsynch.probesSent()`: [seq, capture, send]): mouth-to-ear's count, p5/p50/p95/max
    and distinct values (0.1 ms); the capture stamps against the sample clock (each probe's capture
    minus the first's, less its seq's media time since: about 0 for a microphone in real time)."""
    m2e = np.array(report["timeline"]["mouth_to_ear_ms"], dtype=np.float64)
    seq = np.array([s[0] for s in sent], dtype=np.float64)
    capture = np.array([s[1] for s in sent], dtype=np.float64)
    send = np.array([s[2] for s in sent], dtype=np.float64)
    drift = 1000 * ((capture - capture[0]) - (seq - seq[0]) * 0.02) if len(sent) else np.zeros(0)
    heard = min(report["timeline"]["media_s"], default=np.inf)

    def q(a: np.ndarray, p: float) -> float | None:
        return round(float(np.percentile(a, p)), 2) if a.size else None

    return {
        "count": int(m2e.size),
        "p5": q(m2e, 5),
        "p50": q(m2e, 50),
        "p95": q(m2e, 95),
        "max": q(m2e, 100),
        "distinct": len({round(v, 1) for v in m2e.tolist()}),
        "timeline": list(zip(report["timeline"]["media_s"], m2e.tolist(), strict=True)),
        "sent": len(sent),
        # sent from the first the peer heard on (before it joined, the relay had no one to give them to)
        "sent_in_call": int(np.sum(seq * 0.02 >= heard - 1e-6)),
        "distinct_captures": len({round(c, 4) for c in capture.tolist()}),
        "capture_vs_samples_ms": [q(drift, 5), q(drift, 95)],
        "send_after_capture_ms": [q(1000 * (send - capture), 50), q(1000 * (send - capture), 95)],
    }


async def two_windows(browser: object) -> list[object]:
    """Two pages, each in a window of its own: both are visible, as two people's tabs are (a second
    tab in the same window is hidden, and Chromium draws a hidden page a few times a second)."""
    first = await browser.new_page()  # type: ignore[attr-defined]
    cdp = await browser.new_cdp_session(first)  # type: ignore[attr-defined]
    async with browser.expect_page() as opened:  # type: ignore[attr-defined]
        await cdp.send("Target.createTarget", {"url": "about:blank", "newWindow": True})
    return [first, await opened.value]
