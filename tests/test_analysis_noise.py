"""Seeded noise at a chosen SNR, the front end (WebRTC noise suppression, VAD gate), bad recordings."""

from __future__ import annotations

import json
import wave
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.analysis.frontend import WEBRTC_DELAY, FrontEnd, FrontEndConfig
from lipsynch.client.audio import read_audio_file
from lipsynch.client.cli import main
from lipsynch.client.measurement.evaluation import NoiseSpec, find_clips, speaker_totals, stream_events
from lipsynch.client.measurement.noise import (
    active_power,
    at_dbfs,
    clipped,
    dc_offset,
    level_jump,
    mix_at_snr,
    noise_signal,
    peak_dbfs,
    telephone,
)
from lipsynch.client.measurement.reference import lab_phones, load_reference
from lipsynch.client.measurement.scores import final_spans, open_mouth_seconds, trajectory_error
from lipsynch.common.errors import InvalidInput

DATA = Path(__file__).parent / "data" / "librivox"
CLIP = DATA / "sense_and_sensibility_01_austen_64kb-0880.wav"
REF = DATA / "sense_and_sensibility_01_austen_64kb-0880.phone.json"


def _band_power(x: np.ndarray, lo: float, hi: float) -> float:
    """Mean power per Hz between `lo` and `hi`."""
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), 1 / 16000)
    return float(spectrum[(f >= lo) & (f < hi)].mean())


def test_noise_is_seeded_unit_rms_and_coloured() -> None:
    white = noise_signal("white", 16000, 3)
    assert np.array_equal(white, noise_signal("white", 16000, 3))
    assert not np.array_equal(white, noise_signal("white", 16000, 4))
    pink = noise_signal("pink", 16000, 3)
    for x in (white, pink, noise_signal("fan", 16000, 3), noise_signal("keyboard", 16000, 3)):
        assert np.sqrt(np.mean(x**2)) == pytest.approx(1.0)
    # white: as much power per Hz high as low; pink: far more low
    assert _band_power(white, 4000, 8000) == pytest.approx(_band_power(white, 0, 4000), rel=0.15)
    assert _band_power(pink, 100, 500) > 5 * _band_power(pink, 4000, 8000)


def test_babble_needs_speech_and_unknown_kinds_are_refused() -> None:
    with pytest.raises(InvalidInput, match="babble"):
        noise_signal("babble", 1000, 0)
    speech = read_audio_file(CLIP)
    babble = noise_signal("babble", 8000, 0, [speech])
    assert np.sqrt(np.mean(babble**2)) == pytest.approx(1.0)
    with pytest.raises(InvalidInput, match="unknown noise"):
        noise_signal("rain", 1000, 0)


@pytest.mark.parametrize("snr", [20.0, 10.0, 0.0])
def test_mix_at_snr_sets_the_ratio_over_speech_frames(snr: float) -> None:
    speech = read_audio_file(CLIP)
    noise = noise_signal("pink", len(speech), 1)
    mixed = mix_at_snr(speech, noise, snr)
    added = mixed.astype(np.float64) - speech
    measured = 10 * np.log10(active_power(speech) / np.mean(added**2))
    assert measured == pytest.approx(snr, abs=0.1)


def test_front_end_keeps_length_and_media_time() -> None:
    speech = read_audio_file(CLIP)[: 16000 * 2 + 77]
    for config in (
        FrontEndConfig(),
        FrontEndConfig(noise_suppression=2, vad_mode=-1),
        FrontEndConfig(highpass_hz=60, vad_mode=-1),
    ):
        front = FrontEnd(config)
        out = np.concatenate(
            [front.process(speech[i : i + 333]) for i in range(0, len(speech), 333)] + [front.finish()]
        )
        assert len(out) == len(speech)
        lags = [
            float(np.dot(speech[2000:28000].astype(float), out[2000 + k : 28000 + k].astype(float)))
            for k in range(-20, 21)
        ]
        assert int(np.argmax(lags)) - 20 == 0  # the 6 ms of the WebRTC pipe are taken out
    assert WEBRTC_DELAY == 96


