"""Labels from forced alignment, and a short training run: the loss falls, the seed reproduces it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.audio.blocks import RATE
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.measurement.reference import load_reference, spans_from_doc
from lipsynch.client.training.data import PHONES, LabelledClip, frame_targets, make_splits
from lipsynch.client.training.labelling import Labeller, phone_json, read_lexicon, transcript_words

from .conftest import LIBRIVOX

CLI = [sys.executable, "-m", "lipsynch.client.cli"]


def test_label_command_matches_the_corpus_alignments_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "labels"
    run = subprocess.run(
        [*CLI, "label", str(LIBRIVOX), "--out", str(out), "--check", "--jobs", "2"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, run.stderr
    assert "labelled 5 of 5 clips; set aside 0" in run.stdout
    within, total = map(int, run.stdout.split("boundaries within 20 ms ")[1].split()[0].split("/"))
    assert within >= 0.9 * total
    for clip in LIBRIVOX.glob("*.wav"):
        ours = load_reference(out / f"{clip.stem}.phone.json")
        theirs = load_reference(clip.with_name(clip.stem + ".phone.json"))
        assert [s.fu for s in ours if s.fu != "rest"][:20] == [s.fu for s in theirs if s.fu != "rest"][:20]
    speakers = (out / "speakers.tsv").read_text().splitlines()
    assert speakers[0] == "clip\tspeaker\tlabels" and len(speakers) == 6
    again = subprocess.run(
        [*CLI, "label", str(LIBRIVOX), "--out", str(out)], capture_output=True, text=True, timeout=120
    )
    assert again.returncode == 0 and "5 already done, 0 to label" in again.stderr


def test_label_command_refuses_a_missing_folder(tmp_path: Path) -> None:
    run = subprocess.run(
        [*CLI, "label", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode != 0 and "not a folder" in run.stderr and "Traceback" not in run.stderr


def test_a_wrong_transcript_or_an_unknown_word_is_set_aside_and_whisper_fills_in_missing_text() -> None:
    clip = sorted(LIBRIVOX.glob("*.wav"))[0]
    samples = read_audio_file(clip)
    labeller = Labeller()
    right = labeller.label(samples, clip.with_suffix(".txt").read_text())
    assert right.ok and right.text_source == "transcript"
    wrong = labeller.label(samples, "the quick brown fox jumps over the lazy dog and then some other words")
    assert not wrong.ok and ("score" in wrong.status or "failed" in wrong.status)
    unknown = labeller.label(samples, "and mister zorbleflax had then leisure")
    assert unknown.status == "not in the dictionary: zorbleflax"
    heard = labeller.label(samples, None)
    assert heard.ok and heard.text_source == "whisper" and heard.words[:3] == ("and", "mister", "john")
    assert labeller.label(samples[:800], "and").status == "too short"


def test_label_command_takes_transcripts_and_pronunciations_from_files(tmp_path: Path) -> None:
    clip = sorted(LIBRIVOX.glob("*.wav"))[0]
    folder = tmp_path / "speech"
    folder.mkdir()
    shutil.copyfile(clip, folder / clip.name)  # no transcript beside it
    words = transcript_words(clip.with_suffix(".txt").read_text())
    assert "mister" in words
    respelt = " ".join("mistr" if w == "mister" else w for w in words)
    texts, lexicon = tmp_path / "text.tsv", tmp_path / "lexicon.txt"
    texts.write_text(f"# credits\nclip\ttext\n{clip.stem}\t{respelt.upper()}\n")
    lexicon.write_text("# made by hand\nMISTR M IH S T ER\n")
    out = tmp_path / "labels"
    run = subprocess.run(
        [*CLI, "label", str(folder), "--out", str(out), "--jobs", "1"]
        + ["--text", str(texts), "--lexicon", str(lexicon)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert run.returncode == 0, run.stderr
    assert "labelled 1 of 1 clips; set aside 0" in run.stdout
    assert (out / "speakers.tsv").read_text().splitlines()[1].endswith("transcript+pocketsphinx")
    doc = json.loads((out / f"{clip.stem}.phone.json").read_text())
    assert doc["source"] == "transcript" and "mistr" in doc["t"].lower()


def test_a_corpus_lexicon_teaches_the_aligner_new_words() -> None:
    lexicon = read_lexicon("ZORBLEFLAX  Z AO1 R B AH0 L F L AE2 K S\nA AH0\n")
    assert lexicon["zorbleflax"][:3] == ["Z", "AO", "R"]
    labeller = Labeller(lexicon)
    assert labeller._known("zorbleflax") and not Labeller()._known("zorbleflax")
    assert transcript_words('Mister-John\'s "house", OK.') == ["mister", "john's", "house", "ok"]


def test_a_label_document_reads_back_as_the_same_spans_and_frame_targets() -> None:
    clip = sorted(LIBRIVOX.glob("*.wav"))[1]
    samples = read_audio_file(clip)
    result = Labeller().label(samples, clip.with_suffix(".txt").read_text())
    doc = json.loads(json.dumps(phone_json(result, len(samples) / RATE)))
    spans = spans_from_doc(doc, "label")
    assert abs(spans[0].start - result.phones[0].start) < 1e-3 and len(spans) >= len(result.phones) - 5
    targets = frame_targets(doc, len(samples) // 160)
    phones = [p for p in result.phones if p.name != "SIL"]
    middle = phones[len(phones) // 2]
    frame = int((middle.start + middle.end) / 2 / 0.01)
    assert PHONES[targets[frame]] == middle.name


def test_splits_keep_every_speaker_in_one_split_and_draw_from_both_sets() -> None:
    speakers = [("speechocean762", f"{i:04d}", 12) for i in range(128)]
    speakers += [("librispeech", str(1000 + i), 1) for i in range(251)]
    speakers += [("librispeech", str(5000 + i), 10) for i in range(10)]
    splits = make_splits(speakers, seed=20)
    assert splits == make_splits(speakers, seed=20) and splits != make_splits(speakers, seed=21)
    test = [k for k, v in splits.items() if v == "test"]
    assert len(test) >= 30 and {c for c, _ in test} == {"speechocean762", "librispeech"}
    assert set(splits) == {(c, s) for c, s, _ in speakers}


def test_the_committed_splits_have_at_least_30_test_speakers_from_both_sets() -> None:
    from lipsynch.client.training.data import read_splits

    splits = read_splits()
    test = [k for k, v in splits.items() if v == "test"]
    assert len(test) >= 30 and {c for c, _ in test} == {"speechocean762", "librispeech"}


@pytest.mark.slow
def test_a_short_training_run_lowers_its_loss_and_is_reproduced_by_its_seed_and_by_resuming(
    tmp_path: Path,
) -> None:
    pytest.importorskip("torch")
    from lipsynch.client.analysis.phone_net import load
    from lipsynch.client.training.augment import AugmentConfig
    from lipsynch.client.training.train import TrainConfig, train

    clips = [
        LabelledClip(w.stem, "librivox", "librivox", w, w.with_name(w.stem + ".phone.json"))
        for w in sorted(LIBRIVOX.glob("*.wav"))
    ]
    config = TrainConfig(
        seed=3,
        epochs=8,
        channels=12,
        dilations=(1, 2),
        lookahead=2,
        chunk=100,
        batch=4,
        lr=1e-2,
        threads=1,
        augment=AugmentConfig(opus=0.5, reverb=0.5),
    )
    quiet = lambda _: None  # noqa: E731
    first = train(clips[:4], clips[4:], tmp_path / "a", config, log=quiet)
    losses = [e["loss"] for e in first["epochs"]]  # type: ignore[index,union-attr]
    assert losses[-1] < losses[0] * 0.9  # from chance (ln 40 = 3.7) down
    second = train(clips[:4], clips[4:], tmp_path / "b", config, log=quiet)
    a, b = load(tmp_path / "a" / "last.npz"), load(tmp_path / "b" / "last.npz")
    assert all(np.array_equal(a.w[k], b.w[k]) for k in a.w)
    assert all(  # the same figures, times aside
        {k: v for k, v in x.items() if k != "seconds"} == {k: v for k, v in y.items() if k != "seconds"}
        for x, y in zip(first["epochs"], second["epochs"], strict=True)
    )  # type: ignore[arg-type]
    train(clips[:4], clips[4:], tmp_path / "c", config, log=quiet, stop_after=3)
    train(clips[:4], clips[4:], tmp_path / "c", config, resume=True, log=quiet)
    c = load(tmp_path / "c" / "last.npz")
    assert all(np.allclose(a.w[k], c.w[k], atol=1e-6) for k in a.w)


@pytest.mark.slow
def test_a_fine_tune_with_the_face_loss_starts_from_a_checkpoint_and_reproduces(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from lipsynch.client.analysis.phone_net import load
    from lipsynch.client.training.augment import AugmentConfig
    from lipsynch.client.training.train import TrainConfig, train

    clips = [
        LabelledClip(w.stem, "librivox", "librivox", w, w.with_name(w.stem + ".phone.json"))
        for w in sorted(LIBRIVOX.glob("*.wav"))
    ]
    base = TrainConfig(
        seed=3, epochs=3, channels=12, dilations=(1, 2), lookahead=2, chunk=100, batch=4, lr=1e-2, threads=1
    )
    quiet = lambda _: None  # noqa: E731
    train(clips[:4], clips[4:], tmp_path / "base", replace(base, augment=AugmentConfig(noise=0.0)), log=quiet)
    tune = replace(base, face_weight=0.5, lr=3e-3, augment=AugmentConfig(noise=0.0))
    init = tmp_path / "base" / "checkpoint.pt"
    first = train(clips[:4], clips[4:], tmp_path / "a", tune, log=quiet, init=init)
    rows = first["epochs"]
    assert first["init"] == str(init)
    assert all(r["face_loss"] > 0 for r in rows)  # type: ignore[union-attr,index]
    train(clips[:4], clips[4:], tmp_path / "b", tune, log=quiet, init=init)
    a, b = load(tmp_path / "a" / "last.npz"), load(tmp_path / "b" / "last.npz")
    assert all(np.array_equal(a.w[k], b.w[k]) for k in a.w)
    cold = train(clips[:4], clips[4:], tmp_path / "cold", tune, log=quiet)
    assert cold["epochs"][0]["loss"] > rows[0]["loss"]  # type: ignore[index]


def test_the_face_loss_weighs_a_look_alike_less_than_a_different_mouth() -> None:
    torch = pytest.importorskip("torch")
    from lipsynch.client.training.train import class_poses, face_loss

    poses_np, posed_np = class_poses()
    poses, posed = torch.tensor(poses_np, dtype=torch.float32), torch.tensor(posed_np, dtype=torch.float32)
    assert not posed_np[PHONES.index("HH")] and posed_np[PHONES.index("AA")]

    def loss(guess: str, label: str) -> float:
        logits = torch.full((1, len(PHONES), 1), -30.0)
        logits[0, PHONES.index(guess), 0] = 30.0
        return float(face_loss(logits, torch.tensor([[PHONES.index(label)]]), poses, posed))

    assert loss("AA", "AA") < 1e-6 and loss("B", "M") < 1e-6  # the same mouth
    assert 0 < loss("AH", "AA") < loss("P", "AA")  # AH looks like AA, p does not
    assert loss("P", "HH") == 0.0  # h shows no pose of its own: not scored
