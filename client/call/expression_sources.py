"""Where expression events come from: keys, a script, and the voice itself.

All three produce `ExpressionEvent`s stamped in the sender's media time, so
the receiver poses them against the same audio clock as the lips. Each
source is a pure class; the call feeds it and sends what it returns.

- `KeyExpressions`: keys 1-6 of a live call, each an expression with an
  attack, a hold and a release.
- `load_expression_script`: a JSON timeline, for recordings and tests.
- `BlinkGenerator`: blinks at a natural rate (about 17 a minute, with the
  irregular intervals people have), seeded so runs repeat.
- `BrowRaiser`: brows up on stressed, high-pitched vowels: the loudness and
  pitch of each vowel FU against the speaker's running statistics.
"""

from __future__ import annotations

import json
import math
import random
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsynch.common.errors import InvalidSpec
from lipsynch.common.events import ExpressionEvent, FuEvent
from lipsynch.common.expressions import check_expression_name
from lipsynch.common.fu import PAPER_DIPHTHONGS, PAPER_PHONEMES

#: Keys 1-6 of a live call.
KEY_EXPRESSIONS: dict[str, str] = {
    "1": "smile", "2": "surprise", "3": "frown", "4": "sadness", "5": "anger", "6": "blink",
}  # fmt: skip

VOWELS = frozenset({"AA", "AE", "AH", "AO", "AX", "EH", "ER", "IH", "IY", "UH", "UW"} | set(PAPER_DIPHTHONGS))
assert VOWELS <= set(PAPER_PHONEMES) | set(PAPER_DIPHTHONGS)


def envelope(
    start: float, peak: float, attack: float, hold: float, release: float
) -> tuple[tuple[float, float], ...]:
    """Attack to `peak`, hold, release to 0: the shape of a deliberate expression."""
    return (
        (start, 0.0),
        (start + attack, peak),
        (start + attack + hold, peak),
        (start + attack + hold + release, 0.0),
    )


class _Sequencer:
    def __init__(self, first: int = 0) -> None:
        self._next = first

    def __call__(self) -> int:
        value = self._next
        self._next += 1
        return value


class KeyExpressions:
    """Keys 1-6 to expression events at the sender's current media time."""

    def __init__(self, intensity: float = 0.8, seq_base: int = 1_000_000) -> None:
        self.intensity = intensity
        self._seq = _Sequencer(seq_base)

    def press(self, key: str, media_time: float) -> ExpressionEvent | None:
        """The event for key `key` ("1".."6", or the expression's name), None for other keys."""
        name = KEY_EXPRESSIONS.get(key, key if key in KEY_EXPRESSIONS.values() else None)
        if name is None:
            return None
        if name == "blink":
            points = envelope(media_time, 1.0, 0.08, 0.05, 0.15)
        else:
            points = envelope(media_time, self.intensity, 0.2, 1.2, 0.5)
        return ExpressionEvent(name, points, seq=self._seq())


