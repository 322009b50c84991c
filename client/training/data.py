"""Clips, frame targets and the speaker splits the recogniser is trained and scored on.

The speech sets are folders as `lipsynch label` reads them (a `clips.tsv`
with a speaker column); their labels are the `ID.phone.json` files that
`lipsynch label` wrote. A frame's target is the phone that covers the
middle of its 10 ms hop (`features`), silence (SIL) where no phone does.

**Splits** are by speaker, so no test or development voice is ever trained
on: `make_splits` draws them once from a seed and the result is committed
(`model/splits.tsv`); training and scoring read that file, never draw again.
"""

from __future__ import annotations

import csv
import json
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsynch.client.analysis.features import HOP
from lipsynch.client.audio.blocks import RATE
from lipsynch.client.measurement.reference import phones_of_doc
from lipsynch.common.errors import InvalidInput

#: The phone classes: PocketSphinx's 39 CMU phones and silence, in output order.
PHONES: tuple[str, ...] = tuple(
    (
        "SIL AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH "
        "K L M N NG OW OY P R S SH T TH UH UW V W Y Z ZH"
    ).split()
)
SIL = 0
SPLITS_FILE = Path(__file__).resolve().parent.parent / "analysis" / "model" / "splits.tsv"


@dataclass(frozen=True)
class LabelledClip:
    clip: str
    speaker: str
    corpus: str  # the speech folder's name
    audio: Path
    label: Path


def phone_index(name: str) -> int:
    base = name.upper().rstrip("012")
    try:
        return PHONES.index(base)
    except ValueError:
        return SIL  # fillers (+NSN+ and the like) are silence to the face


def frame_targets(doc: object, frames: int, source: str = "label") -> np.ndarray:
    """(frames,) phone class of each 10 ms frame: the phone covering the middle of its hop."""
    out = np.full(frames, SIL, dtype=np.int64)
    centres = (np.arange(frames) + 0.5) * HOP / RATE
    for name, start, end in phones_of_doc(doc, source):
        i0, i1 = np.searchsorted(centres, [start, end])
        out[i0:i1] = phone_index(name)
    return out


def labelled_clips(speech: Iterable[Path], labels: Path) -> list[LabelledClip]:
    """Every clip of the speech folders that has a label in `labels`."""
    out: list[LabelledClip] = []
    for folder in speech:
        listing = folder / "clips.tsv"
        if not listing.exists():
            raise InvalidInput(f"{folder}: no clips.tsv")
        with listing.open(encoding="utf-8", newline="") as f:
            for row in csv.DictReader(f, delimiter="\t"):
                clip = row["clip"]
                label = labels / f"{clip}.phone.json"
                if label.exists():
                    audio = folder / "flac" / f"{clip}.flac"
                    out.append(LabelledClip(clip, row["speaker"], folder.name, audio, label))
    if not out:
        raise InvalidInput(f"no labelled clips: run `lipsynch label` into {labels} first")
    return out


def speaker_counts(speech: Iterable[Path]) -> list[tuple[str, str, int]]:
    """(corpus, speaker, clips) of every speaker the speech folders' clips.tsv list."""
    counts: dict[tuple[str, str], int] = {}
    for folder in speech:
        with (folder / "clips.tsv").open(encoding="utf-8", newline="") as f:
            for row in csv.DictReader(f, delimiter="\t"):
                key = (folder.name, row["speaker"])
                counts[key] = counts.get(key, 0) + 1
    return [(c, s, n) for (c, s), n in sorted(counts.items())]


def make_splits(speakers: Sequence[tuple[str, str, int]], seed: int = 0) -> dict[tuple[str, str], str]:
    """(corpus, speaker) -> "train" / "dev" / "test", drawn by speaker from `seed`.

    `speakers` are (corpus, speaker, clips). Per corpus: speakers with many
    clips (speechocean762's adults, LibriSpeech's test-other readers) and
    speakers with one clip (LibriSpeech's train-clean readers) are drawn
    apart, so each split gets both kinds.
    """
    rng = random.Random(seed)
    plan = {  # corpus -> (share of many-clip speakers, of one-clip speakers) for test, dev
        "speechocean762": ((16, 8), (0, 0)),
        "librispeech": ((4, 2), (14, 10)),
    }
    out: dict[tuple[str, str], str] = {}
    for corpus in sorted({c for c, _, _ in speakers}):
        (many_test, many_dev), (one_test, one_dev) = plan.get(corpus, ((0, 0), (0, 0)))
        for single, n_test, n_dev in ((False, many_test, many_dev), (True, one_test, one_dev)):
            group = sorted(s for c, s, n in speakers if c == corpus and (n == 1) == single)
            rng.shuffle(group)
            for i, s in enumerate(group):
                out[(corpus, s)] = "test" if i < n_test else "dev" if i < n_test + n_dev else "train"
    return out


def write_splits(path: Path, splits: dict[tuple[str, str], str]) -> None:
    with path.open("w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, delimiter="\t", lineterminator="\n")
        w.writerow(["corpus", "speaker", "split"])
        for (corpus, speaker), split in sorted(splits.items()):
            w.writerow([corpus, speaker, split])


def read_splits(path: Path = SPLITS_FILE) -> dict[tuple[str, str], str]:
    try:
        with path.open(encoding="utf-8", newline="") as f:
            return {(r["corpus"], r["speaker"]): r["split"] for r in csv.DictReader(f, delimiter="\t")}
    except (OSError, KeyError, csv.Error) as exc:
        raise InvalidInput(f"{path}: cannot read the splits ({exc})") from None


def split_of(clip: LabelledClip, splits: dict[tuple[str, str], str]) -> str:
    return splits.get((clip.corpus, clip.speaker), "train")


def load_doc(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InvalidInput(f"{path}: cannot read the label ({exc})") from None
