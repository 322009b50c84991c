"""scripts/prepare_librispeech.py turns an unpacked LibriSpeech into a speech folder the labeller reads."""

from __future__ import annotations

import csv
import subprocess
import sys
import wave
from pathlib import Path

import pytest

from .conftest import LIBRIVOX

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def flac_from_wav(wav: Path, flac: Path) -> None:
    """A LibriVox clip written as the corpus stores its clips (16 kHz mono FLAC)."""
    sys.path.insert(0, str(SCRIPTS))
    try:
        from prepare_speechocean762 import to_flac
    finally:
        sys.path.remove(str(SCRIPTS))
    with wave.open(str(wav)) as w:
        assert (w.getframerate(), w.getnchannels()) == (16000, 1)
    to_flac((str(wav), str(flac)))


def make_corpus(root: Path) -> Path:
    """Two speakers of train-clean-100 and one of dev-clean, in the archives' layout."""
    wavs = sorted(LIBRIVOX.glob("*.wav"))
    corpus = root / "LibriSpeech"
    corpus.mkdir(parents=True)
    (corpus / "SPEAKERS.TXT").write_text(
        "; ID  |SEX| SUBSET           |MINUTES| NAME\n"
        "19    | F | train-clean-100  | 25.19 | Kara Shallenberg\n"
        "26    | M | train-clean-100  | 25.08 | Denny Sayers\n"
        "84    | F | dev-clean        |  8.02 | Christie Nowak\n",
        encoding="utf-8",
    )
    layout = [
        ("train-clean-100", "19", "198", 2),
        ("train-clean-100", "26", "495", 1),
        ("dev-clean", "84", "121123", 1),
    ]
    n = 0
    for subset, speaker, chapter, count in layout:
        folder = corpus / subset / speaker / chapter
        folder.mkdir(parents=True)
        lines = []
        for i in range(count):
            clip = f"{speaker}-{chapter}-{i:04d}"
            flac_from_wav(wavs[n % len(wavs)], folder / f"{clip}.flac")
            lines.append(f"{clip} WORDS OF CLIP {n}")
            n += 1
        (folder / f"{speaker}-{chapter}.trans.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return corpus


def run(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPTS / "prepare_librispeech.py"), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_every_transcribed_clip_becomes_a_row_with_its_speaker_gender_and_text(tmp_path: Path) -> None:
    corpus = make_corpus(tmp_path / "in")
    out = tmp_path / "librispeech"
    done = run(corpus.parent, out)
    assert done.returncode == 0, done.stderr
    assert "4 clips of 3 speakers" in done.stdout
    with (out / "clips.tsv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    assert [r["clip"] for r in rows] == ["84-121123-0000", "19-198-0000", "19-198-0001", "26-495-0000"]
    assert [(r["speaker"], r["gender"], r["subset"]) for r in rows] == [
        ("84", "f", "dev-clean"),
        ("19", "f", "train-clean-100"),
        ("19", "f", "train-clean-100"),
        ("26", "m", "train-clean-100"),
    ]
    assert rows[1]["text"] == "WORDS OF CLIP 0"
    for r in rows:
        source = next(corpus.glob(f"*/*/*/{r['clip']}.flac"))
        assert (out / "flac" / f"{r['clip']}.flac").read_bytes() == source.read_bytes()
        assert 1.0 < float(r["seconds"]) < 10.0
    assert "CC BY 4.0" in (out / "README.md").read_text(encoding="utf-8")

    only = run(corpus, tmp_path / "librispeech2", "--subset", "dev-clean")
    assert only.returncode == 0 and "1 clips of 1 speakers" in only.stdout, only.stderr


@pytest.mark.parametrize("damage", ["not a corpus", "unknown subset", "a clip missing"])
def test_bad_input_is_told_in_one_line(tmp_path: Path, damage: str) -> None:
    corpus = make_corpus(tmp_path / "in")
    extra: list[str] = []
    if damage == "not a corpus":
        corpus = tmp_path  # (the corpus is one folder further down)
    elif damage == "unknown subset":
        extra = ["--subset", "train-clean-360"]
    else:
        next(corpus.glob("dev-clean/*/*/*.flac")).unlink()
    done = run(corpus, tmp_path / "librispeech", *extra)
    assert done.returncode == 2
    assert done.stderr.startswith("error: ") and done.stderr.count("\n") == 1, done.stderr
