"""The web participant's targets, measured: both directions of a call between a browser tab
(headless Chromium) and a Python participant, through a relay on 127.0.0.1.

    .venv/bin/python scripts/bench_web.py [--clip WAV] [--json out.json]

- Python -> browser: mouth-to-ear at the page (the sender's probes against the
  worklet's report of when each frame reached the speaker), the page's display
  rate and its AV sync (the media time each frame was posed for against the
  media time heard when the next frame was drawn).
- browser -> Python: the browser's fake microphone plays the clip; an analyst
  makes its FUs; the Python party records an MP4 and writes its figures
  (`--stats`): mouth-to-ear, and the MP4 checked from pixels and samples.
- The page's first load: every static file the page can load.
- While the page plays: the CPU of each kind of Chromium process (the GPU process's per
  frame shown) and the face's drawn size every 0.5 s (a size taken at the call's start
  and kept is told from one the page keeps stepping to).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from lipsynch.common.errors import AudioFormatError  # noqa: E402
from scripts.proc_cpu import CpuMeter, by_kind, chromium_pids, tree  # noqa: E402
from tests.browser import launch_chromium_async as launch_chromium  # noqa: E402
from tests.web_support import (  # noqa: E402
    CLIP,
    RelayProcess,
    drawn_sync,
    finish,
    page_sync,
    play_sync_pattern,
    probe_figures,
    recording_against_drawn,
    start,
    start_recording,
    stats,
    stop,
    stop_recording,
    wait_for,
)

#: How long the page plays the Python party's speech before its figures are read (s).
PLAYED_S = 6.5


def own_chromium() -> list[int]:
    """This benchmark's Chromium (other Chromiums on the machine left out)."""
    mine = set(tree([os.getpid()]))
    return [pid for pid in chromium_pids() if pid in mine]


async def drawn_scales(page: object, seconds: float, every: float = 0.5) -> list[float]:
    """The face's drawn size every `every` s for `seconds` (the page's share of its default size)."""
    scales = []
    for _ in range(round(seconds / every)):
        await asyncio.sleep(every)
        scales.append((await stats(page))["drawing"]["scale"])
    return scales


def frame_cpu(down: dict[str, object]) -> str:
    """The browser's CPU while the page played, per kind of process, and the GPU process's per frame shown."""
    cpu: dict[str, float] = down.get("browser_cpu") or {}  # type: ignore[assignment]
    fps = float(down["display_fps"] or 0)  # type: ignore[arg-type]
    gpu = cpu.get("chromium gpu-process", 0.0)
    parts = ", ".join(f"{k.removeprefix('chromium ')} {share}" for k, share in cpu.items() if share >= 1)
    per_frame = f"{10 * gpu / fps:.1f} ms" if fps else "-"
    return f"the browser's CPU as the page played (% of a core): {parts}; the GPU process {per_frame} a frame"


