"""Log-mel features, 10 ms a frame, the same offline and streaming.

Frame t covers the 25 ms window that ends at sample (t + 1) * 160, so it is
ready as soon as its own 10 ms hop has arrived (a streaming recogniser
waits for nothing more); before the start of the stream the window is
zeros. A Hann window, a 512-point FFT, 40 HTK-mel bands from 60 to
7600 Hz, and the natural log of their power plus a floor (so silence is a
finite value). `log_mel` (a whole recording) and `LogMelStream` (blocks
of any size) give identical frames: the stream runs `log_mel` on what it
holds.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

from lipsynch.client.audio.blocks import RATE

HOP = RATE // 100  # 160 samples: 10 ms
WINDOW = 400  # 25 ms
FFT = 512
BANDS = 40
LOW_HZ, HIGH_HZ = 60.0, 7600.0
FLOOR = 1e-7  # power floor, relative to a full-scale signal


def _mel(hz: np.ndarray) -> np.ndarray:
    mel: np.ndarray = 2595.0 * np.log10(1.0 + hz / 700.0)
    return mel


def _hz(mel: np.ndarray) -> np.ndarray:
    hz: np.ndarray = 700.0 * (10.0 ** (mel / 2595.0) - 1.0)
    return hz


@lru_cache(maxsize=1)
def mel_filters() -> np.ndarray:
    """(FFT/2 + 1, BANDS) triangular filters on the mel scale."""
    edges = _hz(np.linspace(_mel(np.array(LOW_HZ)), _mel(np.array(HIGH_HZ)), BANDS + 2))
    freqs = np.arange(FFT // 2 + 1) * RATE / FFT
    out = np.zeros((FFT // 2 + 1, BANDS))
    for b in range(BANDS):
        lo, mid, hi = edges[b], edges[b + 1], edges[b + 2]
        rise = (freqs - lo) / (mid - lo)
        fall = (hi - freqs) / (hi - mid)
        out[:, b] = np.maximum(0.0, np.minimum(rise, fall))
    return out


@lru_cache(maxsize=1)
def _window() -> np.ndarray:
    return np.hanning(WINDOW + 2)[1:-1]


def log_mel(samples: np.ndarray, history: np.ndarray | None = None) -> np.ndarray:
    """(len // HOP, BANDS) float32 log-mel frames of int16 (or float in [-1, 1]) `samples`.

    `history` is the WINDOW - HOP samples before `samples` (zeros when None:
    the start of a stream).
    """
    x = samples.astype(np.float64)
    if samples.dtype == np.int16:
        x = x / 32768.0
    if history is None:
        history = np.zeros(WINDOW - HOP)
    elif history.dtype == np.int16:
        history = history.astype(np.float64) / 32768.0
    frames = len(x) // HOP
    if frames == 0:
        return np.zeros((0, BANDS), dtype=np.float32)
    padded = np.concatenate([history.astype(np.float64), x[: frames * HOP]])
    view = np.lib.stride_tricks.sliding_window_view(padded, WINDOW)[::HOP][:frames]
    spectrum = np.fft.rfft(view * _window(), n=FFT)
    power = (spectrum.real**2 + spectrum.imag**2) / WINDOW
    log_frames: npt.NDArray[np.float32] = np.log(power @ mel_filters() + FLOOR).astype(np.float32)
    return log_frames


class LogMelStream:
    """Samples in any block size; the log-mel frames that became complete out."""

    def __init__(self) -> None:
        self._history = np.zeros(WINDOW - HOP)
        self._pending = np.zeros(0)
        self.frames = 0

    def feed(self, samples: np.ndarray) -> np.ndarray:
        x = samples.astype(np.float64)
        if samples.dtype == np.int16:
            x = x / 32768.0
        data = np.concatenate([self._pending, x]) if len(self._pending) else x
        whole = len(data) // HOP * HOP
        self._pending = data[whole:]
        if whole == 0:
            return np.zeros((0, BANDS), dtype=np.float32)
        out = log_mel(data[:whole], self._history)
        joined = np.concatenate([self._history, data[:whole]])
        self._history = joined[-(WINDOW - HOP) :]
        self.frames += len(out)
        return out
