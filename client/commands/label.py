"""Label folders of speech with phone times, for training and scoring the recogniser.

  lipsynch label ../speech/speechocean762 ../speech/librispeech --out labels/
  lipsynch label tests/data/librivox --out /tmp/check --check

Each PATH is a folder of recordings (`*.wav`, `*.flac`, or `flac/ID.flac`
listed in a `clips.tsv`). A clip's words come from its transcript (the
`text` column of `clips.tsv`, or `ID.txt` beside it) or, where it has
none, from Whisper tiny.en; PocketSphinx then force-aligns them (words the
CMU dictionary lacks are taken from the folder's `lexicon.txt`). --text
FILE gives transcripts (`clip<TAB>text` lines) for clips that have none
beside them, e.g. LibriSpeech's own, and --lexicon FILE more pronunciations
(`WORD PH PH ...`); a clip in neither still gets Whisper's words. Written
to OUT: `ID.phone.json` for every clip that aligned (the format `lipsynch
eval` reads; `eval --audio PATH` finds the recordings), `speakers.tsv`
(clip, speaker, labels), and `set-aside.tsv`, each clip that failed or
aligned badly with its reason. A clip already labelled in OUT is skipped,
so an interrupted run resumes. --check compares each new label with a
`*.phone.json` already beside the recording (boundaries within 20 ms, and
the jaw RMSE between the two).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from lipsynch.common.errors import InvalidInput

AUDIO_EXTENSIONS = (".wav", ".flac")


@dataclass(frozen=True)
class Item:
    clip: str
    audio: str
    speaker: str
    text: str | None
    lexicon: tuple[str, ...]  # the folder's lexicon.txt, if any, and those given with --lexicon
    reference: str | None  # an existing *.phone.json beside the audio


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH", help="folders of speech")
    parser.add_argument("--out", required=True, metavar="DIR", help="where the labels go")
    parser.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="clips labelled at once (processes; default: one a core)",
    )
    parser.add_argument(
        "--whisper", action="store_true", help="take the words from Whisper even where a transcript exists"
    )
    parser.add_argument(
        "--text",
        action="append",
        default=[],
        metavar="FILE",
        help="transcripts (clip<TAB>text lines) for clips without their own; may be repeated",
    )
    parser.add_argument(
        "--lexicon",
        action="append",
        default=[],
        metavar="FILE",
        help="pronunciations (WORD PH PH ...) for words the CMU dictionary lacks; may be repeated",
    )
    parser.add_argument("--limit", type=int, default=0, metavar="N", help="label at most N clips per folder")
    parser.add_argument(
        "--check", action="store_true", help="compare with a *.phone.json already beside each recording"
    )


def _read_tsv(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(encoding="utf-8", newline="") as f:
            return list(csv.DictReader(f, delimiter="\t"))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InvalidInput(f"{path}: cannot read it ({exc})") from None


def items_of(
    folder: Path,
    whisper: bool = False,
    limit: int = 0,
    texts: dict[str, str] | None = None,
    lexicons: tuple[str, ...] = (),
) -> list[Item]:
    """The clips of one folder, with their speaker and transcript where known.

    `texts` (clip -> transcript) stands in for a clip without its own text.
    """
    if not folder.is_dir():
        raise InvalidInput(f"{folder}: not a folder")
    lexicon = folder / "lexicon.txt"
    lex = ((str(lexicon),) if lexicon.exists() else ()) + lexicons
    texts = texts or {}
    out: list[Item] = []
    listing = folder / "clips.tsv"
    if listing.exists():
        for row in _read_tsv(listing):
            clip = (row.get("clip") or "").strip()
            if not clip:
                continue
            audio = next(
                (
                    p
                    for p in (
                        folder / "flac" / f"{clip}.flac",
                        folder / f"{clip}.flac",
                        folder / f"{clip}.wav",
                    )
                    if p.exists()
                ),
                None,
            )
            if audio is None:
                raise InvalidInput(f"{listing}: clip {clip} has no recording (flac/{clip}.flac)")
            text = None if whisper else ((row.get("text") or "").strip() or texts.get(clip))
            speaker = (row.get("speaker") or "").strip()
            who = f"{folder.name}:{speaker}" if speaker else folder.name
            out.append(Item(clip, str(audio), who, text, lex, _reference_beside(audio)))
    else:
        for audio in sorted(p for p in folder.iterdir() if p.suffix.lower() in AUDIO_EXTENSIONS):
            txt = audio.with_suffix(".txt")
            text = None if whisper or not txt.exists() else txt.read_text(encoding="utf-8").strip()
            text = text if text or whisper else texts.get(audio.stem)
            out.append(Item(audio.stem, str(audio), folder.name, text, lex, _reference_beside(audio)))
    if not out:
        raise InvalidInput(f"{folder}: no recordings (*.wav, *.flac, or a clips.tsv)")
    return out[:limit] if limit > 0 else out


def _reference_beside(audio: Path) -> str | None:
    ref = audio.with_name(audio.stem + ".phone.json")
    return str(ref) if ref.exists() else None


_LABELLERS: dict[tuple[str, ...], object] = {}


def _label_one(item: Item) -> dict[str, object]:
    """Runs in a worker process: one Labeller per process and set of lexicons, kept between clips."""
    from lipsynch.client.audio.blocks import RATE
    from lipsynch.client.audio.files import read_audio_file
    from lipsynch.client.training.labelling import Labeller, phone_json, read_lexicon

    labeller = _LABELLERS.get(item.lexicon)
    if not isinstance(labeller, Labeller):
        lexicon: dict[str, list[str]] = {}
        for path in reversed(item.lexicon):  # the folder's own lexicon, first, wins
            lexicon.update(read_lexicon(Path(path).read_text(encoding="utf-8")))
        labeller = _LABELLERS[item.lexicon] = Labeller(lexicon)
    samples = read_audio_file(Path(item.audio))
    result = labeller.label(samples, item.text)
    out: dict[str, object] = {"status": result.status, "source": result.text_source}
    if result.ok:
        out["doc"] = phone_json(result, len(samples) / RATE, item.text or "")
        if item.reference:
            out["check"] = _compare(out["doc"], Path(item.reference), len(samples) / RATE)
    return out


def _compare(doc: object, reference: Path, duration: float) -> dict[str, float]:
    """How far a new label is from an existing alignment of the same clip."""
    from lipsynch.client.measurement.reference import load_reference, spans_from_doc
    from lipsynch.client.measurement.scores import trajectory_error

    ref = load_reference(reference)
    new = spans_from_doc(doc, "new label")
    err = trajectory_error(new, ref, duration)
    ref_edges = [s.start for s in ref[1:]]
    new_edges = [s.start for s in new[1:]]
    within = sum(any(abs(a - b) <= 0.02 for b in new_edges) for a in ref_edges)
    return {"jaw_rmse": err.jaw_rmse, "boundaries": len(ref_edges), "within_20ms": within}


def run(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        raise InvalidInput("--jobs must be 1 or more")
    from lipsynch.client.training.labelling import read_transcripts

    texts: dict[str, str] = {}
    for path in args.text:
        try:
            texts.update(read_transcripts(Path(path).read_text(encoding="utf-8")))
        except (OSError, UnicodeDecodeError) as exc:
            raise InvalidInput(f"{path}: cannot read it ({exc})") from None
    for path in args.lexicon:
        if not Path(path).is_file():
            raise InvalidInput(f"{path}: no such lexicon")
    lexicons = tuple(str(Path(p).resolve()) for p in args.lexicon)
    items = [i for p in args.paths for i in items_of(Path(p), args.whisper, args.limit, texts, lexicons)]
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInput(f"cannot make {out}: {exc.strerror or exc}") from None
    aside_path, speakers_path = out / "set-aside.tsv", out / "speakers.tsv"
    aside = {r["clip"]: r for r in _read_tsv(aside_path)} if aside_path.exists() else {}
    speakers = {r["clip"]: r for r in _read_tsv(speakers_path)} if speakers_path.exists() else {}
    todo = [i for i in items if not (out / f"{i.clip}.phone.json").exists() and i.clip not in aside]
    print(
        f"{len(items)} clips, {len(items) - len(todo)} already done, {len(todo)} to label "
        f"({args.jobs} at a time)",
        file=sys.stderr,
        flush=True,
    )
    checks: list[dict[str, float]] = []
    t0 = time.monotonic()
    done = 0
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for item, res in zip(todo, pool.map(_label_one, todo, chunksize=4), strict=True):
            done += 1
            if "doc" in res:
                (out / f"{item.clip}.phone.json").write_text(json.dumps(res["doc"]) + "\n", encoding="utf-8")
                labels = f"{res['source']}+pocketsphinx"
                speakers[item.clip] = {"clip": item.clip, "speaker": item.speaker, "labels": labels}
                aside.pop(item.clip, None)
            else:
                aside[item.clip] = {"clip": item.clip, "speaker": item.speaker, "reason": str(res["status"])}
                speakers.pop(item.clip, None)  # an older label of it, since removed
            if "check" in res:
                checks.append(cast(dict[str, float], res["check"]))  # the worker's check: numbers by name
            if done % 10 == 0 or done == len(todo):
                _write(speakers_path, ["clip", "speaker", "labels"], speakers)
                _write(aside_path, ["clip", "speaker", "reason"], aside)
                rate = done / max(1e-9, time.monotonic() - t0)
                print(
                    f"[{done}/{len(todo)}] {item.clip}: {res['status']}  "
                    f"({rate:.1f} clips/s, {len(aside)} set aside)",
                    file=sys.stderr,
                    flush=True,
                )
    _write(speakers_path, ["clip", "speaker", "labels"], speakers)
    _write(aside_path, ["clip", "speaker", "reason"], aside)
    labelled = sum(1 for i in items if (out / f"{i.clip}.phone.json").exists())
    print(f"labelled {labelled} of {len(items)} clips; set aside {len(aside)} (reasons in {aside_path})")
    reasons: dict[str, int] = {}
    for r in aside.values():
        key = re.sub(r"[\d.]+ s$", "too long", r["reason"].split(":")[0].split("(")[0].strip())
        reasons[key] = reasons.get(key, 0) + 1
    for reason, n in sorted(reasons.items(), key=lambda kv: -kv[1]):
        print(f"  {n:5d}  {reason}")
    if args.check:
        if not checks:
            print("check: no clip had a *.phone.json beside it")
        else:
            boundaries = sum(c["boundaries"] for c in checks)
            within = sum(c["within_20ms"] for c in checks)
            jaw = math.sqrt(sum(c["jaw_rmse"] ** 2 for c in checks) / len(checks))
            print(
                f"check against the alignments beside {len(checks)} clips: boundaries within 20 ms "
                f"{within}/{boundaries} ({100 * within / max(1, boundaries):.0f} %), jaw RMSE {jaw:.3f} deg"
            )
    return 0


def _write(path: Path, columns: list[str], rows: dict[str, dict[str, str]]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, columns, delimiter="\t", extrasaction="ignore")
        w.writeheader()
        for clip in sorted(rows):
            w.writerow(rows[clip])
    tmp.replace(path)
