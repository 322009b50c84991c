"""`StreamingAnalyzer`: audio blocks in, FU events out, early first and right later.

Two searches run side by side on every block (see `recognizer`):

- the **allphone** search gives, after each block, a partial phone
  segmentation whose tail is the phone being spoken now. It is proposed to
  the `FuTrack` at once, so an FU is emitted a few frames after it starts
  (open, `end=None`) and revised as the hypothesis firms up;
- the **word** search runs in parallel. Every `commit_every_s` the words of
  its partial hypothesis that ended at least `commit_lag_s` ago and did not
  change since the last look are *committed*: the stretch of audio they
  cover is force-aligned to them, and the aligned phones settle that
  stretch of the track for good (revisions of the occurrences the allphone
  search emitted, with the same `seq`).

So the emit latency is that of the allphone search, and the final FUs are
those of word decoding plus forced alignment of stretches of stable words.
Measured with scripts/bench_analysis.py over tests/data/librivox (24.7 s,
29 closures; RTF on a shared 2-core machine):

    variant                   jaw RMSE  lip    recall  precision  emit p50/p95  RTF
    offline allphone           1.29     0.36   26/29   26/31        -            0.07
    offline words + alignment  0.56     0.15   27/29   26/29        -            0.29
    streaming allphone only    1.48     0.40   18/29   19/20       90/170 ms     0.07
    streaming allphone + words 0.94     0.20   23/29   23/24       99/942 ms     0.34

Not yet at the targets (jaw <= 0.8, recall >= 90 %, p95 <= 150 ms, RTF <=
0.25): aligning short stretches cut at the streaming word boundaries loses
against aligning whole utterances, and final phones the allphone search
never proposed get a new occurrence when their stretch settles (the p95).
The default is allphone + words: the best final FUs at the same p50.

Decoders restart their utterance at a pause once it is longer than
`restart_after_s`, so the cost per block stays bounded in a long call. Pure
and synchronous (no threads, no clock): `AnalysisWorker` runs it off the
event loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from lipsynch.client.audio.blocks import RATE, AudioBlock
from lipsynch.common.errors import AudioFormatError, InvalidInput
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import REST, fu_from_arpabet

from .recognizer import (
    SHORT_SILENCE_S,
    Aligner,
    Phone,
    SearchSettings,
    Word,
    allphone_decoder,
    phones_of,
    word_decoder,
    words_of,
)
from .track import FuTrack, Proposal, merge_proposals

Search = Literal["allphone", "words"]


@dataclass(frozen=True)
class AnalyzerConfig:
    """How the analysis searches; the defaults are the measured choice."""

    search: Search = "words"
    settings: SearchSettings = field(default_factory=SearchSettings)
    commit_every_s: float = 0.3  # how often the word hypothesis is looked at
    commit_lag_s: float = 0.25  # a word must have ended this long ago to be committed
    allphone_settle_s: float = 1.0  # allphone only: phones this old are final
    restart_after_s: float = 15.0  # restart an utterance at the next pause after this long
    pause_s: float = 0.3  # silence at least this long is a pause


def proposals_from_phones(phones: list[Phone], open_last: bool) -> list[Proposal]:
    """FU proposals from CMU phones (SIL and fillers become rest), contiguous."""
    out = [Proposal(fu_from_arpabet(p.name), p.start, p.end) for p in phones]
    if open_last and out:
        out[-1] = Proposal(out[-1].fu, out[-1].start, None)
    return merge_proposals(out)


def fill_rest(proposals: list[Proposal], start: float, end: float, min_rest: float = 0.0) -> list[Proposal]:
    """`proposals` covering [start, end) exactly, with rest in every gap.

    A gap shorter than `min_rest` is not a pause (an aligner leaves a frame
    or two at a cut): the span before it is stretched over it instead.
    """
    out: list[Proposal] = []
    t = start
    for p in proposals:
        p_end = end if p.end is None else min(p.end, end)
        if p_end <= t + 1e-9:
            continue
        p_start = min(p.start, end)
        if p_start > t + 1e-9:
            if p_start - t < min_rest:
                if out:
                    out[-1] = Proposal(out[-1].fu, out[-1].start, p_start)
                else:
                    p_start = t
            else:
                out.append(Proposal(REST, t, p_start))
            t = p_start
        out.append(Proposal(p.fu, t, p_end))
        t = p_end
    if end > t + 1e-9:
        if out and end - t < min_rest:
            out[-1] = Proposal(out[-1].fu, out[-1].start, end)
        else:
            out.append(Proposal(REST, t, end))
    return merge_proposals(out)


class StreamingAnalyzer:
    """Feed `AudioBlock`s in order; get the `FuEvent`s each block produced."""

    def __init__(self, rate: int = RATE, config: AnalyzerConfig | None = None) -> None:
        if rate != RATE:
            raise AudioFormatError(f"the analysis needs {RATE} Hz audio, got {rate} Hz (convert it first)")
        self.config = config or AnalyzerConfig()
        self.rate = rate
        self.track = FuTrack()
        self.cpu_seconds = 0.0
        self._next_sample = 0
        self._finished = False
        s = self.config.settings
        self._fast: Any = allphone_decoder(s)
        self._fast.start_utt()
        self._fast_offset = 0.0
        self._fast_before: list[Proposal] = []  # final phones of earlier allphone utterances
        self._words: Any = None
        self._aligner: Aligner | None = None
        if self.config.search == "words":
            self._words = word_decoder(s)
            self._words.start_utt()
            self._aligner = Aligner(s)
        self._words_offset = 0.0
        self._committed = 0.0  # media time up to which the word path has settled the track
        self._last_check = 0.0
        self._previous_words: set[Word] = set()
        self._audio: list[np.ndarray] = []  # samples from `_committed` on
        self._audio_start = 0

    @property
    def now(self) -> float:
        """Media time of the newest analysed sample."""
        return self._next_sample / self.rate

    # -- the interface ---------------------------------------------------------------

    def feed(self, block: AudioBlock) -> list[FuEvent]:
        """Analyse one block; returns new FUs and revisions (possibly none)."""
        if self._finished:
            raise InvalidInput("the analysis has finished; start a new StreamingAnalyzer")
        if block.rate != self.rate:
            raise AudioFormatError(f"block at {block.rate} Hz fed to a {self.rate} Hz analysis")
        if block.start_sample < self._next_sample:
            raise InvalidInput(f"audio block at sample {block.start_sample} overlaps what was analysed "
                               f"(up to {self._next_sample})")
        t0 = time.thread_time()
        samples = block.samples
        if block.start_sample > self._next_sample:  # dropped audio: silence keeps media time right
            gap = np.zeros(block.start_sample - self._next_sample, dtype=np.int16)
            samples = np.concatenate([gap, samples])
        self._process(samples)
        events = self._step(final=False)
        self.cpu_seconds += time.thread_time() - t0
        return events

    def finish(self) -> list[FuEvent]:
        """Flush at the end of the stream: every FU final, its end set."""
        if self._finished:
            return []
        t0 = time.thread_time()
        events = self._step(final=True)
        events += self.track.finish(self.now, self.now)
        self._finished = True
        self.cpu_seconds += time.thread_time() - t0
        return events

    # -- internals -------------------------------------------------------------------

    def _process(self, samples: np.ndarray) -> None:
        raw = np.ascontiguousarray(samples, dtype=np.int16).tobytes()
        self._fast.process_raw(raw)
        if self._words is not None:
            self._words.process_raw(raw)
            self._audio.append(samples)
        self._next_sample += len(samples)

    def _step(self, final: bool) -> list[FuEvent]:
        now = self.now
        events: list[FuEvent] = []
        cfg = self.config
        if self._words is not None:
            if final:
                self._words.end_utt()
                events += self._commit(words_of(self._words, self._words_offset), now, final=True)
            elif now - self._last_check >= cfg.commit_every_s:
                self._last_check = now
                words = words_of(self._words, self._words_offset)
                events += self._commit(words, now, final=False)
                if self._pause_at_end(words, now) and now - self._words_offset >= cfg.restart_after_s:
                    self._words.end_utt()
                    events += self._commit(words_of(self._words, self._words_offset), now, final=True)
                    self._words.start_utt()
                    self._words_offset = now
        if final:
            self._fast.end_utt()
            events += self.track.propose(self._fast_proposals(open_last=False), now)
            return events
        proposals = self._fast_proposals(open_last=True)
        if (proposals and proposals[-1].fu == REST and now - proposals[-1].start >= cfg.pause_s
                and now - self._fast_offset >= cfg.restart_after_s):
            self._fast.end_utt()
            self._fast_before = [p for p in self._fast_proposals(open_last=False)
                                 if p.end is None or p.end > self.track.settled_until]
            self._fast.start_utt()
            self._fast_offset = now
            proposals = self._fast_proposals(open_last=True)
        events += self.track.propose(proposals, now)
        if self._words is None:
            until = now - cfg.allphone_settle_s
            settled = [p for p in proposals if p.end is not None and p.end <= until]
            if settled:
                end = settled[-1].end
                assert end is not None
                events += self.track.settle(settled, end, now)
        return events

    def _fast_proposals(self, open_last: bool) -> list[Proposal]:
        current = proposals_from_phones(phones_of(self._fast, self._fast_offset), open_last)
        before = [p for p in self._fast_before if p.end is None or p.end > self.track.settled_until]
        self._fast_before = before
        return merge_proposals(before + current)

    @staticmethod
    def _pause_at_end(words: list[Word], now: float) -> bool:
        return bool(words) and words[-1].is_filler and now - words[-1].start >= 0.3

    def _commit(self, words: list[Word], now: float, final: bool) -> list[FuEvent]:
        """Align the stable words after `_committed` and settle their stretch."""
        cfg = self.config
        pending = [w for w in words if w.end > self._committed + 1e-6]
        if final:
            chosen = pending
            until = now
        else:
            stable = []
            for w in pending:
                if w.end > now - cfg.commit_lag_s or w not in self._previous_words:
                    break
                stable.append(w)
            self._previous_words = set(words)
            if not stable:
                return []
            chosen = stable
            until = stable[-1].end
        if until <= self._committed + 1e-6:
            return []
        texts = [w.base for w in chosen if not w.is_filler]
        start = self._committed
        samples = self._take_audio(start, until)
        phones: list[Phone] = []
        if texts and self._aligner is not None:
            phones = self._aligner.align(texts, samples, start, self.rate)
        if texts and not phones:  # could not align: keep the allphone view of the stretch
            proposals = [p for p in self._fast_proposals(open_last=False) if p.start < until]
        else:
            proposals = proposals_from_phones(phones, open_last=False)
        events = self.track.settle(fill_rest(proposals, start, until, SHORT_SILENCE_S), until, now)
        self._committed = until
        return events

    def _take_audio(self, start: float, until: float) -> np.ndarray:
        """Samples [start, until) from the buffer, dropping everything before `until`."""
        audio = np.concatenate(self._audio) if self._audio else np.zeros(0, dtype=np.int16)
        a = max(0, int(round(start * self.rate)) - self._audio_start)
        b = max(a, int(round(until * self.rate)) - self._audio_start)
        chunk = audio[a:b]
        self._audio = [audio[b:]]
        self._audio_start += b
        return chunk
