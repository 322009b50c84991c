"""Two browser tabs in one room, measured: each tab's figures and where the CPU goes.

    .venv/bin/python scripts/bench_web_tabs.py [--seconds 8] [--scale S] [--runs N] [--json out.json]

Both tabs are headless Chromium pages in windows of their own (both visible),
each with the LibriVox clip as its microphone (looped), through a relay on
127.0.0.1 with one analyst serving both. Once both are in the call and have
their peer's FUs, the CPU of every process (Chromium's by type: renderer,
GPU process, audio utility, browser; the analyst; the relay) is measured for
`--seconds`; then each tab's mouth-to-ear (its peer's probes over the whole
call), display rate and jitter-buffer figures.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from scripts.proc_cpu import CpuMeter, by_kind, chromium_pids  # noqa: E402
from tests.browser import launch_chromium_async as launch_chromium  # noqa: E402
from tests.web_support import CLIP, RelayProcess, start, stats, stop, two_windows, wait_for  # noqa: E402


async def two_tabs(
    folder: Path, seconds: float, extra: str, webgl: str | None, flags: tuple[str, ...] = ()
) -> dict[str, object]:
    from playwright.async_api import async_playwright

    async with RelayProcess(folder) as relay, async_playwright() as pw:
        token = relay.token_for("tabs")
        analyst = await start("analyst", "--server", relay.url, "--room", "tabs", "--token", token)
        before = set(chromium_pids())
        browser = await launch_chromium(pw, fake_audio=CLIP, webgl=webgl, extra_args=flags)
        try:
            pages = await two_windows(browser)
            for k, page in enumerate(pages):
                await page.goto(f"{relay.http}/?room=tabs&token={token}&name=tab{k}{extra}")
            for page in pages:
                await wait_for(page, "s.state === 'in call' && s.audio_packets > 100", 60)
            for page in pages:
                await wait_for(page, "s.fu_events >= 20", 60)
            roots = [p for p in chromium_pids() if p not in before]
            assert relay.proc is not None
            meter = CpuMeter([*roots, analyst.pid, relay.proc.pid])
            meter.start()
            loop = asyncio.get_running_loop()
            t0 = loop.time()
            await asyncio.sleep(seconds)
            used = meter.stop()
            elapsed = loop.time() - t0
            tabs = [await stats(page) for page in pages]
        finally:
            await browser.close()
            await stop(analyst)
    load = os.getloadavg()[0]
    return {
        "seconds": round(elapsed, 2),
        "load_average": round(load, 2),
        "cpu_percent_of_a_core": [
            {"kind": name, "processes": n, "percent": round(pct, 1)}
            for name, n, pct in by_kind(used, elapsed)
        ],
        "tabs": [
            {
                "mouth_to_ear_ms": s["mouth_to_ear_ms"],
                "display_fps": s["display_fps"],
                "animation_fps": s.get("animation_fps"),
                "av_sync_ms": s["av_sync_ms"],
                "fu_events": s["fu_events"],
                "face_buffer": s.get("face_buffer"),
                "jitter": s.get("jitter"),
                "playout_delay_ms": s.get("playout_delay_ms"),
            }
            for s in tabs
        ],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=8.0, help="how long the CPU is measured")
    parser.add_argument("--scale", type=float, default=None, help="the face's drawing scale (?scale=)")
    parser.add_argument("--webgl", choices=("mesa", "swiftshader"), default=None)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument(
        "--chromium-flag",
        action="append",
        default=[],
        metavar="FLAG",
        help="one more Chromium command-line flag (repeatable), to try another drawing path",
    )
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    extra = f"&scale={args.scale}" if args.scale else ""
    runs = []
    for k in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            r = asyncio.run(two_tabs(Path(tmp), args.seconds, extra, args.webgl, tuple(args.chromium_flag)))
        runs.append(r)
        print(f"run {k + 1}: {r['seconds']} s measured, load average {r['load_average']}")
        print(
            f"  {'tab':<5} {'m2e p50':>8} {'m2e p95':>8} {'n':>4} {'fps':>6} {'rAF/s':>6} {'AV p95':>7} "
            f"{'underruns':>9} {'delay':>6} {'buffer':>10}"
        )
        for i, t in enumerate(r["tabs"]):  # type: ignore[attr-defined]
            m2e, jit = t["mouth_to_ear_ms"], t["jitter"] or {}
            print(
                f"  {i:<5} {m2e['p50']!s:>8} {m2e['p95']!s:>8} {m2e['count']!s:>4} "
                f"{t['display_fps']!s:>6} {t['animation_fps']!s:>6} "
                f"{t['av_sync_ms'].get('p95_abs')!s:>7} {jit.get('underruns')!s:>9} "
                f"{t['playout_delay_ms']!s:>6} {t['face_buffer']!s:>10}"
            )
        print(f"  {'process kind':<36} {'n':>3} {'% of a core':>12}")
        total = 0.0
        for row in r["cpu_percent_of_a_core"]:  # type: ignore[attr-defined]
            total += row["percent"]
            print(f"  {row['kind']:<36} {row['processes']:>3} {row['percent']:>12.1f}")
        print(f"  {'all':<36} {'':>3} {total:>12.1f}  (the machine has {os.cpu_count()} cores)")
    if args.json:
        Path(args.json).write_text(json.dumps(runs if args.runs > 1 else runs[0], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