def test_noise_suppression_and_gate_quieten_noise_but_not_speech() -> None:
    speech = read_audio_file(CLIP)
    hiss = at_dbfs(noise_signal("white", len(speech), 2), -40)
    for config in (FrontEndConfig(noise_suppression=2, vad_mode=-1), FrontEndConfig(vad_mode=3)):
        quiet = FrontEnd(config)
        out = np.concatenate([quiet.process(hiss), quiet.finish()]).astype(np.float64)
        assert np.mean(out[8000:] ** 2) < 0.1 * np.mean(hiss.astype(np.float64)[8000:] ** 2)  # 10 dB down
        loud = FrontEnd(config)
        kept = np.concatenate([loud.process(speech), loud.finish()]).astype(np.float64)
        assert active_power(kept) > 0.3 * active_power(speech)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["white", "keyboard"])
def test_noise_alone_keeps_the_mouth_shut(kind: str) -> None:
    noise = at_dbfs(noise_signal(kind, 30 * 16000, 7), -40)
    events, cpu = stream_events(noise)
    assert open_mouth_seconds(final_spans(events), 30.0) < 0.5
    assert cpu / 30 < 1.0  # it keeps up with real time (RTF is the analysis benchmark's figure)


@pytest.mark.slow
def test_bad_recordings_are_analysed(tmp_path: Path) -> None:
    speech = read_audio_file(CLIP)
    duration = len(speech) / 16000
    reference = load_reference(REF)
    shut = trajectory_error([], reference, duration).jaw_rmse
    for damaged in (
        clipped(speech),
        dc_offset(speech),
        level_jump(speech),
        telephone(speech),
        peak_dbfs(speech, -30),
        peak_dbfs(speech, -6),
    ):
        events, _ = stream_events(damaged)
        assert trajectory_error(final_spans(events), reference, duration).jaw_rmse < 0.75 * shut
    # a real 8 kHz file is converted on reading
    path = tmp_path / "phone.wav"
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(8000)
        w.writeframes(speech[::2].tobytes())
    assert abs(len(read_audio_file(path)) - len(speech)) <= 2


def test_eval_in_noise_per_speaker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("0880", "0930"):
        for ext in (".wav", ".phone.json"):
            src = DATA / f"sense_and_sensibility_01_austen_64kb-{name}{ext}"
            (tmp_path / f"{name}{ext}").write_bytes(src.read_bytes())
    (tmp_path / "speakers.tsv").write_text(
        "clip\tspeaker\tlabels\n0880\tone\tpocketsphinx\n0930\ttwo\tpocketsphinx\n"
    )
    clips = find_clips([tmp_path])
    assert [(c.speaker, c.labels) for c in clips] == [("one", "pocketsphinx"), ("two", "pocketsphinx")]
    out = tmp_path / "scores.json"
    assert (
        main(["eval", str(tmp_path), "--snr", "10", "--noise", "babble", "--no-offline", "--json", str(out)])
        == 0
    )
    printed = capsys.readouterr().out
    assert "babble at 10 dB" in printed and "per speaker" in printed
    doc = json.loads(out.read_text())
    assert doc["noise"] == {"snr_db": 10.0, "kind": "babble", "seed": 0}
    assert [s["name"] for s in doc["speakers"]] == ["one", "two"]
    assert sum(s["closures"] for s in doc["speakers"]) == doc["total"]["streaming"]["closures"]
    assert [s["name"] for s in doc["references"]] == ["pocketsphinx"]
    assert speaker_totals([]) == []


def test_eval_refuses_bad_noise_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(CLIP), "--snr", "10", "--noise", "rain"]) != 0
    assert main(["eval", str(CLIP), "--snr", "nan"]) != 0
    err = capsys.readouterr().err
    assert "--noise rain" in err and "--snr nan" in err and "Traceback" not in err


def test_noise_spec_applies_the_same_noise_to_the_same_clip() -> None:
    speech = read_audio_file(CLIP)
    spec = NoiseSpec(15.0, "pink", seed=5)
    assert np.array_equal(spec.apply("a", speech), spec.apply("a", speech))
    assert not np.array_equal(spec.apply("a", speech), spec.apply("b", speech))


def test_festival_labels() -> None:
    text = "separator ;\nnfields 1\n#\n 0.170 125 pau\n 0.260 125 ax\n 0.330 125 m\n 0.500 125 ssil\n"
    assert lab_phones(text, "x.lab") == [
        ("SIL", 0.0, 0.17),
        ("AH", 0.17, 0.26),
        ("M", 0.26, 0.33),
        ("SIL", 0.33, 0.5),
    ]
    with pytest.raises(InvalidInput, match="line 1"):
        lab_phones("0.5 125\n", "x.lab")
    with pytest.raises(InvalidInput, match="no labels"):
        lab_phones("#\n", "x.lab")