async def python_to_browser(
    folder: Path, clip: Path, pw: object, webgl: str | None, extra: str = "", record: bool = True
) -> dict[str, object]:
    async with RelayProcess(folder) as relay:
        token = relay.token_for("bench")
        browser = await launch_chromium(pw, webgl=webgl)
        try:
            page = await browser.new_page()
            await page.goto(f"{relay.http}/?room=bench&token={token}&name=tab&mic=0{extra}")
            await wait_for(page, "s.state === 'waiting for the peer'")
            recorded_at = await start_recording(page) if record else 0.0
            patterns = [await play_sync_pattern(page)] if record else []
            party = await start(
                "call",
                "--server",
                relay.url,
                "--room",
                "bench",
                "--token",
                token,
                "--audio",
                str(clip),
                "--headless",
                "--party",
                "py",
                "--probe-every",
                "5",
            )
            await wait_for(page, "s.audio_packets > 0", 90)
            meter = CpuMeter(own_chromium())
            meter.start()
            scales = await drawn_scales(page, PLAYED_S)
            used = by_kind(meter.stop(), PLAYED_S)
            s = await stats(page)
            await finish(party, 150)
            if record:
                await asyncio.sleep(1.0)  # the last words reach the speaker
                webm = await stop_recording(page, folder / "page.webm")
        finally:
            await browser.close()
    recording: dict[str, object] = {}
    if record:
        try:
            (known,), call = await asyncio.to_thread(page_sync, webm, recorded_at, patterns)
        except AudioFormatError as exc:  # a starved page drew too few frames in its known case to judge
            record, recording = False, {"recording_error": str(exc)}
    if record:
        shown = await asyncio.to_thread(recording_against_drawn, webm, recorded_at)
        drawn_lag, drawn_corr, drawn_gap = drawn_sync(patterns[0])
        recording = {
            "pattern_drawn_lag_ms": round(drawn_lag, 1),  # the known case as the page's log says it drew it
            "pattern_drawn_gap_ms": round(drawn_gap, 1),
            "recording_against_drawn_ms": round(shown[0], 1),  # the recording's picture against that log
            "recording_against_drawn_correlation": round(shown[1], 2),
            "pattern_lag_ms": round(known.envelope_lag_ms, 1),
            "pattern_correlation": round(known.envelope_correlation, 2),
            "recording_lag_ms": round(call.model_lag_ms, 1),
            "recording_correlation": round(call.model_correlation, 2),
            "recording_envelope_lag_ms": round(call.envelope_lag_ms, 1),
            "recording_frames": call.frames,
        }
    return {
        **recording,
        # where the browser's CPU went while the page played (share of one core, %)
        "browser_cpu": {name: round(share, 1) for name, _, share in used},
        "scales": scales,
        "mouth_to_ear_ms": s["mouth_to_ear_ms"],
        "display_fps": s["display_fps"],
        "av_sync_ms": s["av_sync_ms"],
        "fu_events": s["fu_events"],
        "output_latency_ms": s["output_latency_ms"],
        "face": s["face"],
        "face_buffer": s.get("face_buffer"),
        "drawing": s.get("drawing"),
        "underruns": s["jitter"]["underruns"] if s.get("jitter") else None,
        "jitter_target_ms": s["jitter"]["target_delay_ms"] if s.get("jitter") else None,
    }


async def browser_to_python(
    folder: Path, clip: Path, pw: object, webgl: str | None, extra: str = ""
) -> dict[str, object]:
    from lipsynch.client.measurement.sync_check import check_recording

    mp4, figures = folder / "peer.mp4", folder / "peer.json"
    async with RelayProcess(folder) as relay:
        token = relay.token_for("bench2")
        common = ["--server", relay.url, "--room", "bench2", "--token", token]
        analyst = await start("analyst", *common)
        party = await start(
            "call", *common, "--headless", "--record", str(mp4), "--stats", str(figures), "--party", "py"
        )
        browser = await launch_chromium(pw, fake_audio=clip, webgl=webgl)
        try:
            page = await browser.new_page()
            await page.goto(f"{relay.http}/?room=bench2&token={token}&name=tab{extra}")
            try:
                await wait_for(page, "s.state === 'in call' && s.sent_packets > 0", 90)
            except AssertionError as exc:
                raise AssertionError(f"{exc}\nthe Python party:\n{await stop(party)}") from None
            await asyncio.sleep(8.0)
            sent = await page.evaluate("window.lipsynch.probesSent()")
        finally:
            await browser.close()
        await finish(party, 150)
        await stop(analyst)
    report = json.loads(figures.read_text())
    check = check_recording(mp4)
    spoken = await asyncio.to_thread(spoken_part, mp4)
    playout = report.get("playout", {})
    return {
        **spoken,
        # why its picture stands still: frames its render process did not draw in time, FUs shown late
        "frames_shown": playout.get("frames_shown"),
        "frames_repeated": playout.get("frames_repeated"),
        "late_fu_share": playout.get("late_fu_share"),
        "render_p95_ms": report.get("stages_ms", {}).get("render", {}).get("p95"),
        "probes": probe_figures(report, sent),
        "mouth_to_ear_ms": report["mouth_to_ear_ms"],
        "display_fps": report.get("display_fps"),
        "av_sync_ms": report["av_sync_ms"],
        "fu": report["fu"]["emit_latency_ms"],
        "recording_lag_ms": round(check.model_lag_ms, 1),
        "recording_correlation": round(check.model_correlation, 2),
    }


#: A still picture for this long while the sound's model moves: no new FU reached the face.
HELD_S = 0.5


