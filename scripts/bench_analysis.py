"""Measure the analysis searches over reference clips and print a table (--json PATH to save it).

  .venv/bin/python scripts/bench_analysis.py tests/data/librivox

Rows: offline allphone, offline words + alignment, and streaming variants
(allphone alone; allphone early + utterances settled by words/alignment,
with other pause, utterance-length and search-width settings). The default of `AnalyzerConfig` was chosen
from this table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lipsynch.client.analysis.evaluation import find_clips, score, stream_events, total
from lipsynch.client.analysis.offline import analyze_offline
from lipsynch.client.analysis.recognizer import SearchSettings
from lipsynch.client.analysis.streaming import AnalyzerConfig
from lipsynch.client.audio.files import read_audio_file

VARIANTS = {
    "stream allphone": AnalyzerConfig(search="allphone"),
    "stream allphone wip=0.65": AnalyzerConfig(search="allphone", settings=SearchSettings(allphone_wip=0.65)),
    "stream words (default)": AnalyzerConfig(),
    "stream words absorb=0": AnalyzerConfig(absorb_s=0.0),
    "stream words wip=0.65": AnalyzerConfig(settings=SearchSettings(allphone_wip=0.65)),
    "stream words wip=1000": AnalyzerConfig(settings=SearchSettings(allphone_wip=1000)),
    "stream words wip=1e5": AnalyzerConfig(settings=SearchSettings(allphone_wip=1e5)),
    "stream words pause=0.15": AnalyzerConfig(pause_s=0.15),
    "stream words maxhmmpf=30000": AnalyzerConfig(settings=SearchSettings(word_maxhmmpf=30000)),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", default=["tests/data/librivox"])
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    clips = find_clips(args.paths)
    audio = {c.name: read_audio_file(c.audio) for c in clips}
    rows = []
    for search in ("allphone", "words"):
        scores = []
        for c in clips:
            t0 = time.process_time()
            ev = analyze_offline(audio[c.name], search=search)
            scores.append(score(c.name, "offline", ev, c.reference, len(audio[c.name]) / 16000,
                                time.process_time() - t0))
        rows.append((f"offline {search}", total(scores)))
        print(f"done: offline {search}", file=sys.stderr, flush=True)
    for name, config in VARIANTS.items():
        scores = []
        for c in clips:
            ev, cpu = stream_events(audio[c.name], config)
            scores.append(score(c.name, "streaming", ev, c.reference, len(audio[c.name]) / 16000, cpu))
        rows.append((name, total(scores)))
        print(f"done: {name}", file=sys.stderr, flush=True)
    print(f"{'variant':<28} {'jaw°':>6} {'lip':>6} {'recall':>8} {'prec':>8} "
          f"{'p50ms':>6} {'p95ms':>6} {'RTF':>6} {'ev/s':>5}")
    for name, s in rows:
        p50 = f"{1000 * s.latency_p50:6.0f}" if s.latencies else f"{'-':>6}"
        p95 = f"{1000 * s.latency_p95:6.0f}" if s.latencies else f"{'-':>6}"
        print(f"{name:<28} {s.jaw_rmse:6.3f} {s.lip_rmse:6.3f} {s.closures_found:>4}/{s.closures:<3} "
              f"{s.closures_confirmed:>4}/{s.closures_analysed:<3} {p50} {p95} {s.rtf:6.3f} "
              f"{s.events / s.duration:5.0f}")
    if args.json:
        Path(args.json).write_text(json.dumps({n: s.as_json() for n, s in rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
