"""Sender, simulated network and receiver in one process, faster than real time.

  lipsynch simulate --audio tests/data/librivox/ID.wav --jitter-ms 60 --drift-ppm 1000 --json

The recording is analysed into FU events (the real streaming analysis as a
live call runs it, or with --search words with the settling pass, or with
--fu-source reference the clip's *.phone.json alignment emitted with a
modelled emit latency) and Opus-encoded in 20 ms packets; both cross a link
with the given jitter (95th percentile of the delay above --base-delay-ms,
exponentially distributed), loss and sender clock drift; the receiver's
jitter buffer, look-ahead scheduler and a virtual audio clock play it out.

It reports the chosen playout delay, mouth-to-ear delay (capture to audio
out, no device buffers), the visual lag (the shift that best aligns the jaw
shown with the jaw shown when every event is known in advance; positive =
picture late), the jaw RMSE against that ideal (the analysis's own final
answer: with --search words the settled one), the face as shown against
the clip's reference alignment when it has one (jaw and lip RMSE: first
guesses, late revisions and all), the share of FUs that
came too late for the look-ahead, and audio underruns once playout has
started.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lipsynch.common.errors import InvalidInput

FIELDS = [
    ("playout_delay_ms", "playout delay chosen", "ms"),
    ("audio_target_delay_ms", "audio buffer target (from arrival)", "ms"),
    ("mouth_to_ear_p50_ms", "mouth-to-ear p50", "ms"),
    ("mouth_to_ear_p95_ms", "mouth-to-ear p95", "ms"),
    ("mouth_to_ear_p99_ms", "mouth-to-ear p99", "ms"),
    ("visual_lag_ms", "visual lag (+ = picture late)", "ms"),
    ("pose_rmse_deg", "jaw RMSE vs its own final FUs", "deg"),
    ("shown_jaw_rmse_vs_reference", "shown jaw RMSE vs reference", "deg"),
    ("shown_lip_rmse_vs_reference", "shown lip RMSE vs reference", ""),
    ("late_fu_share", "FUs too late for look-ahead", ""),
    ("very_late_fu_share", "FUs later than their own start", ""),
    ("underruns", "underruns after start", ""),
    ("concealed", "concealed frames", ""),
    ("skipped", "frames skipped (drift, delay)", ""),
    ("stretched", "frames stretched (delay growth)", ""),
    ("audio_kbps", "Opus bitrate", "kbit/s"),
    ("sim_seconds", "simulation time", "s"),
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--audio",
        required=True,
        metavar="FILE",
        help="a speech recording (16 kHz mono WAV, or what the sender's file reader takes)",
    )
    parser.add_argument(
        "--fu-source",
        choices=("auto", "analysis", "reference"),
        default="auto",
        help="where FU events come from: the streaming analysis, or the clip's reference "
        "alignment (FILE's .phone.json) with a modelled emit latency; auto = analysis "
        "when installed, else reference",
    )
    parser.add_argument(
        "--search",
        choices=("call", "words"),
        default="call",
        help="the analysis: call (what a live call sends: the trained recogniser; default) "
        "or words (PocketSphinx's first guesses settled by word decoding, whose "
        "corrections come a second or more behind the voice)",
    )
    parser.add_argument(
        "--reference",
        metavar="PATH",
        help="alignment for --fu-source reference (default: next to FILE, ID.phone.json)",
    )
    parser.add_argument(
        "--emit-lag-ms",
        type=float,
        default=60.0,
        metavar="MS",
        help="reference source: analysis lag after an FU's identity is stable (default 60)",
    )
    parser.add_argument(
        "--jitter-ms",
        type=float,
        default=0.0,
        metavar="J",
        help="95th percentile of the network delay above the base (default 0)",
    )
    parser.add_argument(
        "--base-delay-ms",
        type=float,
        default=20.0,
        metavar="MS",
        help="smallest one-way network delay (default 20)",
    )
    parser.add_argument(
        "--loss", type=float, default=0.0, metavar="P", help="probability that a message is lost (default 0)"
    )
    parser.add_argument(
        "--drift-ppm",
        type=float,
        default=0.0,
        metavar="D",
        help="the sender's clock runs D ppm fast (negative: slow) against the receiver's",
    )
    parser.add_argument(
        "--ordered",
        action="store_true",
        help="no message overtakes another (one websocket); default: independent delays",
    )
    parser.add_argument("--fps", type=float, default=30.0, help="face frame rate R of eq. 1 (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the link's randomness (default 0)")
    parser.add_argument("--out-wav", metavar="PATH", help="write the audio the receiver played")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def _check(args: argparse.Namespace) -> None:
    if not 0.0 <= args.loss < 1.0:
        raise InvalidInput(f"--loss must be within [0, 1), got {args.loss}")
    if args.jitter_ms < 0 or args.base_delay_ms < 0:
        raise InvalidInput("--jitter-ms and --base-delay-ms must be >= 0")
    if abs(args.drift_ppm) > 100000:
        raise InvalidInput(f"--drift-ppm {args.drift_ppm} is not a clock drift (|D| <= 100000)")
    if args.fps <= 0:
        raise InvalidInput(f"--fps must be positive, got {args.fps}")


def run(args: argparse.Namespace) -> int:
    from lipsynch.client.measurement import simulate as sim

    _check(args)
    samples = sim.read_audio(args.audio)
    choice = args.fu_source
    if choice == "auto":
        choice = "analysis" if sim.AnalyzerFuSource.available() else "reference"
    source: sim.FuSource
    if choice == "analysis":
        if not sim.AnalyzerFuSource.available():
            raise InvalidInput("the streaming analysis is not installed here; use --fu-source reference")
        source = sim.AnalyzerFuSource(search=args.search)
    else:
        spans = sim.load_reference_spans(args.reference or sim.reference_for(args.audio))
        source = sim.ReferenceFuSource(spans, lag=args.emit_lag_ms / 1000)
    config = sim.SimulationConfig(
        jitter=args.jitter_ms / 1000,
        loss=args.loss,
        drift_ppm=args.drift_ppm,
        seed=args.seed,
        base_delay=args.base_delay_ms / 1000,
        ordered=args.ordered,
        fps=args.fps,
    )
    written: list[np.ndarray] = []
    on_audio = (lambda item, pcm: written.append(pcm)) if args.out_wav else None

    def progress(share: float) -> None:
        if sys.stderr.isatty():
            print(f"\rsimulating {share:5.0%}", end="", file=sys.stderr, flush=True)

    if sys.stderr.isatty():
        print(f"analysing {args.audio} ({source.name}) ...", end="", file=sys.stderr, flush=True)
    recorded = sim.RecordedFuSource.of(source, samples)
    reference_path = Path(args.reference) if args.reference else sim.reference_for(args.audio)
    reference = sim.load_reference_spans(reference_path) if reference_path.exists() else None
    result = sim.simulate(
        samples,
        recorded,
        config,
        audio_name=str(args.audio),
        on_audio=on_audio,
        progress=progress,
        reference=reference,
    )
    if sys.stderr.isatty():
        print("\r" + " " * 72 + "\r", end="", file=sys.stderr)
    if args.out_wav:
        sim.write_wav(args.out_wav, written)
    data = result.as_dict()
    if data["fu_source"] == "analysis":
        data["search"] = args.search
    if args.json:
        print(json.dumps(data))
        return 0
    source_name = f"analysis ({args.search})" if data["fu_source"] == "analysis" else data["fu_source"]
    print(
        f"{args.audio}: {data['duration_s']:.1f} s, FUs from {source_name}, "
        f"jitter {args.jitter_ms:g} ms, loss {args.loss:g}, drift {args.drift_ppm:+g} ppm"
    )
    for key, title, unit in FIELDS:
        value = data[key]
        text = f"{value:.3f}" if isinstance(value, float) else ("-" if value is None else str(value))
        print(f"  {title:<38} {text:>9} {unit}")
    stages = data["extra"].get("mouth_to_ear_stages_ms", {})
    if stages:
        parts = ", ".join(
            f"{name.replace('_', ' ')} {v['p50']:.0f}/{v['p95']:.0f}" for name, v in stages.items()
        )
        print(f"  mouth-to-ear stages p50/p95 (ms): {parts}")
    return 0