def spoken_part(mp4: Path) -> dict[str, object]:
    """The Python party's recording of the page up to its last sound: the page leaves the call first,
    and the face then holds the last FU it was sent (its mouth often open) over silence until the
    recording ends, about 6 s of 14; and how long the picture stood still while the sound's model moved
    (on a starved machine the Python party's render process draws few frames and FUs show late)."""
    import numpy as np

    from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
    from lipsynch.client.measurement.sync_check import audio_envelope, best_lag, model_opening, scan_mp4

    openings, fps, audio, rate = scan_mp4(mp4, mouth_opening_px)
    opening = np.array(openings, dtype=np.float64)
    envelope = audio_envelope(audio, rate, fps, len(opening))
    loud = np.nonzero(envelope > 0.05 * envelope.max())[0]
    end = int(loud[-1]) + 1 if loud.size else len(opening)
    model = model_opening(audio, rate, fps, len(opening))[:end]
    lag, corr = best_lag(opening[:end], model, fps, 0.3)
    still = np.concatenate([[False], np.abs(np.diff(opening[:end])) < 0.5])
    held, run = 0, 0
    for k in range(end):  # runs of a still picture at least HELD_S long in which the model moved
        run = run + 1 if still[k] else 0
        if run == round(HELD_S * fps) and np.ptp(model[k - run : k + 1]) > 1:
            held += run
        elif run > round(HELD_S * fps) and np.ptp(model[k - run : k + 1]) > 1:
            held += 1
    return {
        "spoken_s": round(end / fps, 2),
        "recorded_s": round(len(opening) / fps, 2),
        "spoken_lag_ms": round(float(lag) * 1000, 1),
        "spoken_correlation": round(float(corr), 2),
        "held_still_s": round(held / fps, 2),
    }


def first_load_bytes() -> int:
    from lipsynch.server.web import static_files

    root = Path(static_files.__file__).parent / "static"
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) + len(static_files.inventory())


