"""Score the phoneme analysis against reference alignments (docs/design.md section 5.1).

  lipsynch eval tests/data/librivox
  lipsynch eval clips/ other.wav --json scores.json
  lipsynch eval tests/data/librivox --snr 10 --noise babble
  lipsynch eval labels/ --audio SPEECH/speechocean762 --audio SPEECH/librispeech --speakers test --search call

PATHS are folders of `ID.wav` + `ID.phone.json` pairs, or single files. Per
clip, and pooled over all of them, for streaming and for whole-file
(offline) decoding: jaw RMSE (degrees) and lip RMSE between the face driven
by the analysis and by the reference, closure recall and precision (p, b, m
of 30 ms or more, 40 ms tolerance), emit latency p50/p95 (streaming only)
and the real-time factor (analysis CPU seconds per second of audio).
Streaming rows also score the face *as shown*: the events replayed in the
order and at the times they were emitted through a receiver's scheduler
(first guesses, late revisions and all), against the reference (shown jaw,
lip), its jaw against the settled answer (vs settled), and the share of
the reference's open vowels that it showed closed (v.closed).
Pooled per speaker as well (a folder's speakers.tsv, columns clip, speaker,
labels, names them; without one, each folder is one speaker), and per source
of the references when there are several (labels: e.g. pocketsphinx, human).
--snr DB mixes seeded noise into every clip first (--noise white, pink, fan,
keyboard, babble made from the clips' own speech played backwards, or a
recording FILE; --seed picks the noise). --words pocketsphinx scores the
settling pass with PocketSphinx's own words instead of Whisper's, and
--no-front-end without the voice-activity gate (both: the analysis as it
was before either). --search call scores what a live call sends: no
settling pass (its corrections would reach a viewer only after the face
was shown), so its shown columns are what a call's peer sees.
--json prints JSON instead of the table, --json PATH writes it to PATH too.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path

from lipsynch.client.analysis.frontend import MEASURED, FrontEndConfig
from lipsynch.client.analysis.streaming import LIVE_CALL, AnalyzerConfig
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.measurement.evaluation import (
    Clip,
    ClipScore,
    NoiseSpec,
    evaluate,
    find_clips,
    speaker_totals,
)
from lipsynch.client.measurement.noise import NOISE_KINDS
from lipsynch.common.errors import InvalidInput


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "paths", nargs="+", metavar="PATH", help="folders or files with *.phone.json beside them"
    )
    parser.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="PATH",
        help="JSON instead of the table (or, with PATH, written to PATH as well)",
    )
    parser.add_argument(
        "--audio",
        action="append",
        default=[],
        metavar="DIR",
        help="where recordings are when they are not beside their references (repeatable)",
    )
    parser.add_argument(
        "--speakers",
        metavar="SPLIT",
        help="score only the speakers of this split of the recogniser's committed list (train, dev or test)",
    )
    parser.add_argument(
        "--search",
        choices=("words", "allphone", "call", "model"),
        default="words",
        help="the analysis to score: words (the default: first guesses settled by word "
        "decoding, as `analyze` runs), allphone (the allphone search alone), or "
        "call (what a live call sends; see LIVE_CALL in client/analysis/streaming.py), "
        "or model (the trained recogniser)",
    )
    parser.add_argument("--no-offline", action="store_true", help="skip the whole-file decoding comparison")
    parser.add_argument(
        "--words",
        choices=("whisper", "pocketsphinx"),
        default="whisper",
        help="where the settling pass gets its words (default whisper; a live call has no settling pass)",
    )
    parser.add_argument(
        "--no-front-end",
        action="store_true",
        help="feed the recogniser the audio as it is (no voice-activity gate)",
    )
    parser.add_argument(
        "--snr",
        type=float,
        metavar="DB",
        help="mix noise into every clip at this SNR (dB, over its speech frames)",
    )
    parser.add_argument(
        "--noise",
        default="pink",
        metavar="KIND|FILE",
        help=f"the noise for --snr: {', '.join(NOISE_KINDS)} or an audio file (default pink)",
    )
    parser.add_argument("--seed", type=int, default=0, help="the noise's seed (default 0)")


def _ms(x: float) -> str:
    return f"{1000 * x:7.0f}" if math.isfinite(x) else f"{'-':>7}"


def _share(x: float) -> str:
    return f"{100 * x:7.1f}%" if math.isfinite(x) else f"{'-':>8}"


def _deg(x: float, width: int) -> str:
    return f"{x:{width}.3f}" if math.isfinite(x) else f"{'-':>{width}}"


def clips_of_split(clips: list[Clip], split: str) -> list[Clip]:
    """The clips whose speaker the committed split list puts in `split`."""
    from lipsynch.client.training.data import read_splits

    if split not in ("train", "dev", "test"):
        raise InvalidInput(f"--speakers {split}: one of train, dev, test")
    wanted = {f"{corpus}:{speaker}" for (corpus, speaker), s in read_splits().items() if s == split}
    return [c for c in clips if c.speaker in wanted]


def noise_spec(args: argparse.Namespace) -> NoiseSpec | None:
    if args.snr is None:
        return None
    if not math.isfinite(args.snr) or not -20 <= args.snr <= 80:
        raise InvalidInput(f"--snr {args.snr}: give a ratio between -20 and 80 dB")
    if args.noise in NOISE_KINDS:
        return NoiseSpec(args.snr, args.noise, seed=args.seed)
    path = Path(args.noise)
    if not path.exists():
        kinds = ", ".join(NOISE_KINDS)
        raise InvalidInput(f"--noise {args.noise}: neither a noise kind ({kinds}) nor a file")
    return NoiseSpec(args.snr, path.name, read_audio_file(path), seed=args.seed)


def table(scores: list[ClipScore]) -> str:
    head = (
        f"{'clip':<44} {'mode':<9} {'jaw°':>6} {'lip':>6} {'closures':>9} {'recall':>7} "
        f"{'prec':>6} {'p50 ms':>7} {'p95 ms':>7} {'RTF':>6} {'shown jaw°':>10} {'lip':>6} "
        f"{'vs settled':>10} {'v.closed':>8}"
    )
    lines = [head, "-" * len(head)]
    for s in scores:
        if s.name == "total" and s.mode == "streaming":
            lines.append("-" * len(head))
        prec = f"{100 * s.closure_precision:5.0f}%" if math.isfinite(s.closure_precision) else f"{'-':>6}"
        rec = f"{100 * s.closure_recall:6.0f}%" if math.isfinite(s.closure_recall) else f"{'-':>7}"
        lines.append(
            f"{s.name[-44:]:<44} {s.mode:<9} {s.jaw_rmse:6.3f} {s.lip_rmse:6.3f} "
            f"{s.closures_found:>4}/{s.closures:<4} {rec} {prec} {_ms(s.latency_p50)} "
            f"{_ms(s.latency_p95)} {s.rtf:6.3f} {_deg(s.shown_jaw_rmse, 10)} "
            f"{_deg(s.shown_lip_rmse, 6)} {_deg(s.shown_vs_settled_jaw_rmse, 10)} "
            f"{_share(s.vowels_closed_share)}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    clips = find_clips(args.paths, args.audio)
    if args.speakers:
        clips = clips_of_split(clips, args.speakers)
    if not clips:
        raise InvalidInput("no clips to score")

    def progress(i: int, n: int, name: str) -> None:
        print(f"[{i + 1}/{n}] {name}", file=sys.stderr, flush=True)

    noise = noise_spec(args)
    if args.search == "call":
        config = LIVE_CALL
    elif args.search == "model":
        config = AnalyzerConfig(search="model")
    else:
        config = AnalyzerConfig(search=args.search, frontend=MEASURED)
        config = replace(config, settings=replace(config.settings, words=args.words))
    if args.no_front_end:
        config = replace(config, frontend=FrontEndConfig(highpass_hz=0, vad_mode=-1))
    scores = evaluate(clips, config, offline=not args.no_offline, progress=progress, noise=noise)
    speakers = speaker_totals(scores)
    sources = speaker_totals(scores, by="labels")
    doc = {
        "search": args.search,
        "words": config.settings.words,
        "front_end": asdict(config.frontend),
        "clips": [s.as_json() for s in scores if s.name != "total"],
        "total": {s.mode: s.as_json() for s in scores if s.name == "total"},
        "speakers": [s.as_json() for s in speakers],
        "references": [s.as_json() for s in sources],
        "noise": None if noise is None else {"snr_db": noise.snr_db, "kind": noise.kind, "seed": noise.seed},
    }
    if args.json and args.json != "-":
        try:
            Path(args.json).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise InvalidInput(f"cannot write {args.json}: {exc.strerror or exc}") from None
    if args.json == "-":
        print(json.dumps(doc, indent=2))
    else:
        if noise is not None:
            print(f"noise: {noise.kind} at {noise.snr_db:g} dB SNR (seed {noise.seed})")
        print(table(scores))
        modes = 1 + any(s.mode == "offline" for s in scores)
        if len(speakers) > modes:
            print("\nper speaker")
            print(table(speakers))
            streaming = [s for s in speakers if s.mode == "streaming"]
            worst = max(streaming, key=lambda s: s.shown_jaw_rmse if math.isfinite(s.shown_jaw_rmse) else -1)
            print(
                f"worst speaker (shown jaw): {worst.name} {worst.shown_jaw_rmse:.3f} deg, closures "
                f"{worst.closures_found}/{worst.closures}"
            )
        if len(sources) > modes:
            print("\nper source of the reference labels (PocketSphinx's own aligner favours PocketSphinx)")
            print(table(sources))
    return 0
