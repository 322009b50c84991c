"""The whole speechocean762 corpus as a speech folder `lipsynch label` and `lipsynch train` read.

    .venv/bin/python scripts/prepare_speechocean762.py CORPUS OUT [--jobs 2]

CORPUS is a checkout of the corpus's public repository (`jimbozhang/speechocean762` on GitHub:
`WAVE/SPEAKERnnnn/*.WAV`, `train/` and `test/` with Kaldi's `text`, `utt2spk`, `spk2age`,
`spk2gender`, and `resource/lexicon.txt`). OUT receives what the project's speech folders hold:
`clips.tsv` (clip, speaker, gender, age, seconds, text), `flac/ID.flac` (the WAV's samples,
losslessly) and `lexicon.txt`. Name OUT's last part `speechocean762`: the committed speaker splits
(`client/analysis/model/splits.tsv`) are keyed by that name, so the development and test speakers'
other sentences stay out of training, and the speakers the splits do not list (the children, and
adults of the corpus's other half) are trained on.

Why: the speech folder the project ships holds the 12 longest sentences of 128 adults (2.1 h); the
corpus has 20 sentences of each of 250 speakers, children among them. Speech of more voices is
what raised the recogniser's accuracy most (see issue #20's notes in the model card).

Credit: Zhang et al., 2021, "speechocean762: An Open-Source Non-native English Speech Corpus For
Pronunciation Assessment", arXiv:2104.01378; free for commercial and non-commercial use,
Apache-2.0 by its maintainers' dataset card. OUT gets a README.md saying so.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
import wave
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import av
import numpy as np

CREDIT = """# speechocean762, the whole corpus

Made by `scripts/prepare_speechocean762.py` from the repository `jimbozhang/speechocean762`
(`WAVE/`, `train/`, `test/`, `resource/lexicon.txt`): every WAV as FLAC, samples unchanged.

Zhang et al., 2021, "speechocean762: An Open-Source Non-native English Speech Corpus For
Pronunciation Assessment", arXiv:2104.01378. Its README: "It is available for free download for
both commercial and non-commercial purposes." Its maintainers' dataset card gives the licence as
Apache-2.0. Credit the corpus and its paper where it is used.
"""


def read_kaldi(path: Path) -> dict[str, str]:
    """A Kaldi two-column file (key, then the rest of the line)."""
    out: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.split(None, 1)
        if parts:
            out[parts[0]] = parts[1].strip() if len(parts) > 1 else ""
    return out


def to_flac(job: tuple[str, str]) -> float:
    """Writes the WAV at `job[0]` as FLAC at `job[1]`; its duration in seconds."""
    source, target = job
    with wave.open(source, "rb") as w:
        if w.getsampwidth() != 2 or w.getnchannels() != 1 or w.getframerate() != 16000:
            raise ValueError(f"{source}: not 16 kHz 16-bit mono")
        samples = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
    with av.open(target, "w", format="flac") as out:
        stream = out.add_stream("flac", rate=16000, layout="mono")
        frame = av.AudioFrame.from_ndarray(samples.reshape(1, -1), format="s16", layout="mono")
        frame.sample_rate = 16000
        for packet in stream.encode(frame):
            out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    return len(samples) / 16000


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("corpus", type=Path, help="a checkout of the speechocean762 repository")
    parser.add_argument("out", type=Path, help="the speech folder to write (name it speechocean762)")
    parser.add_argument("--jobs", type=int, default=2, help="processes converting WAV to FLAC")
    args = parser.parse_args(argv)
    halves = [args.corpus / "train", args.corpus / "test"]
    for half in halves:
        for name in ("text", "utt2spk", "spk2age", "spk2gender"):
            if not (half / name).is_file():
                print(
                    f"error: {half / name} is missing: is {args.corpus} a speechocean762 checkout?",
                    file=sys.stderr,
                )
                return 2
    if args.out.name != "speechocean762":
        print(
            f"note: {args.out} is not named speechocean762, so the committed splits will not apply",
            file=sys.stderr,
        )
    rows: list[dict[str, str]] = []
    jobs: list[tuple[str, str]] = []
    (args.out / "flac").mkdir(parents=True, exist_ok=True)
    for half in halves:
        text, speaker = read_kaldi(half / "text"), read_kaldi(half / "utt2spk")
        age, gender = read_kaldi(half / "spk2age"), read_kaldi(half / "spk2gender")
        for clip in sorted(text):
            who = speaker[clip]
            wav = args.corpus / "WAVE" / f"SPEAKER{who}" / f"{clip}.WAV"
            if not wav.is_file():
                print(f"error: {wav} is missing", file=sys.stderr)
                return 2
            rows.append(
                {
                    "clip": clip,
                    "speaker": who,
                    "gender": gender.get(who, ""),
                    "age": age.get(who, ""),
                    "text": text[clip],
                }
            )
            jobs.append((str(wav), str(args.out / "flac" / f"{clip}.flac")))
    seconds: list[float] = []
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        for i, s in enumerate(pool.map(to_flac, jobs, chunksize=32)):
            seconds.append(s)
            if (i + 1) % 500 == 0 or i + 1 == len(jobs):
                print(f"[{i + 1}/{len(jobs)}] clips converted", file=sys.stderr, flush=True)
    with (args.out / "clips.tsv").open("w", encoding="utf-8", newline="") as f:
        columns = ["clip", "speaker", "gender", "age", "seconds", "text"]
        writer = csv.DictWriter(f, columns, delimiter="\t", lineterminator="\n")
        writer.writeheader()
        for row, s in zip(rows, seconds, strict=True):
            writer.writerow({**row, "seconds": f"{s:.3f}"})
    shutil.copyfile(args.corpus / "resource" / "lexicon.txt", args.out / "lexicon.txt")
    (args.out / "README.md").write_text(CREDIT, encoding="utf-8")
    speakers = {r["speaker"] for r in rows}
    print(f"{len(rows)} clips of {len(speakers)} speakers, {sum(seconds) / 3600:.2f} h, in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
