"""Real-time factor of the page's recogniser (server/web/static/js/recogniser.js) beside the Python one.

    .venv/bin/python scripts/bench_web_recogniser.py [--seconds 20] [--json out.json]

Serves server/web/static/ on 127.0.0.1 and, in the system's headless Chromium, runs the exported
recogniser (server/web/static/recogniser/) on a LibriVox clip (looped to --seconds) in 20 ms blocks as
the page's worker does: the features, the network and the decoder timed apart, then the whole
`NetAnalyzer`. The same for Python's `NetAnalyzer` (its thread CPU time) on the same samples. Prints
milliseconds per second of audio and the real-time factor (one core); other jobs on the machine
inflate the browser's wall-clock figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from lipsynch.client.analysis.net_analyzer import NetAnalyzer  # noqa: E402
from lipsynch.client.audio.blocks import AudioBlock  # noqa: E402
from lipsynch.client.audio.files import read_audio_file  # noqa: E402
from tests.browser import launch_chromium  # noqa: E402
from tests.static_server import serve_static  # noqa: E402

CLIP = REPO / "tests" / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0870.wav"

#: Evaluated in the page: the parts, then the whole analysis, on `samples` in 20 ms blocks.
BENCH_JS = """async (samples) => {
  const rec = await import(new URL("/js/recogniser.js", location.href).href);
  const { description, floats } = await rec.fetchRecogniser(new URL("/recogniser/", location.href));
  const model = new rec.RecogniserModel(description, floats);
  const pcm = Int16Array.from(samples);
  const features = new rec.LogMelStream(new rec.MelBank(model.features));
  let t = performance.now();
  const frames = [];
  for (let s = 0; s < pcm.length; s += 320) frames.push(...features.feed(pcm.subarray(s, s + 320)));
  const featuresMs = performance.now() - t;
  const net = new rec.NetStream(model);
  t = performance.now();
  const rows = frames.map((f) => net.step(f));
  const netMs = performance.now() - t;
  const decoder = new rec.FixedLagDecoder(model);
  t = performance.now();
  for (const row of rows) decoder.feed(row);
  const decoderMs = performance.now() - t;
  const analyzer = new rec.NetAnalyzer(model);
  t = performance.now();
  let events = 0;
  for (let s = 0; s < pcm.length; s += 320) events += analyzer.feed(pcm.subarray(s, s + 320), s).length;
  const wholeMs = performance.now() - t;
  return { seconds: pcm.length / 16000, featuresMs, netMs, decoderMs, wholeMs, events,
           channels: model.net.channels, layers: model.net.dilations.length + 2 };
}"""


def python_figures(samples: np.ndarray) -> dict[str, Any]:
    analyzer = NetAnalyzer()
    events = 0
    t0 = time.perf_counter()
    for s in range(0, len(samples), 320):
        events += len(analyzer.feed(AudioBlock(samples[s : s + 320], s)))
    wall = time.perf_counter() - t0
    return {"seconds": len(samples) / 16000, "cpu_s": analyzer.cpu_seconds, "wall_s": wall, "events": events}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds of audio (the clip looped)")
    parser.add_argument("--json", type=Path, help="write the figures here too")
    args = parser.parse_args()
    clip = read_audio_file(CLIP)
    samples = np.resize(clip, int(args.seconds * 16000))
    from playwright.sync_api import sync_playwright

    with serve_static() as base, sync_playwright() as pw:
        context = launch_chromium(pw)
        try:
            page = context.new_page()
            page.goto(base + "face/test.html")
            page.evaluate(BENCH_JS, samples[:16000].tolist())  # warm-up: the JIT's first pass
            js = page.evaluate(BENCH_JS, samples.tolist())
        finally:
            context.close()
    py = python_figures(samples)
    per_s = 1 / js["seconds"]
    rows = [
        ("chromium: features", js["featuresMs"] * per_s),
        ("chromium: network", js["netMs"] * per_s),
        ("chromium: decoder", js["decoderMs"] * per_s),
        ("chromium: NetAnalyzer (wall)", js["wholeMs"] * per_s),
        ("python: NetAnalyzer (thread CPU)", 1000 * py["cpu_s"] / py["seconds"]),
    ]
    stale = "" if js["events"] == py["events"] else " (a stale export? see client/training/web_model.py)"
    print(
        f"{js['seconds']:.0f} s of audio, {js['channels']} channels, {js['layers']} layers; "
        f"{js['events']} FU events in the page, {py['events']} in Python{stale}"
    )
    print(f"{'':34} {'ms per s':>9} {'RTF':>7}")
    for name, ms in rows:
        print(f"{name:34} {ms:9.1f} {ms / 1000:7.3f}")
    if args.json:
        args.json.write_text(
            json.dumps(
                {"chromium": js, "python": py, "table": {name: round(ms, 2) for name, ms in rows}}, indent=1
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
