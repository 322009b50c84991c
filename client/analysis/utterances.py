"""The settling half of the analysis: one utterance at a time, decoded as a whole.

When the allphone search hears a pause, the audio of the utterance that
just ended becomes an `UtteranceJob`. `UtteranceDecoder` decodes it in one
call (so PocketSphinx normalises it with the utterance's own cepstral mean,
as offline decoding does: streaming word decoding with a running mean
scored about twice the jaw error here) and force-aligns its best word
hypothesis (a second pass). The aligned phones then settle that stretch of
the `FuTrack`.

A settler runs the jobs. `InlineSettler` runs each one as it is submitted
(pure and synchronous, for tests and offline use); the asyncio worker uses a
`ThreadedSettler`, so that a long utterance never delays the allphone
search's next block (PocketSphinx releases the GIL while it decodes).
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lipsynch.client.audio.blocks import RATE

from .recognizer import (
    FRAME_S,
    Phone,
    SearchSettings,
    Word,
    align,
    decode_whole,
    drop_short_silences,
    word_decoder,
)
from .transcriber import WhisperTranscriber, dictionary_words


@dataclass(frozen=True)
class UtteranceJob:
    """Samples from media time `start`; the track is settled up to `until` with the result."""

    start: float
    samples: np.ndarray = field(repr=False)
    until: float
    final: bool = False  # the end of the stream


@dataclass(frozen=True)
class UtteranceResult:
    job: UtteranceJob
    words: tuple[str, ...]  # recognised words, fillers left out
    phones: tuple[Phone, ...]  # aligned phones (empty: no speech, or the alignment failed)


class UtteranceDecoder:
    """Word decoding of a whole utterance, then forced alignment of the hypothesis.

    With a `WhisperTranscriber` the words come from Whisper and PocketSphinx
    only aligns them; when Whisper hears nothing it knows, or the alignment
    fails, PocketSphinx's own word search is the fallback.
    """

    def __init__(
        self, settings: SearchSettings | None = None, transcriber: WhisperTranscriber | None = None
    ) -> None:
        settings = settings or SearchSettings()
        self._decoder: Any = word_decoder(settings)
        self._transcriber = transcriber
        #: Whisper is loaded on the first utterance, in the thread that decodes (never on an event loop)
        self._wants_whisper = transcriber is not None or settings.words == "whisper"
        self._whisper_threads = settings.whisper_threads
        self.whisper_fallbacks = 0  # utterances Whisper's words could not settle
        self.whisper_skipped = 0  # utterances that came too soon after the last Whisper call
        self._every_s = settings.whisper_every_s
        self._last_whisper_end: float | None = None
        #: a word the dictionary lacks (Whisper's spelling of a word it misheard) sends the utterance to
        #: PocketSphinx's word search
        self.unknown_falls_back = settings.whisper_unknown_fallback

    @property
    def transcriber(self) -> WhisperTranscriber | None:
        if self._transcriber is None and self._wants_whisper:
            self._transcriber = WhisperTranscriber(threads=self._whisper_threads)
        return self._transcriber

    @property
    def offthread_cpu(self) -> float:
        """CPU seconds spent outside the calling thread (Whisper's own threads)."""
        return self._transcriber.cpu_seconds if self._transcriber is not None else 0.0

    def decode(self, job: UtteranceJob) -> UtteranceResult:
        if len(job.samples) < 800:  # under 50 ms: nothing to recognise
            return UtteranceResult(job, (), ())
        if self._wants_whisper:
            if self._whisper_due(job):
                self._last_whisper_end = job.start + len(job.samples) / RATE
                transcriber = self.transcriber
                assert transcriber is not None
                result = self._decode_with_whisper(job, transcriber)
                if result is not None:
                    return result
                self.whisper_fallbacks += 1
            else:
                self.whisper_skipped += 1
        return self._decode_with_words(job)

    def _whisper_due(self, job: UtteranceJob) -> bool:
        """At most one Whisper call per `whisper_every_s` of media time (counted end to end)."""
        if self._last_whisper_end is None:
            return True
        return job.start + len(job.samples) / RATE - self._last_whisper_end >= self._every_s

    def _decode_with_whisper(
        self, job: UtteranceJob, transcriber: WhisperTranscriber
    ) -> UtteranceResult | None:
        d = self._decoder
        unknown: list[str] = []
        words = dictionary_words(
            transcriber.text(job.samples), lambda w: d.lookup_word(w) is not None, unknown
        )
        if not words or (unknown and self.unknown_falls_back):
            return None
        alignment = align(d, job.samples, words)
        if alignment is None:
            return None
        phones = self._phones(job, alignment)
        return UtteranceResult(job, tuple(words), tuple(drop_short_silences(phones))) if phones else None

    @staticmethod
    def _phones(job: UtteranceJob, alignment: Any) -> list[Phone]:
        t0 = job.start
        return [
            Phone(p.name, t0 + p.start * FRAME_S, t0 + (p.start + p.duration) * FRAME_S)
            for p in alignment.phones()
            if p.duration > 0
        ]

    def _decode_with_words(self, job: UtteranceJob) -> UtteranceResult:
        d = self._decoder
        decode_whole(d, job.samples)
        words = tuple(
            Word(s.word, 0.0, 0.0).base for s in (d.seg() or []) if not Word(s.word, 0.0, 0.0).is_filler
        )
        if not words:
            return UtteranceResult(job, (), ())
        phones: list[Phone] = []
        try:
            d.set_alignment()
            decode_whole(d, job.samples)
            alignment = d.get_alignment()
            if alignment is not None:
                phones = self._phones(job, alignment)
        except RuntimeError:
            phones = []
        finally:
            d.activate_search()
        return UtteranceResult(job, words, tuple(drop_short_silences(phones)))


class Settler(Protocol):
    def submit(self, job: UtteranceJob) -> None: ...

    def poll(self) -> list[UtteranceResult]: ...

    def drain(self) -> list[UtteranceResult]: ...

    def close(self) -> None: ...


class InlineSettler:
    """Runs each job when it is submitted; `poll` hands the results back in order."""

    def __init__(
        self, decoder: UtteranceDecoder | None = None, settings: SearchSettings | None = None
    ) -> None:
        self.decoder = decoder or UtteranceDecoder(settings)
        self._done: list[UtteranceResult] = []

    def submit(self, job: UtteranceJob) -> None:
        self._done.append(self.decoder.decode(job))

    def poll(self) -> list[UtteranceResult]:
        out, self._done = self._done, []
        return out

    def drain(self) -> list[UtteranceResult]:
        return self.poll()

    def close(self) -> None:
        pass


_STOP = object()


class ThreadedSettler:
    """Runs jobs in its own thread, in order; `poll` returns what has finished so far.

    `cpu_seconds` is the decoding thread's CPU time. With `nice` the thread
    runs that many steps below the rest of the process (Linux sets niceness
    per thread): a settling pass lands seconds after the voice whatever it
    does, so on a busy machine it should wait, not the first guesses.
    """

    def __init__(
        self, decoder: UtteranceDecoder | None = None, settings: SearchSettings | None = None, nice: int = 0
    ) -> None:
        self.decoder = decoder or UtteranceDecoder(settings)
        self._nice = nice
        self._jobs: queue.Queue[object] = queue.Queue()
        self._results: queue.Queue[UtteranceResult | BaseException] = queue.Queue()
        self._submitted = 0
        self._returned = 0
        self.cpu_seconds = 0.0
        self._thread = threading.Thread(target=self._run, name="lipsynch-utterances", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import os
        import time

        if self._nice:
            try:
                os.setpriority(
                    os.PRIO_PROCESS,
                    threading.get_native_id(),
                    os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) + self._nice,
                )
            except (OSError, AttributeError):  # not Linux, or not allowed: run at the process's priority
                pass
        while (job := self._jobs.get()) is not _STOP:
            assert isinstance(job, UtteranceJob)
            t0 = time.thread_time()
            try:
                self._results.put(self.decoder.decode(job))
            except BaseException as exc:  # handed back through poll
                self._results.put(exc)
            self.cpu_seconds += time.thread_time() - t0

    def submit(self, job: UtteranceJob) -> None:
        self._submitted += 1
        self._jobs.put(job)

    def _take(self, block: bool) -> list[UtteranceResult]:
        out: list[UtteranceResult] = []
        while self._returned < self._submitted:
            try:
                item = self._results.get(block=block)
            except queue.Empty:
                break
            self._returned += 1
            if isinstance(item, BaseException):
                raise item
            out.append(item)
        return out

    def poll(self) -> list[UtteranceResult]:
        return self._take(block=False)

    def drain(self) -> list[UtteranceResult]:
        return self._take(block=True)

    def close(self) -> None:
        self._jobs.put(_STOP)
        self._thread.join()