async def run(
    clip: Path,
    webgl: str | None = None,
    scale: float | None = None,
    record: bool = True,
    directions: tuple[str, ...] = ("down", "up"),
    keep: Path | None = None,
    lod: float | None = None,
) -> dict[str, object]:
    from playwright.async_api import async_playwright

    results: dict[str, object] = {"first_load_bytes": first_load_bytes()}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        async with async_playwright() as pw:
            extra = (f"&scale={scale}" if scale else "") + (f"&lod={lod}" if lod is not None else "")
            if "down" in directions:
                results["python_to_browser"] = await python_to_browser(folder, clip, pw, webgl, extra, record)
            if "up" in directions:
                results["browser_to_python"] = await browser_to_python(folder, clip, pw, webgl, extra)
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            for name in ("page.webm", "peer.mp4", "peer.json"):
                if (folder / name).exists():
                    shutil.copy(folder / name, keep / name)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--clip", type=Path, default=CLIP, help="the recording both parties send")
    parser.add_argument(
        "--webgl",
        choices=("mesa", "swiftshader"),
        default=None,
        help="WebGL backend (default: tests/browser.py's, mesa unless LIPSYNCH_WEBGL says)",
    )
    parser.add_argument(
        "--lod",
        type=float,
        default=None,
        metavar="PIXELS",
        help="the page's coarser mesh: merge vertices within PIXELS (0: the whole mesh; default: the page's)",
    )
    parser.add_argument(
        "--scale",
        type=float,
        default=None,
        help="the face's drawing buffer over its on-screen size (default: the page's choice)",
    )
    parser.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the page (its recording takes some of the CPU)",
    )
    parser.add_argument(
        "--direction",
        choices=("both", "down", "up"),
        default="both",
        help="down: Python -> browser only; up: browser -> Python only",
    )
    parser.add_argument(
        "--keep",
        type=Path,
        metavar="DIR",
        help="keep the recordings (page.webm, peer.mp4) and the Python party's figures (peer.json) of the"
        " last run in DIR",
    )
    parser.add_argument("--runs", type=int, default=1, help="run the whole benchmark this many times")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    directions = ("down", "up") if args.direction == "both" else (args.direction,)
    runs = []
    print(
        f"{'run':>3} {'direction':<18} {'m2e p50':>8} {'m2e p95':>8} {'n':>4} {'fps':>6} "
        f"{'AV sync p95':>12} {'rec lag':>8} {'rec corr':>8} {'pattern':>8}"
    )
    for k in range(args.runs):
        results = asyncio.run(
            run(args.clip, args.webgl, args.scale, not args.no_record, directions, args.keep, args.lod)
        )
        runs.append(results)
        for name, key in (
            ("Python -> browser", "python_to_browser"),
            ("browser -> Python", "browser_to_python"),
        ):
            r = results.get(key)
            if r is None:
                continue
            m2e, sync = r["mouth_to_ear_ms"], r["av_sync_ms"]  # type: ignore[index]
            print(
                f"{k + 1:>3} {name:<18} {m2e['p50']!s:>8} {m2e['p95']!s:>8} {m2e['count']!s:>4} "
                f"{r['display_fps']!s:>6} {sync.get('p95_abs', sync.get('p95'))!s:>12} "  # type: ignore[index]
                f"{r.get('recording_lag_ms', '-')!s:>8} {r.get('recording_correlation', '-')!s:>8} "  # type: ignore[attr-defined]
                f"{r.get('pattern_lag_ms', '-')!s:>8}"
            )  # type: ignore[attr-defined]
        down = results.get("python_to_browser")
        if down and "recording_error" in down:
            print(f"    the page's recording not judged: {down['recording_error']}")  # type: ignore[index]
        if down:
            drawing = down.get("drawing") or {}  # type: ignore[attr-defined]
            print(
                f"    the page drew into {down['face_buffer']} (default {drawing.get('full_buffer')}), "  # type: ignore[index]
                f"frames at each size {drawing.get('frames_at')}, {drawing.get('changes')} changes; "
                f"{down['underruns']} underruns, jitter buffer target {down['jitter_target_ms']} ms"  # type: ignore[index]
            )
            print(f"    {frame_cpu(down)}")  # type: ignore[arg-type]
            print(f"    its drawn size every 0.5 s as it played: {' '.join(map(str, down['scales']))}")  # type: ignore[index]
            if "pattern_drawn_lag_ms" in down:
                print(
                    f"    the known case as the page drew it: {down['pattern_drawn_lag_ms']} ms (longest gap "
                    f"{down['pattern_drawn_gap_ms']} ms); the recording's picture against the page's log of "
                    f"its frames {down['recording_against_drawn_ms']} ms "
                    f"(correlation {down['recording_against_drawn_correlation']})"
                )
        up = results.get("browser_to_python")
        if up and "spoken_s" in up:
            u: dict[str, object] = up  # type: ignore[assignment]
            print(
                f"    the Python party's recording while the page spoke ({u['spoken_s']} s of "
                f"{u['recorded_s']}): picture lag {u['spoken_lag_ms']} ms (correlation "
                f"{u['spoken_correlation']}); the picture "
                f"stood still for {u['held_still_s']} s of it while the sound's model moved (no new FU shown "
                f"for {HELD_S} s or more); its frames drawn {u['frames_shown']}, repeated "
                f"{u['frames_repeated']}, render p95 {u['render_p95_ms']} ms, FUs shown late "
                f"{u['late_fu_share']}"
            )
        probes = results.get("browser_to_python", {}).get("probes")  # type: ignore[attr-defined]
        if probes:
            print(
                f"    the page's probes at the Python party: {probes['count']} (of {probes['sent']} sent, "
                f"{probes['distinct_captures']} capture stamps), mouth-to-ear p5 {probes['p5']} p50 "
                f"{probes['p50']} p95 {probes['p95']} max {probes['max']} ms, {probes['distinct']} "
                f"distinct values; capture stamps against the sample clock p5/p95 "
                f"{probes['capture_vs_samples_ms']} ms; sent after capture p50/p95 "
                f"{probes['send_after_capture_ms']} ms"
            )
            points = ", ".join(f"{m:.1f}: {v:.1f}" for m, v in probes["timeline"])
            print(f"    timeline (media s: ms): {points}")
    print("rec lag: the picture's lag behind the sound (ms, + late) from a recording of what was shown and")
    print("played (Python -> browser: the page's WebM; browser -> Python: the Python party's MP4);")
    print("pattern: the same measure of the page's known case (tones, the mouth open while each is heard),")
    print("the method's own error")
    down = runs[-1].get("python_to_browser")
    if down:
        print(f"face drawn by {down['face']} into {down.get('face_buffer')}")  # type: ignore[index,union-attr]
    print(f"first load: {runs[-1]['first_load_bytes'] / 1024:.0f} KiB (every static file)")  # type: ignore[operator]
    if args.json:
        Path(args.json).write_text(json.dumps(runs if args.runs > 1 else runs[0], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
