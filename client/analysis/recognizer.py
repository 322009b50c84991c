"""PocketSphinx decoders, configured from the model files its wheel ships.

Two searches (a decoder runs one utterance of one search at a time): the
allphone search (phones straight from the phone language model, fast and
early) and the word search (the n-gram language model and the CMU
dictionary: better phone identities, but a word is known only after it has
ended), whose hypothesis the same decoder then force-aligns for phone
boundaries.

Frames are 10 ms (100 per second). `Phone` times are in seconds from the
start of the audio that was decoded.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from lipsynch.common.errors import DeviceError

FRAME_S = 0.01
FILLER_WORDS = frozenset({"<s>", "</s>", "<sil>", "[noise]", "++noise++"})
_VARIANT = re.compile(r"\(\d+\)$")


@dataclass(frozen=True)
class Phone:
    """A CMU phone (or SIL) from `start` to `end` seconds."""

    name: str
    start: float
    end: float


@dataclass(frozen=True)
class Word:
    """A recognised word from `start` to `end` seconds (dictionary variant kept, e.g. `and(2)`)."""

    text: str
    start: float
    end: float

    @property
    def is_filler(self) -> bool:
        t = self.text.lower()
        return t in FILLER_WORDS or (t.startswith("[") and t.endswith("]")) or t.startswith("+")

    @property
    def base(self) -> str:
        return _VARIANT.sub("", self.text)


@dataclass(frozen=True)
class SearchSettings:
    """The tunable knobs of the searches (PocketSphinx option names)."""

    allphone_lw: float = 2.0
    #: phone insertion: above PocketSphinx's 0.65 the allphone search proposes more, shorter phones,
    #: so more of the aligned phones find an occurrence that was emitted early
    allphone_wip: float = 3e4
    word_beam: float = 1e-48
    word_wbeam: float = 7e-29
    word_pbeam: float = 1e-48
    word_maxhmmpf: int = 1500  # HMMs searched per frame: faster than 30000, and scored better here
    fwdflat: bool = False
    bestpath: bool = False
    #: where the settling pass gets an utterance's words: "pocketsphinx" (its word search) or
    #: "whisper" (Whisper tiny.en, see `transcriber`); PocketSphinx aligns them either way. A live call
    #: keeps PocketSphinx's words: with Whisper in the sender's process the loopback's latency targets
    #: failed on the shared 2-core machine. `lipsynch eval` and `analyze` ask for Whisper's.
    words: str = "pocketsphinx"
    whisper_threads: int = 1
    #: Whisper is asked at most once per this much media time (a call costs the same for any utterance
    #: length); an utterance that comes sooner gets PocketSphinx's words
    whisper_every_s: float = 2.5
    whisper_unknown_fallback: bool = True


def model_dir() -> str:
    from pocketsphinx import get_model_path

    return os.path.join(get_model_path(), "en-us")


def _decoder(**options: Any) -> Any:
    from pocketsphinx import Decoder

    base = model_dir()
    try:
        return Decoder(hmm=os.path.join(base, "en-us"), loglevel="FATAL", **options)
    except RuntimeError as exc:  # the wheel's model files missing or unreadable
        raise DeviceError(
            f"cannot start the PocketSphinx recogniser ({exc}); check the model files in {base}"
        ) from None


def allphone_decoder(settings: SearchSettings) -> Any:
    base = model_dir()
    return _decoder(
        allphone=os.path.join(base, "en-us-phone.lm.bin"), lw=settings.allphone_lw, wip=settings.allphone_wip
    )


def word_decoder(settings: SearchSettings) -> Any:
    base = model_dir()
    return _decoder(
        lm=os.path.join(base, "en-us.lm.bin"),
        dict=os.path.join(base, "cmudict-en-us.dict"),
        beam=settings.word_beam,
        wbeam=settings.word_wbeam,
        pbeam=settings.word_pbeam,
        maxhmmpf=settings.word_maxhmmpf,
        fwdflat=settings.fwdflat,
        bestpath=settings.bestpath,
    )


def phones_of(decoder: Any, offset: float = 0.0) -> list[Phone]:
    """The current (partial or final) allphone segmentation."""
    return [
        Phone(s.word, offset + s.start_frame * FRAME_S, offset + (s.end_frame + 1) * FRAME_S)
        for s in (decoder.seg() or [])
        if s.end_frame >= s.start_frame
    ]


def words_of(decoder: Any, offset: float = 0.0) -> list[Word]:
    """The current (partial or final) word segmentation."""
    return [
        Word(s.word, offset + s.start_frame * FRAME_S, offset + (s.end_frame + 1) * FRAME_S)
        for s in (decoder.seg() or [])
        if s.end_frame >= s.start_frame
    ]


def decode_whole(decoder: Any, samples: np.ndarray) -> None:
    decoder.start_utt()
    decoder.process_raw(np.ascontiguousarray(samples, dtype=np.int16).tobytes(), full_utt=True)
    decoder.end_utt()


def align(decoder: Any, samples: np.ndarray, words: list[str]) -> Any:
    """PocketSphinx's forced alignment of `words` with `samples`, or None if it fails.

    The decoder is left on its own search afterwards, whatever happened.
    """
    try:
        decoder.set_align_text(" ".join(words))
        decode_whole(decoder, samples)
        decoder.set_alignment()
        decode_whole(decoder, samples)
        return decoder.get_alignment()
    except RuntimeError:
        return None
    finally:
        decoder.activate_search()


#: Silences the aligner puts between or after words that are shorter than this are not pauses.
SHORT_SILENCE_S = 0.08


def drop_short_silences(phones: list[Phone]) -> list[Phone]:
    """Give a short SIL's time to the phone before it (or after it, at the start).

    The aligner may end a stretch with a frame or three of SIL where the
    speech goes on (the stretch was cut at a word boundary); shown, that is
    a closed mouth in mid-word.
    """
    out: list[Phone] = []
    pending_start: float | None = None
    for p in phones:
        if p.name == "SIL" and p.end - p.start < SHORT_SILENCE_S:
            if out:
                out[-1] = Phone(out[-1].name, out[-1].start, p.end)
            elif pending_start is None:
                pending_start = p.start
            continue
        if pending_start is not None:
            p = Phone(p.name, pending_start, p.end)
            pending_start = None
        out.append(p)
    return out
