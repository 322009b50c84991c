"""Seeded noise, mixed into speech at a chosen SNR, so that any corpus can be scored in noise.

Pure functions on int16 / float arrays at 16 kHz, no I/O (a noise FILE is
read by the caller). The same seed always gives the same noise.

- **SNR** is the active speech level over the noise level: the speech power
  is taken over its speech frames only (10 ms frames within 35 dB of the
  loudest, a simple stand-in for ITU-T P.56's active level), so pauses in a
  clip do not make the noise louder than the figure says.
- **Kinds**: ``white``; ``pink`` (1/f power, the usual stand-in for room
  noise); ``fan`` (brown noise with a hum, most of its power below 500 Hz);
  ``keyboard`` (clicks: short decaying bursts at random times); ``babble``
  (five talkers summed, cut from the corpus's own speech at random offsets
  and played backwards, so that no word of it can be recognised).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from lipsynch.client.audio.blocks import RATE
from lipsynch.common.errors import InvalidInput

NOISE_KINDS = ("white", "pink", "fan", "keyboard", "babble")
FRAME = RATE // 100
ACTIVE_RANGE_DB = 35.0
BABBLE_TALKERS = 5


def seed_for(name: str, seed: int) -> int:
    """A stable per-clip seed (the same clip gets the same noise in every run)."""
    return (zlib.crc32(name.encode("utf-8")) ^ (seed * 0x9E3779B1)) & 0xFFFFFFFF


def _unit(x: np.ndarray) -> np.ndarray:
    rms = float(np.sqrt(np.mean(x**2))) if len(x) else 0.0
    return x / rms if rms > 0 else x


def _shaped(n: int, rng: np.random.Generator, exponent: float) -> np.ndarray:
    """Gaussian noise whose power falls as f**-exponent (0 white, 1 pink, 2 brown)."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1 / RATE)
    f[0] = f[1] if n > 1 else 1.0
    spectrum *= np.maximum(f, 20.0) ** (-exponent / 2)
    return np.fft.irfft(spectrum, n)


def _keyboard(n: int, rng: np.random.Generator) -> np.ndarray:
    out = np.zeros(n)
    click = int(0.012 * RATE)
    decay = np.exp(-np.arange(click) / (0.002 * RATE))
    t = 0
    while True:
        t += int(rng.exponential(0.18) * RATE) + int(0.04 * RATE)  # about 5 keys a second
        if t + click >= n:
            break
        out[t : t + click] += rng.standard_normal(click) * decay * rng.uniform(0.5, 1.0)
    return out


