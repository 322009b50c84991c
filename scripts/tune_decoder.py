"""Choose the recogniser's decoder settings on the development speakers: a grid, printed as a table.

  .venv/bin/python scripts/tune_decoder.py out/labels --audio SPEECH/speechocean762 \\
      --audio SPEECH/librispeech [--weights out/train/best.npz] [--json out/tune.json]

The network runs once per clip (clean, and with babble at 10 dB); each
setting of the fixed-lag decoder (lag, switch penalty, prior weight,
closure bonus) then turns the same posteriors into FU events exactly as
`NetAnalyzer` does, scored as a viewer sees them (`eval`'s shown face):
jaw RMSE, closures found and their precision, vowels shown closed. The
rows are sorted by shown jaw, clean and noisy together; `DecoderSettings`'
defaults were chosen from this table (closures, then jaw). The test
speakers are never used here.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

from lipsynch.client.analysis.features import log_mel
from lipsynch.client.analysis.fu_decoder import DecoderSettings, FixedLagDecoder
from lipsynch.client.analysis.net_analyzer import FRAME_S
from lipsynch.client.analysis.phone_net import BUNDLED, PhoneNet, load
from lipsynch.client.audio.blocks import RATE
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.measurement.evaluation import NoiseSpec, find_clips, score, total
from lipsynch.client.training.data import read_splits
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import CLOSED_FUS


def events_of(logp: np.ndarray, net: PhoneNet, settings: DecoderSettings, frames: int) -> list[FuEvent]:
    """The events `NetAnalyzer` would emit for these posteriors (row t about frame t - lookahead)."""
    a = net.meta.lookahead
    dec = FixedLagDecoder(net.meta.classes, net.log_prior, settings)
    decided = dec.feed(logp[a:]) + dec.finish()
    latency = (a + settings.lag + 1) * FRAME_S
    out: list[FuEvent] = []
    current: str | None = None
    for f, fu in enumerate(decided[:frames]):
        if fu == current or (fu in CLOSED_FUS and current in CLOSED_FUS):
            continue
        current = fu
        start = round(f * FRAME_S, 6)
        out.append(FuEvent(fu, start, None, len(out), 0, round(min(start + latency, frames * FRAME_S), 6)))
    if out:
        last = out[-1]
        out.append(FuEvent(last.fu, last.start, round(frames * FRAME_S, 6), last.seq, 1, frames * FRAME_S))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("labels")
    parser.add_argument("--audio", action="append", default=[])
    parser.add_argument("--weights", default=str(BUNDLED))
    parser.add_argument("--split", default="dev")
    parser.add_argument("--limit", type=int, default=0, help="at most this many clips")
    parser.add_argument("--lags", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--penalties", type=float, nargs="+", default=[2.0, 4.0, 6.0])
    parser.add_argument("--priors", type=float, nargs="+", default=[0.0, 0.3, 0.6])
    parser.add_argument("--bonuses", type=float, nargs="+", default=[0.0, 1.0, 2.0])
    parser.add_argument("--pose-weights", type=float, nargs="+", default=[0.0])
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    net = load(args.weights)
    wanted = {f"{c}:{s}" for (c, s), split in read_splits().items() if split == args.split}
    clips = [c for c in find_clips([args.labels], args.audio) if c.speaker in wanted]
    if args.limit:
        clips = clips[: args.limit]
    audio = {c.name: read_audio_file(c.audio) for c in clips}
    babble = list(audio.values())
    conditions = {"clean": None, "babble 10 dB": NoiseSpec(10.0, "babble")}
    posteriors: dict[str, list[tuple[np.ndarray, int]]] = {}
    for cond, noise in conditions.items():
        rows = []
        for c in clips:
            x = audio[c.name] if noise is None else noise.apply(c.name, audio[c.name], babble)
            feats = log_mel(x)
            pad = log_mel(np.zeros(net.meta.lookahead * 160, dtype=np.int16))
            rows.append((net.forward(np.concatenate([feats, pad])), len(feats)))
        posteriors[cond] = rows
        print(f"posteriors: {cond}, {len(clips)} clips", file=sys.stderr, flush=True)
    results = []
    grid = list(itertools.product(args.lags, args.penalties, args.priors, args.bonuses, args.pose_weights))
    for i, (lag, pen, prior, bonus, pose) in enumerate(grid):
        settings = DecoderSettings(lag, pen, prior, bonus, pose)
        row: dict[str, object] = {
            "lag": lag,
            "switch_penalty": pen,
            "prior_weight": prior,
            "closure_bonus": bonus,
            "pose_weight": pose,
        }
        for cond in conditions:
            scores = [
                score(
                    c.name,
                    "streaming",
                    events_of(lp, net, settings, n),
                    c.reference,
                    len(audio[c.name]) / RATE,
                    0.0,
                )
                for c, (lp, n) in zip(clips, posteriors[cond], strict=True)
            ]
            t = total(scores)
            row[cond] = {
                "shown_jaw": t.shown_jaw_rmse,
                "recall": t.closure_recall,
                "precision": t.closure_precision,
                "vowels_closed": t.vowels_closed_share,
                "emit_p95": t.latency_p95,
            }
        results.append(row)
        print(f"[{i + 1}/{len(grid)}] {row}", file=sys.stderr, flush=True)
    results.sort(key=lambda r: r["clean"]["shown_jaw"] + r["babble 10 dB"]["shown_jaw"])  # type: ignore[index]
    head = (
        f"{'lag':>3} {'pen':>4} {'prior':>5} {'bonus':>5} {'pose':>4} | {'jaw°':>6} {'recall':>6} "
        f"{'prec':>5} {'v.cl%':>5} | {'jaw° 10dB':>9} {'recall':>6} {'prec':>5} {'v.cl%':>5}"
    )
    print(head)
    for r in results:
        c, n = r["clean"], r["babble 10 dB"]
        figures = [
            f"{x['shown_jaw']:6.3f} {x['recall']:6.3f} {x['precision']:5.2f} "  # type: ignore[index]
            f"{100 * x['vowels_closed']:5.1f}"
            for x in (c, n)
        ]  # type: ignore[index]
        print(
            f"{r['lag']:>3} {r['switch_penalty']:>4} {r['prior_weight']:>5} {r['closure_bonus']:>5} "
            f"{r['pose_weight']:>4} | "
            f"{figures[0]} | {figures[1]}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
