"""Opus through PyAV's libopus: real encode and decode of a bundled recording."""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.media.opus import FRAME_SAMPLES, OpusDecoder, OpusEncoder
from lipsynch.common.errors import AudioFormatError, InvalidInput

CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0870.wav"


def _speech(seconds: float = 3.0) -> np.ndarray:
    with wave.open(str(CLIP), "rb") as w:
        data = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.int16)
    n = int(seconds * 16000) // FRAME_SAMPLES * FRAME_SAMPLES
    return data[:n]


def _envelope(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.convolve(x.astype(float) ** 2, np.ones(320) / 320, "valid"))


def _best_alignment(a: np.ndarray, b: np.ndarray, max_lag: int = 400) -> int:
    scores = [
        np.dot(a[: len(a) - max_lag].astype(float), b[lag : lag + len(a) - max_lag].astype(float))
        for lag in range(max_lag)
    ]
    return int(np.argmax(scores))


def _roundtrip(samples: np.ndarray, lost: frozenset[int] = frozenset()) -> tuple[np.ndarray, list[bytes]]:
    enc, dec = OpusEncoder(), OpusDecoder()
    packets = [enc.encode(samples[i : i + FRAME_SAMPLES]) for i in range(0, len(samples), FRAME_SAMPLES)]
    out = [dec.decode(None if k in lost else p) for k, p in enumerate(packets)]
    for block in out:
        assert block.shape == (FRAME_SAMPLES,) and block.dtype == np.int16
    return np.concatenate(out), packets


def test_speech_survives_encode_and_decode_at_about_20_kbit() -> None:
    x = _speech()
    y, packets = _roundtrip(x)
    kbps = sum(len(p) for p in packets) * 8 / (len(x) / 16000) / 1000
    assert 14.0 < kbps < 24.0
    lag = _best_alignment(x, y)
    assert 90 <= lag <= 130  # Opus look-ahead (6.5 ms) plus the decimator
    corr = np.corrcoef(_envelope(x[: len(x) - lag]), _envelope(y[lag:]))[0, 1]
    assert corr > 0.98


def test_lost_packets_are_concealed_not_silenced() -> None:
    x = _speech()
    lost = frozenset({40, 41, 90})
    y, _ = _roundtrip(x, lost)
    clean, _ = _roundtrip(x)
    for k in lost:
        block = y[k * FRAME_SAMPLES : (k + 1) * FRAME_SAMPLES]
        speech_there = np.abs(clean[k * FRAME_SAMPLES : (k + 1) * FRAME_SAMPLES]).max() > 500
        if speech_there:
            assert np.abs(block).max() > 50  # packet-loss concealment, not zeros
    # outside the losses (and the recovery after them) the output is the same
    assert np.array_equal(y[: 40 * FRAME_SAMPLES], clean[: 40 * FRAME_SAMPLES])


def test_loss_before_any_packet_decodes_as_silence() -> None:
    dec = OpusDecoder()
    block = dec.decode(None)
    assert block.shape == (FRAME_SAMPLES,) and not block.any()
    assert dec.concealed == 1


def test_bad_blocks_and_settings_are_refused_with_clear_errors() -> None:
    enc = OpusEncoder()
    with pytest.raises(AudioFormatError, match="320 mono samples"):
        enc.encode(np.zeros(300, dtype=np.int16))
    with pytest.raises(AudioFormatError, match="int16"):
        enc.encode(np.zeros(320, dtype=np.float32))
    with pytest.raises(InvalidInput, match="bitrate"):
        OpusEncoder(bitrate=1000)
    with pytest.raises(InvalidInput, match="Hz"):
        OpusEncoder(rate=44100)
    with pytest.raises(AudioFormatError, match="empty"):
        OpusDecoder().decode(b"")