def _babble(n: int, rng: np.random.Generator, sources: Sequence[np.ndarray]) -> np.ndarray:
    speech = [s.astype(np.float64) for s in sources if len(s) > RATE // 2]
    if not speech:
        raise InvalidInput("babble noise needs speech to make it from (a corpus of at least one clip)")
    pool = np.concatenate(speech)[::-1]
    out = np.zeros(n)
    for _ in range(BABBLE_TALKERS):
        start = int(rng.integers(0, len(pool)))
        idx = (start + np.arange(n)) % len(pool)
        out += _unit(pool[idx])
    return out


def noise_signal(
    kind: str,
    n: int,
    seed: int,
    babble_sources: Sequence[np.ndarray] = (),
    file_samples: np.ndarray | None = None,
) -> np.ndarray:
    """`n` samples of unit-RMS noise of `kind` (or of `file_samples`, looped from a seeded offset)."""
    rng = np.random.default_rng(seed)
    if n <= 0:
        return np.zeros(0)
    if file_samples is not None:
        if len(file_samples) == 0:
            raise InvalidInput("the noise file has no samples")
        start = int(rng.integers(0, len(file_samples)))
        x = file_samples.astype(np.float64)[(start + np.arange(n)) % len(file_samples)]
    elif kind == "white":
        x = rng.standard_normal(n)
    elif kind == "pink":
        x = _shaped(n, rng, 1.0)
    elif kind == "fan":
        t = np.arange(n) / RATE
        hum = np.sin(2 * np.pi * 100 * t) + 0.5 * np.sin(2 * np.pi * 200 * t)
        x = _unit(_shaped(n, rng, 2.0)) + 0.3 * hum
    elif kind == "keyboard":
        x = _keyboard(n, rng)
    elif kind == "babble":
        x = _babble(n, rng, babble_sources)
    else:
        raise InvalidInput(f"unknown noise {kind!r} (one of {', '.join(NOISE_KINDS)}, or a file)")
    x = x - float(np.mean(x))
    if not np.any(x):
        raise InvalidInput("the noise is silent")
    return _unit(x)


def active_power(samples: np.ndarray) -> float:
    """Mean power of the 10 ms frames within 35 dB of the loudest one (0 for silence)."""
    x = samples.astype(np.float64)
    frames = len(x) // FRAME
    if frames == 0:
        return float(np.mean(x**2)) if len(x) else 0.0
    power = np.mean(x[: frames * FRAME].reshape(frames, FRAME) ** 2, axis=1)
    top = float(power.max())
    if top <= 0:
        return 0.0
    active = power[power >= top * 10 ** (-ACTIVE_RANGE_DB / 10)]
    return float(active.mean())


def to_int16(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.clip(np.round(x), -32768, 32767).astype(np.int16)
    return out


def mix_at_snr(speech: np.ndarray, noise: np.ndarray, snr_db: float) -> np.ndarray:
    """`speech` with unit-RMS `noise` scaled to `snr_db` below its active level, as int16 (clipped)."""
    if len(noise) != len(speech):
        raise InvalidInput("noise and speech must be the same length")
    p = active_power(speech)
    if p <= 0:
        raise InvalidInput("the clip is silent: no SNR can be set")
    gain = np.sqrt(p / 10 ** (snr_db / 10))
    return to_int16(speech.astype(np.float64) + gain * noise)


def at_dbfs(noise: np.ndarray, dbfs: float) -> np.ndarray:
    """Unit-RMS `noise` as int16 at an RMS level of `dbfs` (0 dBFS: an RMS of full scale, 32767)."""
    return to_int16(noise * 32767 * 10 ** (dbfs / 20))


# -- other ways a recording goes wrong (scored by scripts/bench_analysis.py --frontend) ----------------


def peak_dbfs(samples: np.ndarray, dbfs: float) -> np.ndarray:
    """`samples` scaled so that the peak is at `dbfs` (a quiet or a loud talker)."""
    peak = float(np.max(np.abs(samples.astype(np.float64)))) if len(samples) else 0.0
    if peak <= 0:
        return samples.copy()
    return to_int16(samples.astype(np.float64) * (32767 * 10 ** (dbfs / 20) / peak))


def level_jump(samples: np.ndarray, db: float = 30.0) -> np.ndarray:
    """The first half `db` quieter than the second: someone leaning into the microphone."""
    x = samples.astype(np.float64)
    half = len(x) // 2
    x[:half] *= 10 ** (-db / 20)
    return to_int16(x)


def clipped(samples: np.ndarray, gain_db: float = 12.0) -> np.ndarray:
    """`samples` amplified by `gain_db` into hard clipping at full scale."""
    return to_int16(samples.astype(np.float64) * 10 ** (gain_db / 20))


def dc_offset(samples: np.ndarray, offset: int = 3000) -> np.ndarray:
    return to_int16(samples.astype(np.float64) + offset)


def telephone(samples: np.ndarray) -> np.ndarray:
    """300-3400 Hz and 8-bit mu-law, as 8 kHz telephone audio sounds once brought back to 16 kHz."""
    spectrum = np.fft.rfft(samples.astype(np.float64))
    f = np.fft.rfftfreq(len(samples), 1 / RATE)
    spectrum[(f < 300) | (f > 3400)] = 0
    x = np.fft.irfft(spectrum, len(samples)) / 32768
    mu = 255.0
    y = np.sign(x) * np.log1p(mu * np.minimum(np.abs(x), 1.0)) / np.log1p(mu)
    y = np.round(y * 127) / 127
    x = np.sign(y) * np.expm1(np.abs(y) * np.log1p(mu)) / mu
    return to_int16(x * 32768)
