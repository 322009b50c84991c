"""Receiver benchmark: every bundled clip through `simulate` over a set of links.

  .venv/bin/python scripts/bench_receiver.py [--clips DIR] [--sources reference,analysis] [--json PATH]

For each clip and FU source (the streaming analysis, or the reference
alignment with a modelled emit latency) the analysis runs once and its
emissions are replayed over each link: a quiet one, the target one (60 ms
jitter, +1000 ppm drift), a slow sender (-1000 ppm), a lossy one and the
target one as a single ordered stream (one websocket: head-of-line blocking). Prints
one row per run and the worst case per link against the targets
(mouth-to-ear p95 <= 250 ms, |visual lag| <= 33 ms, no underruns).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

LINKS = {
    "quiet": dict(jitter=0.0, drift_ppm=0.0),
    "j60+1000ppm": dict(jitter=0.06, drift_ppm=1000.0),
    "j60-1000ppm": dict(jitter=0.06, drift_ppm=-1000.0),
    "j30 loss5%": dict(jitter=0.03, loss=0.05, seed=1),
    "j60 ordered": dict(jitter=0.06, drift_ppm=1000.0, ordered=True),
}
COLUMNS = [
    ("playout_delay_ms", "P ms", "{:6.0f}"),
    ("mouth_to_ear_p50_ms", "m2e50", "{:6.0f}"),
    ("mouth_to_ear_p95_ms", "m2e95", "{:6.0f}"),
    ("visual_lag_ms", "lag ms", "{:6.0f}"),
    ("pose_rmse_deg", "rmse", "{:6.2f}"),
    ("late_fu_share", "late", "{:5.2f}"),
    ("very_late_fu_share", "vlate", "{:5.2f}"),
    ("underruns", "under", "{:5d}"),
    ("concealed", "conc", "{:5d}"),
    ("skipped", "skip", "{:4d}"),
    ("stretched", "strch", "{:5d}"),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--clips",
        type=Path,
        default=REPO / "tests" / "data" / "librivox",
        help="folder of ID.wav + ID.phone.json (default: the bundled clips)",
    )
    parser.add_argument("--sources", default="reference,analysis", help="FU sources to run (comma list)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write every row as JSON")
    args = parser.parse_args(argv)

    from lipsynch.client.measurement import simulate as sim

    clips = sorted(args.clips.glob("*.wav"))
    if not clips:
        print(f"no *.wav in {args.clips}", file=sys.stderr)
        return 1
    sources = [s.strip() for s in args.sources.split(",") if s.strip()]
    if "analysis" in sources and not sim.AnalyzerFuSource.available():
        print("the streaming analysis is not installed: skipping it", file=sys.stderr)
        sources.remove("analysis")
    rows: list[dict[str, object]] = []
    header = f"{'clip':<6} {'source':<9} {'link':<12} " + " ".join(
        f"{title:>{len(fmt.format(0))}}" for _, title, fmt in COLUMNS
    )
    print(header)
    for clip in clips:
        samples = sim.read_audio(clip)
        for source_name in sources:
            print(f"  analysing {clip.stem} ({source_name}) ...", file=sys.stderr, flush=True)
            if source_name == "analysis":
                base: sim.FuSource = sim.AnalyzerFuSource()
            else:
                base = sim.ReferenceFuSource(sim.load_reference_spans(sim.reference_for(clip)))
            recorded = sim.RecordedFuSource.of(base, samples)
            for link, params in LINKS.items():
                result = sim.simulate(
                    samples,
                    recorded,
                    sim.SimulationConfig(**params),  # type: ignore[arg-type]
                    audio_name=clip.name,
                )
                row = result.as_dict() | {"clip": clip.stem, "link": link, "source": source_name}
                rows.append(row)
                cells = " ".join(fmt.format(row[key]) for key, _, fmt in COLUMNS)
                print(f"{clip.stem[-6:]:<6} {source_name:<9} {link:<12} {cells}", flush=True)
    print()
    print("worst case per source and link (targets: m2e95 <= 250 ms, |lag| <= 33 ms, underruns 0)")
    for source_name in sources:
        for link in LINKS:
            group = [r for r in rows if r["source"] == source_name and r["link"] == link]
            m2e = max(float(r["mouth_to_ear_p95_ms"]) for r in group)  # type: ignore[arg-type]
            lag = max(abs(float(r["visual_lag_ms"])) for r in group)  # type: ignore[arg-type]
            under = sum(int(r["underruns"]) for r in group)  # type: ignore[call-overload]
            rmse = sum(float(r["pose_rmse_deg"]) for r in group) / len(group)  # type: ignore[arg-type]
            delay = sum(float(r["playout_delay_ms"]) for r in group) / len(group)  # type: ignore[arg-type]
            ok = m2e <= 250 and lag <= 33 and under == 0
            print(
                f"  {source_name:<9} {link:<12} P mean {delay:5.0f} ms  m2e95 max {m2e:5.0f} ms  "
                f"|lag| max {lag:4.0f} ms  rmse mean {rmse:4.2f} deg  underruns {under}  "
                f"{'ok' if ok else 'MISSED'}"
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
