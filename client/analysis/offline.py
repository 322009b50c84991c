"""Whole-file decoding, for comparison with streaming: the best the searches do
when they see all the audio before answering.

``words``: word decoding with the n-gram model (or Whisper's words, as the
settings say), then forced alignment of the best hypothesis (a second pass
over the same audio). ``allphone``: the phone
language model alone.
"""

from __future__ import annotations

import numpy as np

from lipsynch.client.audio.blocks import RATE
from lipsynch.common.errors import AudioFormatError
from lipsynch.common.events import FuEvent

from .recognizer import (
    FRAME_S,
    Phone,
    SearchSettings,
    allphone_decoder,
    decode_whole,
    phones_of,
    word_decoder,
)
from .streaming import Search, fill_rest, proposals_from_phones


def offline_phones(
    samples: np.ndarray, search: Search = "words", settings: SearchSettings | None = None
) -> list[Phone]:
    s = settings or SearchSettings()
    if search == "allphone":
        decoder = allphone_decoder(s)
        decode_whole(decoder, samples)
        return phones_of(decoder)
    if s.words == "whisper":  # Whisper's words, aligned by PocketSphinx (its own words as the fallback)
        from .utterances import UtteranceDecoder, UtteranceJob

        return list(UtteranceDecoder(s).decode(UtteranceJob(0.0, samples, len(samples) / RATE)).phones)
    decoder = word_decoder(s)
    decode_whole(decoder, samples)
    if decoder.hyp() is None or not decoder.hyp().hypstr.strip():
        return []
    try:
        decoder.set_alignment()
        decode_whole(decoder, samples)
        alignment = decoder.get_alignment()
    except RuntimeError:
        alignment = None
    if alignment is None:
        return []
    return [
        Phone(p.name, p.start * FRAME_S, (p.start + p.duration) * FRAME_S)
        for p in alignment.phones()
        if p.duration > 0
    ]


def analyze_offline(
    samples: np.ndarray, rate: int = RATE, search: Search = "words", settings: SearchSettings | None = None
) -> list[FuEvent]:
    """Final FUs of the whole recording, contiguous from 0 to its end, all emitted at its end."""
    if rate != RATE:
        raise AudioFormatError(f"the analysis needs {RATE} Hz audio, got {rate} Hz (convert it first)")
    duration = len(samples) / rate
    if duration <= 0:
        raise AudioFormatError("no audio to analyse")
    spans = fill_rest(
        proposals_from_phones(offline_phones(samples, search, settings), open_last=False), 0.0, duration
    )
    return [
        FuEvent(
            p.fu,
            round(p.start, 6),
            round(p.end if p.end is not None else duration, 6),
            i,
            0,
            round(duration, 6),
        )
        for i, p in enumerate(spans)
    ]
