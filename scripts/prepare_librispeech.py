"""LibriSpeech subsets, with their transcripts, as a speech folder `lipsynch label` and `lipsynch train` read.

    .venv/bin/python scripts/prepare_librispeech.py LIBRISPEECH OUT [--subset train-clean-100 ...]

LIBRISPEECH is the corpus as its archives unpack (openslr.org resource 12: `LibriSpeech/SPEAKERS.TXT`
and `LibriSpeech/SUBSET/SPEAKER/CHAPTER/SPEAKER-CHAPTER-NNNN.flac` beside
`SPEAKER-CHAPTER.trans.txt`), or its `LibriSpeech/` folder itself. OUT receives what the project's
speech folders hold: `clips.tsv` (clip, speaker, gender, subset, seconds, text) and `flac/ID.flac`
(the corpus's own files, copied). Name OUT's last part `librispeech`: the committed speaker splits
(`client/analysis/model/splits.tsv`) are keyed by that name, so the development and test speakers of
the shipped speech folder keep all their other chapters out of training, and every speaker the splits
do not list is trained on.

Why: the recogniser's notes (issue #20, the model card) found native speech with text the data that
moves it most (the shipped hour of LibriSpeech, labelled from a recogniser's words, raised development
frame accuracy from 0.39 to 0.50), and the shipped speech has only that hour, without transcripts.

Credit: Panayotov, Chen, Povey and Khudanpur, "LibriSpeech: an ASR corpus based on public domain
audio books", ICASSP 2015; CC BY 4.0, audio from LibriVox (public domain). OUT gets a README.md
saying so.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from pathlib import Path

import av

CREDIT = """# LibriSpeech ({subsets})

Made by `scripts/prepare_librispeech.py` from the corpus as openslr.org (resource 12) publishes it:
every FLAC copied unchanged, each transcript line as the clip's text.

Panayotov, Chen, Povey and Khudanpur, "LibriSpeech: an ASR corpus based on public domain audio
books", ICASSP 2015. CC BY 4.0; the audio is LibriVox's, in the public domain. Credit LibriSpeech
where it is used.
"""


def corpus_root(path: Path) -> Path:
    """The folder holding SPEAKERS.TXT and the subsets: PATH itself or its `LibriSpeech/`."""
    for root in (path, path / "LibriSpeech"):
        if (root / "SPEAKERS.TXT").is_file():
            return root
    raise FileNotFoundError(f"{path} holds no SPEAKERS.TXT: is it an unpacked LibriSpeech?")


def read_genders(speakers_txt: Path) -> dict[str, str]:
    """SPEAKERS.TXT's `ID | SEX | SUBSET | MINUTES | NAME` rows: speaker -> "f" or "m"."""
    genders: dict[str, str] = {}
    for line in speakers_txt.read_text(encoding="utf-8", errors="replace").splitlines():
        if line.startswith(";"):
            continue
        fields = [f.strip() for f in line.split("|")]
        if len(fields) >= 2 and fields[0].isdigit():
            genders[fields[0]] = fields[1].lower()
    return genders


def clips_of(subset: Path) -> list[tuple[str, str, Path]]:
    """Every (clip, text, flac) a subset's transcripts name, in order; a named file missing is an error."""
    clips: list[tuple[str, str, Path]] = []
    for transcript in sorted(subset.glob("*/*/*.trans.txt")):
        for line in transcript.read_text(encoding="utf-8").splitlines():
            clip, _, text = line.strip().partition(" ")
            if not clip:
                continue
            flac = transcript.parent / f"{clip}.flac"
            if not flac.is_file():
                raise FileNotFoundError(f"{flac} is missing (named in {transcript})")
            clips.append((clip, text.strip(), flac))
    return clips


def seconds_of(flac: Path) -> float:
    """A clip's duration from its FLAC stream (16 kHz mono, as the corpus has it)."""
    with av.open(str(flac)) as container:
        stream = container.streams.audio[0]
        if stream.rate != 16000 or stream.channels != 1:
            raise ValueError(f"{flac}: {stream.rate} Hz, {stream.channels} channels; 16 kHz mono expected")
        if stream.duration is not None and stream.time_base is not None:
            return float(stream.duration * stream.time_base)
        return sum(frame.samples for frame in container.decode(stream)) / 16000


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("corpus", type=Path, help="an unpacked LibriSpeech (or its LibriSpeech/ folder)")
    parser.add_argument("out", type=Path, help="the speech folder to write (name it librispeech)")
    parser.add_argument(
        "--subset",
        action="append",
        help="a subset to take (train-clean-100, dev-clean, ...; repeatable; default: every one present)",
    )
    args = parser.parse_args(argv)
    try:
        root = corpus_root(args.corpus)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names = args.subset or sorted(
        p.name for p in root.iterdir() if p.is_dir() and any(p.glob("*/*/*.trans.txt"))
    )
    missing = [n for n in names if not (root / n).is_dir()]
    if missing or not names:
        print(f"error: no subset {', '.join(missing) or 'at all'} in {root}", file=sys.stderr)
        return 2
    if args.out.name != "librispeech":
        print(
            f"note: {args.out} is not named librispeech, so the committed splits will not apply",
            file=sys.stderr,
        )
    genders = read_genders(root / "SPEAKERS.TXT")
    (args.out / "flac").mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, str]] = []
    for name in names:
        try:
            clips = clips_of(root / name)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for i, (clip, text, flac) in enumerate(clips):
            speaker = clip.split("-", 1)[0]
            seconds = seconds_of(flac)
            shutil.copyfile(flac, args.out / "flac" / f"{clip}.flac")
            rows.append(
                {
                    "clip": clip,
                    "speaker": speaker,
                    "gender": genders.get(speaker, ""),
                    "subset": name,
                    "seconds": f"{seconds:.3f}",
                    "text": text,
                }
            )
            if (i + 1) % 1000 == 0 or i + 1 == len(clips):
                print(f"[{name} {i + 1}/{len(clips)}] clips copied", file=sys.stderr, flush=True)
    with (args.out / "clips.tsv").open("w", encoding="utf-8", newline="") as f:
        columns = ["clip", "speaker", "gender", "subset", "seconds", "text"]
        writer = csv.DictWriter(f, columns, delimiter="\t", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    (args.out / "README.md").write_text(CREDIT.format(subsets=", ".join(names)), encoding="utf-8")
    speakers = {r["speaker"] for r in rows}
    hours = sum(float(r["seconds"]) for r in rows) / 3600
    print(f"{len(rows)} clips of {len(speakers)} speakers, {hours:.2f} h, in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
