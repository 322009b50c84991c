"""Measure the analysis searches over reference clips and print a table (--json PATH to save it).

  .venv/bin/python scripts/bench_analysis.py tests/data/librivox

Rows: offline allphone, offline words + alignment, and streaming variants
(allphone alone; allphone early + utterances settled by words/alignment,
with other pause, utterance-length and search-width settings). The default of `AnalyzerConfig` was chosen
from this table.

  .venv/bin/python scripts/bench_analysis.py --recogniser [--labels DIR --audio DIR ...] \
      [--analyses model allphone ...] [--conditions clean "babble 10" ...] [--json PATH]

The recogniser table: the trained recogniser beside the allphone search a
call used before (its first guesses), the best allphone settings found
(phone insertion weight 30) and the settled pass (Whisper's words aligned,
VAD gate), each on the LibriVox clips and, with --labels, on the test
speakers of the committed split, clean and in seeded noise. Every figure
is of the face as shown (`eval`'s shown columns): jaw RMSE, closures found
and their precision, vowels shown closed, emit p95, RTF.

  .venv/bin/python scripts/bench_analysis.py --frontend [--snr 20 10] [--noise pink babble]

The front-end table instead: streaming, the default search, with each
front-end variant (noise suppression, voice-activity gate) on clean speech
and with seeded noise mixed in at each SNR, plus 30 s of noise alone at
-40 dBFS (seconds of open mouth).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from lipsynch.client.analysis.frontend import FrontEndConfig
from lipsynch.client.analysis.offline import analyze_offline
from lipsynch.client.analysis.recognizer import SearchSettings
from lipsynch.client.analysis.streaming import LIVE_CALL, PHONE_SEARCH_CALL, AnalyzerConfig
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.measurement.evaluation import NoiseSpec, find_clips, score, stream_events, total
from lipsynch.client.measurement.noise import (
    at_dbfs,
    clipped,
    dc_offset,
    level_jump,
    noise_signal,
    peak_dbfs,
    telephone,
)
from lipsynch.client.measurement.scores import final_spans, open_mouth_seconds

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


FRONTENDS = {
    "none": FrontEndConfig(vad_mode=-1),
    "highpass 60 Hz": FrontEndConfig(highpass_hz=60, vad_mode=-1),
    "webrtc ns 1": FrontEndConfig(noise_suppression=1, vad_mode=-1),
    "webrtc ns 2": FrontEndConfig(noise_suppression=2, vad_mode=-1),
    "webrtc ns 3": FrontEndConfig(noise_suppression=3, vad_mode=-1),
    "webrtc ns 4": FrontEndConfig(noise_suppression=4, vad_mode=-1),
    "vad 3 gate": FrontEndConfig(vad_mode=3),
    "vad 3 gate, settled": FrontEndConfig(vad_mode=3, gate_settling=True),
    "vad 2 gate": FrontEndConfig(vad_mode=2),
    "ns 2 + vad 3 gate": FrontEndConfig(noise_suppression=2, vad_mode=3, gate_settling=True),
    "ns 2 + agc -3 dBFS": FrontEndConfig(noise_suppression=2, auto_gain_dbfs=3, vad_mode=-1),
}
QUIET_NOISES = ("white", "fan", "keyboard")
DAMAGE = {
    "peak -30 dBFS": lambda x: peak_dbfs(x, -30.0),
    "peak -6 dBFS": lambda x: peak_dbfs(x, -6.0),
    "+30 dB jump": level_jump,
    "clipped +12 dB": clipped,
    "DC +3000": dc_offset,
    "telephone": telephone,
}


def frontend_table(args: argparse.Namespace) -> int:
    clips = find_clips(args.paths)
    audio = {c.name: read_audio_file(c.audio) for c in clips}
    babble = list(audio.values())

    def noisy(spec: NoiseSpec | None) -> Callable[[str, np.ndarray], np.ndarray]:
        return lambda name, x: x if spec is None else spec.apply(name, x, babble)

    def damaged(kind: str) -> Callable[[str, np.ndarray], np.ndarray]:
        return lambda name, x: DAMAGE[kind](x)

    # each condition: its name and what it does to a clip's audio
    conditions: list[tuple[str, Callable[[str, np.ndarray], np.ndarray]]] = [("clean", noisy(None))]
    conditions += [
        (f"{kind} {snr:g} dB", noisy(NoiseSpec(snr, kind))) for snr in args.snr for kind in args.noise
    ]
    conditions += [(kind, damaged(kind)) for kind in (DAMAGE if args.damage else ())]
    names = [n for n in FRONTENDS if not args.only or n in args.only]
    results: dict[str, dict[str, object]] = {}
    head = (
        f"{'front end':<20} {'condition':<14} {'jaw°':>6} {'recall':>8} {'prec':>8} {'p95ms':>6} {'RTF':>6}"
    )
    lines = [head]
    for name in names:
        settings = SearchSettings(words=args.words)
        if args.allphone_wip is not None:
            settings = replace(settings, allphone_wip=args.allphone_wip)
        config = AnalyzerConfig(frontend=FRONTENDS[name], settings=settings)
        results[name] = {}
        for cond, transform in conditions:
            scores = []
            for c in clips:
                x = transform(c.name, audio[c.name])
                ev, cpu = stream_events(x, config)
                scores.append(score(c.name, "streaming", ev, c.reference, len(x) / 16000, cpu))
            t = total(scores)
            results[name][cond] = t.as_json()
            lines.append(
                f"{name:<20} {cond:<14} {t.jaw_rmse:6.3f} {t.closures_found:>4}/{t.closures:<3} "
                f"{t.closures_confirmed:>4}/{t.closures_analysed:<3} {1000 * t.latency_p95:6.0f} "
                f"{t.rtf:6.3f}"
            )
            print(lines[-1], file=sys.stderr, flush=True)
        for kind in QUIET_NOISES if not args.no_alone else ():
            x = at_dbfs(noise_signal(kind, 30 * 16000, 7), args.alone_dbfs)
            ev, cpu = stream_events(x, config)
            opened = open_mouth_seconds(final_spans(ev), 30.0)
            results[name][f"{kind} alone"] = {"open_s": opened, "rtf": cpu / 30.0}
            lines.append(f"{name:<20} {kind + ' alone':<14} open {opened:5.2f} s of 30 s")
            print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


RECOGNISER_ANALYSES = {
    "model": LIVE_CALL,
    "allphone (call before)": PHONE_SEARCH_CALL,
    "allphone wip=30": AnalyzerConfig(search="allphone", settings=SearchSettings(allphone_wip=30.0)),
    "settled (whisper+align)": AnalyzerConfig(
        frontend=FrontEndConfig(vad_mode=3), settings=SearchSettings(words="whisper")
    ),
}
RECOGNISER_CONDITIONS = ["clean", "pink 20", "babble 20", "pink 10", "babble 10"]


def confusions(args: argparse.Namespace) -> int:
    """The recogniser's FUs against the reference's, frame by frame: the most frequent confusions."""
    from collections import Counter

    from lipsynch.client.training.data import read_splits

    if args.labels:
        wanted = {f"{c}:{s}" for (c, s), split in read_splits().items() if split == "test"}
        clips = [c for c in find_clips([args.labels], args.audio) if c.speaker in wanted]
    else:
        clips = find_clips(args.paths)
    from lipsynch.client.measurement.reference import load_reference
    from lipsynch.common.fu import CLOSED_FUS as closed

    def fu_at(spans: list, t: float) -> str:
        for sp in spans:
            if sp.start <= t < sp.end:
                return "pbm" if sp.fu in closed else sp.fu
        return "rest"

    pairs: Counter[tuple[str, str]] = Counter()
    for c in clips:
        x = read_audio_file(c.audio)
        ev, _ = stream_events(x, LIVE_CALL)
        ours, ref = final_spans(ev), load_reference(c.reference)
        for k in range(len(x) // 160):
            t = (k + 0.5) / 100
            pairs[(fu_at(ref, t), fu_at(ours, t))] += 1
    per_ref: Counter[str] = Counter()
    for (r, _), n in pairs.items():
        per_ref[r] += n
    frames = sum(pairs.values())
    right = sum(n for (r, o), n in pairs.items() if r == o)
    print(f"{len(clips)} clips, {frames} frames, FU right {100 * right / frames:.1f} %")
    print(f"{'reference':<10} {'frames':>7} {'right':>6}  most often shown instead")
    for r, n in per_ref.most_common():
        wrong = [(o, m) for (rr, o), m in pairs.items() if rr == r and o != r]
        wrong.sort(key=lambda kv: -kv[1])
        ok = pairs[(r, r)]
        instead = ", ".join(f"{o} {100 * m / n:.0f}%" for o, m in wrong[:4])
        print(f"{r:<10} {n:7d} {100 * ok / n:5.1f}%  {instead}")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                [{"reference": r, "shown": o, "frames": n} for (r, o), n in pairs.most_common()], indent=2
            )
            + "\n"
        )
    return 0


def recogniser_table(args: argparse.Namespace) -> int:
    from lipsynch.client.training.data import read_splits

    sets = {"librivox": find_clips(args.paths)}
    if args.labels:
        wanted = {f"{c}:{s}" for (c, s), split in read_splits().items() if split == "test"}
        sets["test speakers"] = [c for c in find_clips([args.labels], args.audio) if c.speaker in wanted]
    analyses = {
        k: v for k, v in RECOGNISER_ANALYSES.items() if not args.analyses or k.split()[0] in args.analyses
    }
    conditions = args.conditions or RECOGNISER_CONDITIONS
    head = (
        f"{'set':<14} {'analysis':<24} {'condition':<10} {'shown jaw':>9} {'closures':>9} {'prec':>5} "
        f"{'v.closed':>8} {'p95 ms':>6} {'RTF':>6}"
    )
    lines, results = [head], []
    for set_name, clips in sets.items():
        audio = {c.name: read_audio_file(c.audio) for c in clips}
        babble = list(audio.values())
        for name, config in analyses.items():
            for cond in conditions:
                spec = None if cond == "clean" else NoiseSpec(float(cond.split()[1]), cond.split()[0])
                scores = []
                for c in clips:
                    x = audio[c.name] if spec is None else spec.apply(c.name, audio[c.name], babble)
                    ev, cpu = stream_events(x, config)
                    scores.append(score(c.name, "streaming", ev, c.reference, len(x) / 16000, cpu))
                t = total(scores)
                results.append({"set": set_name, "analysis": name, "condition": cond, **t.as_json()})
                lines.append(
                    f"{set_name:<14} {name:<24} {cond:<10} {t.shown_jaw_rmse:9.3f} "
                    f"{t.closures_found:>4}/{t.closures:<4} {t.closure_precision:5.2f} "
                    f"{100 * t.vowels_closed_share:7.1f}% {1000 * t.latency_p95:6.0f} {t.rtf:6.3f}"
                )
                print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("paths", nargs="*", default=["tests/data/librivox"])
    parser.add_argument("--json", metavar="PATH")
    parser.add_argument(
        "--frontend", action="store_true", help="the front-end table (noise suppression, VAD)"
    )
    parser.add_argument(
        "--recogniser",
        action="store_true",
        help="the recogniser table (the trained model beside the allphone search)",
    )
    parser.add_argument(
        "--confusion",
        action="store_true",
        help="the recogniser's FUs against the reference's, frame by frame (with --labels: "
        "the test speakers)",
    )
    parser.add_argument("--labels", metavar="DIR", help="recogniser table: labels of the speech sets")
    parser.add_argument(
        "--audio",
        action="append",
        default=[],
        metavar="DIR",
        help="recogniser table: where the labelled recordings are",
    )
    parser.add_argument("--analyses", nargs="+", help="recogniser table: model, allphone, settled")
    parser.add_argument(
        "--conditions", nargs="+", help="recogniser table: clean, 'pink 20', 'babble 10', ..."
    )
    parser.add_argument("--snr", type=float, nargs="*", default=[20.0, 10.0])
    parser.add_argument("--noise", nargs="+", default=["pink", "babble"])
    parser.add_argument("--only", nargs="+", help="front-end variants to run (names as in the table)")
    parser.add_argument(
        "--words",
        choices=("whisper", "pocketsphinx"),
        default="whisper",
        help="the settling pass's words for the front-end table",
    )
    parser.add_argument(
        "--damage",
        action="store_true",
        help="also clipped, DC offset, telephone band, quiet/loud and a 30 dB jump",
    )
    parser.add_argument("--allphone-wip", type=float, help="the allphone search's phone insertion weight")
    parser.add_argument("--no-alone", action="store_true", help="skip the noise-alone rows")
    parser.add_argument("--alone-dbfs", type=float, default=-40.0, help="the level of the noise alone")
    args = parser.parse_args()
    if args.frontend:
        return frontend_table(args)
    if args.recogniser:
        return recogniser_table(args)
    if args.confusion:
        return confusions(args)
    clips = find_clips(args.paths)
    audio = {c.name: read_audio_file(c.audio) for c in clips}
    rows = []
    for search in ("allphone", "words"):
        scores = []
        for c in clips:
            t0 = time.process_time()
            ev = analyze_offline(audio[c.name], search=search)
            scores.append(
                score(
                    c.name, "offline", ev, c.reference, len(audio[c.name]) / 16000, time.process_time() - t0
                )
            )
        rows.append((f"offline {search}", total(scores)))
        print(f"done: offline {search}", file=sys.stderr, flush=True)
    for name, config in VARIANTS.items():
        scores = []
        for c in clips:
            ev, cpu = stream_events(audio[c.name], config)
            scores.append(score(c.name, "streaming", ev, c.reference, len(audio[c.name]) / 16000, cpu))
        rows.append((name, total(scores)))
        print(f"done: {name}", file=sys.stderr, flush=True)
    print(
        f"{'variant':<28} {'jaw°':>6} {'lip':>6} {'recall':>8} {'prec':>8} "
        f"{'p50ms':>6} {'p95ms':>6} {'RTF':>6} {'ev/s':>5}"
    )
    for name, s in rows:
        p50 = f"{1000 * s.latency_p50:6.0f}" if s.latencies else f"{'-':>6}"
        p95 = f"{1000 * s.latency_p95:6.0f}" if s.latencies else f"{'-':>6}"
        print(
            f"{name:<28} {s.jaw_rmse:6.3f} {s.lip_rmse:6.3f} {s.closures_found:>4}/{s.closures:<3} "
            f"{s.closures_confirmed:>4}/{s.closures_analysed:<3} {p50} {p95} {s.rtf:6.3f} "
            f"{s.events / s.duration:5.0f}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps({n: s.as_json() for n, s in rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
