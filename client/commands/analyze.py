"""Stream a recording through the phoneme analysis and print the FUs it finds.

  lipsynch analyze tests/data/librivox/sense_and_sensibility_01_austen_64kb-0870.wav
  lipsynch analyze speech.wav --json          # one JSON object per final FU
  lipsynch analyze speech.wav --realtime      # paced like a microphone

Each final FU has its start and end in media seconds and `emitted_at`, the
media time of the newest analysed sample when the FU was first emitted (its
streaming latency is emitted_at - start). The analysis runs in a worker
thread exactly as in a call; --offline decodes the whole file at once
instead, for comparison. Any audio FFmpeg reads is accepted and converted
to 16 kHz mono.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from dataclasses import replace

from lipsynch.client.analysis.frontend import MEASURED
from lipsynch.client.analysis.offline import analyze_offline
from lipsynch.client.analysis.streaming import LIVE_CALL, AnalyzerConfig
from lipsynch.client.analysis.track import is_retired
from lipsynch.client.analysis.worker import AnalysisWorker
from lipsynch.client.audio.sources import FileAudioSource
from lipsynch.client.measurement.evaluation import stream_events
from lipsynch.client.measurement.scores import emit_latencies
from lipsynch.client.receiver.latency import percentile
from lipsynch.common.events import FuEvent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file", metavar="FILE", help="a recording (WAV, FLAC, MP3, ...; converted to 16 kHz mono)"
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help='one JSON object per final FU: {"fu", "start", "end", "emitted_at"}',
    )
    parser.add_argument("--realtime", action="store_true", help="feed the audio at the pace of real time")
    parser.add_argument(
        "--search",
        choices=("model", "words", "allphone"),
        default="model",
        help="model: the trained recogniser, what a call's sender streams (default); "
        "words: PocketSphinx's allphone search for early FUs, word decoding + "
        "alignment to settle them (the closest to the truth, seconds behind the "
        "voice); allphone: the phone search alone",
    )
    parser.add_argument(
        "--words",
        choices=("whisper", "pocketsphinx"),
        default="whisper",
        help="where the settling pass gets its words (default whisper)",
    )
    parser.add_argument(
        "--offline",
        action="store_true",
        help="decode the whole file at once instead (the recogniser: the same as streaming)",
    )
    parser.add_argument(
        "--events",
        action="store_true",
        help="print every event as it is emitted (new FUs and revisions) instead",
    )


def final_fus(events: list[FuEvent]) -> list[dict[str, object]]:
    """One row per final FU (retired occurrences left out), in time order."""
    first: dict[int, float] = {}
    latest: dict[int, FuEvent] = {}
    for ev in events:
        if ev.emitted_at is not None:
            first.setdefault(ev.seq, ev.emitted_at)
        if ev.seq not in latest or ev.revision >= latest[ev.seq].revision:
            latest[ev.seq] = ev
    rows: list[dict[str, object]] = []
    ordered = [ev for ev in sorted(latest.values(), key=lambda e: (e.start, e.seq)) if not is_retired(ev)]
    for i, ev in enumerate(ordered):
        # FUs are contiguous: one without an end (the recogniser's) ends where the next begins
        end = ev.end if ev.end is not None else (ordered[i + 1].start if i + 1 < len(ordered) else None)
        rows.append(
            {
                "fu": ev.fu,
                "start": round(ev.start, 3),
                "end": None if end is None else round(end, 3),
                "emitted_at": round(first.get(ev.seq, ev.start), 3),
            }
        )
    return rows


async def _stream(
    source: FileAudioSource, config: AnalyzerConfig, show_progress: bool, on_event: object = None
) -> list[FuEvent]:
    worker = AnalysisWorker(config=config)
    events: list[FuEvent] = []

    async def read() -> None:
        async for ev in worker:
            events.append(ev)
            if callable(on_event):
                on_event(ev)

    reader = asyncio.create_task(read())
    last_shown = -1.0
    async for block in source:
        await worker.put(block)
        if show_progress and block.end - last_shown >= 1.0:
            last_shown = block.end
            print(
                f"\ranalysing {block.end:6.1f} / {source.duration:.1f} s", end="", file=sys.stderr, flush=True
            )
    await worker.close()
    await reader
    if show_progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr, flush=True)
    return events


def _print_event(ev: FuEvent) -> None:
    print(
        json.dumps(
            {
                "seq": ev.seq,
                "revision": ev.revision,
                "fu": ev.fu,
                "start": ev.start,
                "end": ev.end,
                "emitted_at": ev.emitted_at,
            }
        ),
        flush=True,
    )


def run(args: argparse.Namespace) -> int:
    config = AnalyzerConfig(search=args.search, frontend=MEASURED)
    config = replace(config, settings=replace(config.settings, words=args.words))
    if args.search == "model":
        config = LIVE_CALL
    source = FileAudioSource(args.file, realtime=args.realtime)
    if args.offline and args.search == "model":
        events, _ = stream_events(source.samples, config)
    elif args.offline:
        events = analyze_offline(source.samples, search=args.search, settings=config.settings)
    else:
        events = asyncio.run(
            _stream(
                source, config, sys.stderr.isatty() and not args.events, _print_event if args.events else None
            )
        )
    if args.events:
        return 0
    rows = final_fus(events)
    if args.json:
        for row in rows:
            print(json.dumps(row))
        return 0
    print(f"{'fu':<5} {'start':>8} {'end':>8} {'emitted':>8} {'latency':>8}")
    for row in rows:
        start, end, emitted = row["start"], row["end"], row["emitted_at"]
        assert isinstance(start, float) and isinstance(emitted, float)
        end_s = f"{end:8.3f}" if isinstance(end, float) else f"{'-':>8}"
        print(f"{row['fu']!s:<5} {start:8.3f} {end_s} {emitted:8.3f} {1000 * (emitted - start):6.0f}ms")
    lat = emit_latencies(events)
    mode = "offline" if args.offline else "streaming"
    print(
        f"{len(rows)} FUs over {source.duration:.2f} s ({mode}, {args.search}); "
        f"emit latency p50 {1000 * percentile(lat, 50):.0f} ms, p95 {1000 * percentile(lat, 95):.0f} ms"
    )
    return 0
