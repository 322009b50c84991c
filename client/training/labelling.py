"""Phone labels for a folder of speech, from the project's own offline analysis.

Training a recogniser needs every 10 ms frame of its speech labelled with a
phone. None of the speech sets at hand has time alignments, so they are
made here: the clip's words (its transcript where there is one, Whisper
tiny.en's words where there is none) are force-aligned by PocketSphinx,
with the corpus's own lexicon for words the CMU dictionary lacks.

A clip is set aside, with its reason, when its words cannot be had or
aligned, or when its alignment looks wrong: a phone held implausibly long
(`MAX_PHONE_S`) or an acoustic score per frame far below what aligned
speech scores (`MIN_FRAME_SCORE`). `LabelResult.status` says which.

`Labeller` is synchronous and holds one PocketSphinx decoder (and Whisper,
loaded on first need): a process labels one clip at a time.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lipsynch.client.analysis.recognizer import (
    FRAME_S,
    Phone,
    SearchSettings,
    align,
    drop_short_silences,
    word_decoder,
)
from lipsynch.client.audio.blocks import RATE

#: an aligned speech phone longer than this is a misalignment (a word stretched over a pause or noise)
MAX_PHONE_S = 0.9
#: the alignment's mean acoustic score per speech frame (PocketSphinx's, in its log units) below which
#: the clip is set aside: over the 1849 clips labelled, the 1st percentile was -40 (transcripts) and -49
#: (Whisper's words); a LibriVox clip aligned with a wrong sentence scored -62
MIN_FRAME_SCORE = -45.0
_WORD = re.compile(r"[a-z']+")


@dataclass(frozen=True)
class LabelResult:
    """The outcome for one clip: `status` "ok" with phones, or the reason it was set aside."""

    status: str
    words: tuple[str, ...] = ()
    phones: tuple[Phone, ...] = field(default=(), repr=False)
    text_source: str = ""  # "transcript" or "whisper"
    frame_score: float = float("nan")  # mean acoustic score per speech frame

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def transcript_words(text: str) -> list[str]:
    """A transcript as lower-case words (punctuation dropped, hyphenated words split)."""
    return _WORD.findall(text.lower().replace("-", " "))


def read_transcripts(text: str) -> dict[str, str]:
    """clip -> transcript from `clip<TAB>text` lines (a `clip<TAB>text` header and `#` lines skipped)."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        clip, _, words = line.partition("\t")
        clip, words = clip.strip(), words.strip()
        if clip and words and clip != "clip":
            out[clip] = words
    return out


def read_lexicon(text: str) -> dict[str, list[str]]:
    """word -> ARPAbet phones (stress digits dropped) from `WORD PH PH ...` lines; the first one wins."""
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) < 2 or parts[0].startswith("#"):
            continue
        word = parts[0].lower()
        if word not in out:
            out[word] = [p.rstrip("012").upper() for p in parts[1:]]
    return out


class Labeller:
    """Words in (or Whisper's, when none are given), aligned phones out."""

    def __init__(
        self, lexicon: Mapping[str, list[str]] | None = None, settings: SearchSettings | None = None
    ) -> None:
        self._decoder: Any = word_decoder(settings or SearchSettings())
        self._lexicon = dict(lexicon or {})
        self._added: set[str] = set()
        self._whisper: Any = None

    def _known(self, word: str) -> bool:
        d = self._decoder
        if d.lookup_word(word) is not None:
            return True
        phones = self._lexicon.get(word)
        if phones and word not in self._added:
            try:
                d.add_word(word, " ".join(phones), True)
            except (RuntimeError, ValueError):
                return False
            self._added.add(word)
            return d.lookup_word(word) is not None
        return word in self._added

    def whisper_words(self, samples: np.ndarray) -> list[str]:
        from lipsynch.client.analysis.transcriber import WhisperTranscriber, dictionary_words

        if self._whisper is None:
            self._whisper = WhisperTranscriber(threads=1)
        return dictionary_words(self._whisper.text(samples), self._known)

    def label(self, samples: np.ndarray, text: str | None) -> LabelResult:
        """Align `text` (or Whisper's words for the clip) with `samples` (16 kHz int16)."""
        if len(samples) < RATE // 10:
            return LabelResult("too short")
        source = "transcript"
        if text is None or not text.strip():
            source = "whisper"
            words = self.whisper_words(samples)
            if not words:
                return LabelResult("no words heard", text_source=source)
        else:
            words = transcript_words(text)
            unknown = [w for w in words if not self._known(w)]
            if unknown:
                return LabelResult(
                    f"not in the dictionary: {' '.join(sorted(set(unknown)))}",
                    tuple(words),
                    text_source=source,
                )
            if not words:
                return LabelResult("empty transcript", text_source=source)
        alignment = align(self._decoder, samples, words)
        if alignment is None:
            return LabelResult("alignment failed", tuple(words), text_source=source)
        raw = [(p.name, p.start, p.duration, p.score) for p in alignment.phones() if p.duration > 0]
        speech = [r for r in raw if r[0] != "SIL"]
        if not speech:
            return LabelResult("alignment failed", tuple(words), text_source=source)
        frames = sum(r[2] for r in speech)
        frame_score = sum(r[3] for r in speech) / frames
        phones = drop_short_silences([Phone(n, s * FRAME_S, (s + dur) * FRAME_S) for n, s, dur, _ in raw])
        longest = max(p.end - p.start for p in phones if p.name != "SIL")
        if longest > MAX_PHONE_S:
            return LabelResult(
                f"a phone held {longest:.2f} s", tuple(words), tuple(phones), source, frame_score
            )
        if frame_score < MIN_FRAME_SCORE:
            return LabelResult(
                f"poor alignment score ({frame_score:.0f} a frame)",
                tuple(words),
                tuple(phones),
                source,
                frame_score,
            )
        return LabelResult("ok", tuple(words), tuple(phones), source, frame_score)


def phone_json(result: LabelResult, duration: float, text: str = "") -> dict[str, object]:
    """The `*.phone.json` document (the corpus's nested format) for an aligned clip.

    Phones between words go under `<sil>` words; each word holds its
    phones in order, so `reference.load_reference` reads it back.
    """
    words: list[dict[str, object]] = []
    current: list[dict[str, object]] = []

    def close(label: str) -> None:
        if current:
            # the phone entries appended below hold floats at "b" and "d"
            b = float(current[0]["b"])  # type: ignore[arg-type]  # a float
            e = float(current[-1]["b"]) + float(current[-1]["d"])  # type: ignore[arg-type]  # floats
            words.append({"b": round(b, 3), "d": round(e - b, 3), "t": label, "w": list(current)})
            current.clear()

    for p in result.phones:
        entry = {"b": round(p.start, 3), "d": round(p.end - p.start, 3), "t": p.name}
        if p.name == "SIL":
            close("<phones>")
            current.append(entry)
            close("<sil>")
        else:
            current.append(entry)
    close("<phones>")
    return {
        "b": 0.0,
        "d": round(duration, 3),
        "t": text or " ".join(result.words),
        "w": words,
        "source": result.text_source,
        "frame_score": round(result.frame_score, 1),
    }
