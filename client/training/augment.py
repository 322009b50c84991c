"""What a call does to a voice, applied at random to training speech (seeded).

Each clip of each epoch gets its own draw (`Augmenter.apply(samples, rng)`):
the Opus round trip a call's audio takes, reverberation, a level change,
noise of the kinds `eval --snr` uses (white, pink, fan, keyboard, babble
from other clips) at 0-30 dB, a telephone band, clipping, or nothing. The
labels do not change: every step keeps the samples in time (the Opus
decoder's fixed delay is taken back out).

Encoding is the costly step (1.1 ms of CPU per 20 ms frame, two thirds of
an epoch's preparation), so a clip's round trip is made once, of the clean
recording, and kept (`key`): the rest of the chain is drawn on top of it,
so the noise of such a clip has not been through the codec itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from lipsynch.client.audio.blocks import RATE
from lipsynch.client.measurement.noise import NOISE_KINDS, mix_at_snr, noise_signal, telephone, to_int16


@dataclass(frozen=True)
class AugmentConfig:
    clean: float = 0.15  # share of clips left exactly as recorded
    noise: float = 0.7
    snr_db: tuple[float, float] = (0.0, 30.0)
    gain_db: tuple[float, float] = (-25.0, 6.0)  # level relative to the recording
    reverb: float = 0.25
    rt60_s: tuple[float, float] = (0.15, 0.7)
    telephone: float = 0.08
    opus: float = 0.2
    clip: float = 0.05


def reverberate(x: np.ndarray, rng: np.random.Generator, rt60: float) -> np.ndarray:
    """`x` in a synthetic room: exponentially decaying noise as the impulse response, direct path first."""
    n = int(rt60 * RATE)
    t = np.arange(n) / RATE
    ir = rng.standard_normal(n) * np.exp(-6.9 * t / rt60)
    ir[0] = 1.0 / max(1e-3, float(rng.uniform(0.3, 1.0)))  # direct-to-reverberant ratio
    ir /= np.sqrt(np.sum(ir**2))
    size = 1 << int(np.ceil(np.log2(len(x) + n)))
    y = np.fft.irfft(np.fft.rfft(x, size) * np.fft.rfft(ir, size), size)[: len(x)]
    peak = np.max(np.abs(y)) if len(y) else 0.0
    ref = np.max(np.abs(x)) if len(x) else 0.0
    return y * (ref / peak) if peak > 0 else y


def opus_round_trip(x: np.ndarray, bitrate: int = 20000) -> np.ndarray:
    """`x` (int16) encoded to Opus in 20 ms frames and decoded, as a call's audio is, kept in time."""
    from lipsynch.client.media.opus import FRAME_SAMPLES, OpusDecoder, OpusEncoder

    enc, dec = OpusEncoder(bitrate=bitrate), OpusDecoder()
    pad = (-len(x)) % FRAME_SAMPLES + FRAME_SAMPLES * 2
    data = np.concatenate([x, np.zeros(pad, dtype=np.int16)])
    out = [dec.decode(enc.encode(data[i : i + FRAME_SAMPLES])) for i in range(0, len(data), FRAME_SAMPLES)]
    y = np.concatenate(out)
    delay = _opus_delay()
    return y[delay : delay + len(x)]


_DELAY: list[int] = []


def _opus_delay() -> int:
    """The round trip's delay in samples, measured once with a click."""
    if not _DELAY:
        from lipsynch.client.media.opus import FRAME_SAMPLES, OpusDecoder, OpusEncoder

        enc, dec = OpusEncoder(), OpusDecoder()
        x = np.zeros(FRAME_SAMPLES * 10, dtype=np.int16)
        x[FRAME_SAMPLES * 2 : FRAME_SAMPLES * 2 + 40] = (8000 * np.hanning(40)).astype(np.int16)
        y = np.concatenate(
            [dec.decode(enc.encode(x[i : i + FRAME_SAMPLES])) for i in range(0, len(x), FRAME_SAMPLES)]
        ).astype(np.float64)
        corr = np.correlate(y, x.astype(np.float64), mode="full")[len(x) - 1 :]
        _DELAY.append(int(np.argmax(corr[: FRAME_SAMPLES * 4])))
    return _DELAY[0]


class Augmenter:
    """Draws and applies one augmentation chain per call; `babble` are other clips' samples."""

    def __init__(
        self,
        config: AugmentConfig | None = None,
        babble: Sequence[np.ndarray] = (),
        opus_cache: dict[str, np.ndarray] | None = None,
    ) -> None:
        self.config = config or AugmentConfig()
        self.babble = list(babble)
        self._opus = opus_cache if opus_cache is not None else {}

    def apply(self, samples: np.ndarray, rng: np.random.Generator, key: str | None = None) -> np.ndarray:
        c = self.config
        if rng.random() < c.clean or len(samples) < RATE // 10:
            return samples
        if rng.random() < c.opus:
            if key is None:
                samples = opus_round_trip(samples)
            else:
                if key not in self._opus:
                    self._opus[key] = opus_round_trip(samples)
                samples = self._opus[key]
        x = samples.astype(np.float64)
        if rng.random() < c.reverb:
            x = reverberate(x, rng, float(rng.uniform(*c.rt60_s)))
        x = to_int16(x * 10 ** (rng.uniform(*c.gain_db) / 20))
        if rng.random() < c.noise and np.any(x):
            kinds = [k for k in NOISE_KINDS if k != "babble" or self.babble]
            kind = kinds[int(rng.integers(len(kinds)))]
            picks: npt.NDArray[np.int64] | list[int] = (
                rng.integers(0, len(self.babble), 5) if kind == "babble" else []
            )
            sources = [self.babble[int(i)] for i in picks]
            noise = noise_signal(kind, len(x), int(rng.integers(2**31)), sources)
            try:
                x = mix_at_snr(x, noise, float(rng.uniform(*c.snr_db)))
            except ValueError:  # a silent clip: no SNR to set
                pass
        if rng.random() < c.telephone:
            x = telephone(x)
        if rng.random() < c.clip:
            x = to_int16(x.astype(np.float64) * 10 ** (rng.uniform(6, 18) / 20))
        return x