def load_expression_script(path: str | Path) -> list[ExpressionEvent]:
    """A JSON list of expressions, each either

    ``{"name": "smile", "start": 1.0, "end": 2.5, "intensity": 0.6}`` (with
    optional ``"attack"``/``"release"`` seconds, default 0.2/0.4), or
    ``{"name": "blink", "points": [[t, intensity], ...]}``.
    """
    path = Path(path)
    try:
        items = json.loads(path.read_text())
    except FileNotFoundError:
        raise InvalidSpec(f"expression script {path} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidSpec(f"expression script {path} is not readable JSON: {exc}") from None
    if not isinstance(items, list):
        raise InvalidSpec(f"expression script {path}: expected a JSON list of expressions")
    events = []
    for i, item in enumerate(items):
        where = f"expression script {path}, item {i}"
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            raise InvalidSpec(f"{where}: expected an object with a 'name'")
        try:
            check_expression_name(item["name"])
            if "points" in item:
                points = tuple((float(t), float(v)) for t, v in item["points"])
            else:
                start, end = float(item["start"]), float(item["end"])
                intensity = float(item.get("intensity", 1.0))
                attack = float(item.get("attack", 0.2))
                release = float(item.get("release", 0.4))
                if end <= start:
                    raise InvalidSpec(f"{where}: 'end' must be after 'start'")
                hold = max(0.0, end - start - attack)
                points = envelope(start, intensity, min(attack, end - start), hold, release)
            events.append(ExpressionEvent(item["name"], points, seq=2_000_000 + i))
        except InvalidSpec:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidSpec(f"{where}: {exc}") from None
    return sorted(events, key=lambda e: e.start)


class BlinkGenerator:
    """Blinks at a natural rate: gamma-distributed intervals, mean `mean_interval` s."""

    def __init__(self, mean_interval: float = 3.5, seed: int = 7, start: float = 1.0) -> None:
        self._rng = random.Random(seed)
        self._mean = mean_interval
        self._next = start + self._interval()
        self._seq = _Sequencer(3_000_000)

    def _interval(self) -> float:
        shape = 3.0
        return max(0.8, self._rng.gammavariate(shape, self._mean / shape))

    def advance(self, media_time: float) -> list[ExpressionEvent]:
        """Blinks that start at or before `media_time` and were not yet produced."""
        out = []
        while self._next <= media_time:
            out.append(ExpressionEvent("blink", envelope(self._next, 1.0, 0.07, 0.04, 0.14), seq=self._seq()))
            self._next += self._interval()
        return out


@dataclass
class _VowelStats:
    level_db: float
    pitch_st: float | None


def estimate_pitch(samples: np.ndarray, rate: int, fmin: float = 70.0, fmax: float = 400.0) -> float | None:
    """Fundamental frequency by normalised autocorrelation; None when unvoiced."""
    x = samples.astype(np.float64)
    x = x - x.mean()
    if len(x) < int(rate / fmin) * 2 or not np.any(x):
        return None
    lo, hi = int(rate / fmax), int(rate / fmin)
    spectrum = np.fft.rfft(x, 2 * len(x))
    ac = np.fft.irfft(spectrum * np.conj(spectrum))[: len(x)]
    if ac[0] <= 0:
        return None
    ac = ac / ac[0]
    lag = lo + int(np.argmax(ac[lo:hi]))
    if ac[lag] < 0.45:
        return None
    return rate / lag


class BrowRaiser:
    """Brows up on vowels that are both louder and higher than the speaker's usual.

    Fed audio (to keep the last few seconds) and final FU events; a vowel
    whose level is `loud_db` above the running median level and whose pitch
    is `high_semitones` above the running median pitch raises the brows for
    its duration.
    """

    def __init__(
        self,
        rate: int = 16000,
        loud_db: float = 3.0,
        high_semitones: float = 2.0,
        history: int = 40,
        keep_seconds: float = 4.0,
    ) -> None:
        self.rate = rate
        self.loud_db = loud_db
        self.high_semitones = high_semitones
        self._stats: deque[_VowelStats] = deque(maxlen=history)
        self._audio = np.zeros(0, dtype=np.int16)
        self._audio_start = 0  # sample index of self._audio[0]
        self._keep = int(keep_seconds * rate)
        self._seq = _Sequencer(4_000_000)
        self._last_raise_end = -math.inf

    def add_audio(self, samples: np.ndarray, start_sample: int) -> None:
        if self._audio.size == 0:
            self._audio_start = start_sample
        self._audio = np.concatenate([self._audio, samples.astype(np.int16)])
        excess = self._audio.size - self._keep
        if excess > 0:
            self._audio = self._audio[excess:]
            self._audio_start += excess

    def _segment(self, start: float, end: float) -> np.ndarray:
        a = int(start * self.rate) - self._audio_start
        b = int(end * self.rate) - self._audio_start
        if a < 0 or b > self._audio.size or b - a < int(0.04 * self.rate):
            return np.zeros(0, dtype=np.int16)
        return self._audio[a:b]

    def add_fus(self, events: Iterable[FuEvent]) -> list[ExpressionEvent]:
        out = []
        for ev in events:
            if ev.fu not in VOWELS or ev.end is None:
                continue
            seg = self._segment(ev.start, ev.end)
            if seg.size == 0:
                continue
            rms = float(np.sqrt(np.mean(seg.astype(np.float64) ** 2)))
            level = 20 * math.log10(max(rms, 1.0))
            f0 = estimate_pitch(seg, self.rate)
            pitch = 12 * math.log2(f0 / 100.0) if f0 else None
            stats = _VowelStats(level, pitch)
            if len(self._stats) >= 8 and ev.start > self._last_raise_end:
                levels = sorted(s.level_db for s in self._stats)
                pitches = sorted(s.pitch_st for s in self._stats if s.pitch_st is not None)
                loud = level >= levels[len(levels) // 2] + self.loud_db
                high = (
                    pitch is not None
                    and bool(pitches)
                    and pitch >= (pitches[len(pitches) // 2] + self.high_semitones)
                )
                if loud and high:
                    hold = max(0.1, ev.end - ev.start)
                    points = envelope(max(0.0, ev.start - 0.05), 0.7, 0.12, hold, 0.35)
                    out.append(ExpressionEvent("FRONT_IN", points, seq=self._seq()))
                    out.append(ExpressionEvent("FRONT_LAT", points, seq=self._seq()))
                    self._last_raise_end = points[-1][0]
            self._stats.append(stats)
        return out
