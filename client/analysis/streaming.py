"""`StreamingAnalyzer`: audio blocks in, FU events out, early first and right later.

Two halves (see `recognizer`, `utterances`, `track`):

- the **allphone** search runs on every block. After each one its partial
  phone segmentation, whose tail is the phone being spoken now, is proposed
  to the `FuTrack`: an FU is emitted a few frames after it starts (open,
  `end=None`) and revised as the hypothesis firms up;
- when the allphone search hears a pause (`pause_s` of silence after
  speech), or an utterance has gone on for `max_utterance_s`, the audio since
  the last cut becomes an `UtteranceJob`: word decoding of the whole
  utterance plus forced alignment. Its phones *settle* that stretch of the
  track for good, as revisions of the occurrences the allphone search
  emitted (same `seq`), so the emit latency stays that of the allphone search.

The settler decides where that work runs: inline (pure, synchronous: the
default) or in its own thread (`ThreadedSettler`, what `AnalysisWorker`
uses so that the allphone search never waits for an utterance).

Measured with scripts/bench_analysis.py over tests/data/librivox (24.7 s of
speech, 29 closures of 30 ms or more; RTF = CPU seconds per audio second on
one core of a shared 2-core machine; ev/s = events sent, revisions included):

    variant                      jaw deg  lip    recall  prec   emit p50/p95  RTF   ev/s
    offline words + alignment     0.50    0.14   27/29   26/30     -           0.23   10
    streaming allphone alone      1.60    0.47   18/29   19/24   80/140 ms     0.08   66
    streaming, the default        0.69    0.17   27/29   26/29   78/150 ms     0.22   80
      allphone wip 0.65 (PS's)    0.94    0.24   27/29   26/29   80/265 ms     0.21   51
      allphone wip 1e5            0.69    0.16   27/29   26/30   79/140 ms     0.23   85
      no absorption               0.68    0.15   27/29   26/29   78/180 ms     0.21   80
      word maxhmmpf 30000 (PS's)  0.77    0.17   27/29   27/30   78/150 ms     0.30   80

Why these settings: the allphone search with a high word (phone) insertion
weight (3e4) over-segments, so nearly every aligned phone finds an
occurrence that was emitted within a few frames of its start (the p95); the
surplus is retired. The price is more revisions on the wire and a rougher
live view before settling (allphone alone: jaw 1.60 against 1.47 with
PocketSphinx's weight). 1e5 gains 10 ms of p95 but hears phones in the
silence before speech, which the receiver shows before they settle (the
loopback video opened the mouth before the first word). A narrower word
search (maxhmmpf 1500) is both faster and, here, closer to the reference.
An aligned phone of 80 ms or less that no emitted occurrence can carry is
given to its neighbour instead of going out late (closures excepted).

Since then the settling pass takes its words from Whisper tiny.en (PocketSphinx
still aligns them) and a voice-activity gate sits in front of the allphone
search (`frontend`): over the same clips jaw 0.61, closures 29/29, p95 148 ms,
and far better in noise (the README's table of what was tried).

The variants tried before, word decoding in streaming mode with short
stretches aligned as soon as their words were stable, scored jaw 0.93 and
23/29 closures: a streaming word search normalises with a running cepstral
mean that is wrong at the start of a stream, and stretches cut at streaming
word boundaries align worse than utterances cut at pauses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from lipsynch.client.audio.blocks import RATE, AudioBlock, next_samples
from lipsynch.common.errors import AudioFormatError, InvalidInput
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import REST, fu_from_arpabet

from .frontend import FrontEnd, FrontEndConfig
from .recognizer import SHORT_SILENCE_S, Phone, SearchSettings, allphone_decoder, phones_of
from .track import FuTrack, Proposal, merge_proposals
from .utterances import InlineSettler, Settler, UtteranceJob, UtteranceResult

Search = Literal["allphone", "words", "model"]


@dataclass(frozen=True)
class AnalyzerConfig:
    """How the analysis searches; the defaults are the measured choice."""

    #: "allphone": the phone search alone, never settled by words; "model": the trained recogniser
    #: (`net_analyzer`), which nothing settles either
    search: Search = "words"
    settings: SearchSettings = field(default_factory=SearchSettings)
    pause_s: float = 0.25  # silence at least this long after speech ends an utterance
    max_utterance_s: float = 8.0  # cut an utterance without a pause after this long
    allphone_settle_s: float = 1.0  # allphone only: phones this old are final
    restart_after_s: float = 15.0  # restart the allphone utterance at the next pause after this long
    #: a final phone up to this long that no emitted FU can carry joins its neighbour (see FuTrack)
    absorb_s: float = 0.08
    #: silence kept around an utterance's speech when it is decoded (the rest is not decoded)
    silence_margin_s: float = 0.15
    #: the allphone hypothesis is read after every this many samples (a frame is 160)
    step_samples: int = 160
    #: what cleans the audio before the searches hear it (noise suppression, voice-activity gate)
    frontend: FrontEndConfig = field(default_factory=FrontEndConfig)


#: What a live call analysed with before the trained recogniser: PocketSphinx's allphone search alone,
#: its first guesses (the settling pass answers only after an utterance has ended, when its stretch has
#: already been shown). Kept for comparison (`scripts/bench_analysis.py --recogniser`). Measured then
#: over tests/data/librivox with `lipsynch eval`'s face as shown:
#:
#:     analysis                          shown jaw  shown lip  emit p95  RTF    events
#:     words (settling pass), wip 3e4     1.605      0.467     150 ms   0.229  (more)
#:     allphone alone, wip 3e4 (adopted)  1.592      0.468     140 ms   0.072  3258
#:     allphone alone, wip 30             1.486      0.418     150 ms   0.069  2252
#:
#: The lower insertion weight (30) scored better as shown but emitted its phones later for the
#: look-ahead (in the duplex loopback 79-88 % of its FUs came too late for it, 74-80 % with 3e4).
PHONE_SEARCH_CALL = AnalyzerConfig(search="allphone")

#: What a live call analyses with: the trained recogniser (`net_analyzer`), every FU emitted 100 ms
#: after it starts and never revised. The figures against the allphone search are in the README
#: ("The recogniser").
LIVE_CALL = AnalyzerConfig(search="model")


class Analyzer(Protocol):
    """What the worker, the analysis process and `eval` drive: `StreamingAnalyzer` or `NetAnalyzer`."""

    cpu_seconds: float

    @property
    def now(self) -> float: ...

    def feed(self, block: AudioBlock) -> list[FuEvent]: ...

    def finish(self) -> list[FuEvent]: ...

    def close(self) -> None: ...


def make_analyzer(config: AnalyzerConfig | None = None, settler: Settler | None = None) -> Analyzer:
    """The analysis `config.search` names: the trained recogniser, or PocketSphinx's searches."""
    config = config or AnalyzerConfig()
    if config.search == "model":
        from .net_analyzer import NetAnalyzer

        return NetAnalyzer()
    return StreamingAnalyzer(config=config, settler=settler)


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

    def __init__(
        self, rate: int = RATE, config: AnalyzerConfig | None = None, settler: Settler | None = None
    ) -> None:
        if rate != RATE:
            raise AudioFormatError(f"the analysis needs {RATE} Hz audio, got {rate} Hz (convert it first)")
        self.config = config or AnalyzerConfig()
        self.rate = rate
        self.track = FuTrack(absorb_s=self.config.absorb_s)
        self.cpu_seconds = 0.0
        self._next_sample = 0  # samples the searches have heard (the front end may hold a few back)
        self._fed = 0  # samples fed in
        self._finished = False
        s = self.config.settings
        self._front = FrontEnd(self.config.frontend)
        self._fast: Any = allphone_decoder(s)
        self._fast.start_utt()
        self._fast_offset = 0.0
        self._fast_before: list[Proposal] = []  # final phones of earlier allphone utterances
        self._settler: Settler | None = None
        if self.config.search == "words":
            self._settler = settler or InlineSettler(settings=s)
        self._utt_start = 0  # sample where the current word utterance starts
        self._audio: list[np.ndarray] = []  # samples from `_utt_start` on
        self._pending_until = 0.0  # media time up to which jobs have been submitted
        self._jobs_pending = 0  # submitted, their result not settled yet

    @property
    def now(self) -> float:
        """Media time of the newest analysed sample."""
        return self._next_sample / self.rate

    # -- the interface ---------------------------------------------------------------

    def feed(self, block: AudioBlock) -> list[FuEvent]:
        """Analyse one block; returns new FUs and revisions (possibly none)."""
        if self._finished:
            raise InvalidInput("the analysis has finished; start a new StreamingAnalyzer")
        samples = next_samples(block, self._fed, self.rate)
        t0 = time.thread_time()
        self._fed = block.end_sample
        cpu_elsewhere = self._offthread_cpu()
        events = self._analyse(*self._clean(self._front.process(samples)))
        self.cpu_seconds += time.thread_time() - t0 + self._offthread_cpu() - cpu_elsewhere
        return events

    def _offthread_cpu(self) -> float:
        """CPU an inline settler spent in threads of its own (Whisper's), to count it with ours."""
        if not isinstance(self._settler, InlineSettler):
            return 0.0
        return self._settler.decoder.offthread_cpu

    def _clean(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the allphone search hears, and what the settling pass will."""
        return samples, (samples if self.config.frontend.gate_settling else self._front.ungated)

    def _analyse(self, samples: np.ndarray, for_settling: np.ndarray) -> list[FuEvent]:
        events: list[FuEvent] = []
        step = max(1, self.config.step_samples)
        for i in range(0, len(samples), step):  # a hypothesis every 10 ms, whatever the block size
            piece = np.ascontiguousarray(samples[i : i + step], dtype=np.int16)
            self._fast.process_raw(piece.tobytes())
            self._next_sample += len(piece)
            if self._settler is not None:
                self._audio.append(np.ascontiguousarray(for_settling[i : i + step], dtype=np.int16))
            events += self._step()
        return events

    def finish(self) -> list[FuEvent]:
        """Flush at the end of the stream: every FU final, its end set."""
        if self._finished:
            return []
        t0 = time.thread_time()
        cpu_elsewhere = self._offthread_cpu()
        events = self._analyse(*self._clean(self._front.finish()))
        now = self.now
        self._fast.end_utt()
        events += self.track.propose(self._fast_proposals(open_last=False), now)
        if self._settler is not None:
            if now > self._pending_until:
                self._submit(now, final=True)
            for result in self._settler.drain():
                events += self._settle(result, now)
        events += self.track.finish(now, now)
        self._finished = True
        self.cpu_seconds += time.thread_time() - t0 + self._offthread_cpu() - cpu_elsewhere
        return events

    def close(self) -> None:
        """Release the settler (its thread, if it has one)."""
        if self._settler is not None:
            self._settler.close()

    # -- internals -------------------------------------------------------------------

    def _step(self) -> list[FuEvent]:
        now = self.now
        cfg = self.config
        events: list[FuEvent] = []
        if self._settler is not None:
            for result in self._settler.poll():
                events += self._settle(result, now)
        proposals = self._fast_proposals(open_last=True)
        if (
            proposals
            and proposals[-1].fu == REST
            and now - proposals[-1].start >= cfg.pause_s
            and now - self._fast_offset >= cfg.restart_after_s
        ):
            self._fast.end_utt()
            self._fast_before = [
                p
                for p in self._fast_proposals(open_last=False)
                if p.end is None or p.end > self.track.settled_until
            ]
            self._fast.start_utt()
            self._fast_offset = now
            proposals = self._fast_proposals(open_last=True)
        events += self.track.propose(proposals, now)
        if self._settler is not None:
            utt_start = self._utt_start / self.rate
            speech = any(p.fu != REST and p.start >= utt_start - 1e-9 for p in proposals)
            paused = bool(proposals) and proposals[-1].fu == REST and now - proposals[-1].start >= cfg.pause_s
            if speech and (paused or now - utt_start >= cfg.max_utterance_s):
                self._submit(now, final=False)
            elif not speech and now - utt_start >= cfg.max_utterance_s and self._jobs_pending == 0:
                events += self._settle_silence(now - cfg.pause_s, now)
        else:
            until = now - cfg.allphone_settle_s
            settled = [p for p in proposals if p.end is not None and p.end <= until]
            if settled and settled[-1].end is not None:
                events += self.track.settle(settled, settled[-1].end, now)
        return events

    def _submit(self, until: float, final: bool) -> None:
        """Hand the utterance to the settler, without the silence the allphone search heard around it."""
        assert self._settler is not None
        audio = np.concatenate(self._audio) if self._audio else np.zeros(0, dtype=np.int16)
        start = self._utt_start / self.rate
        speech = [p for p in self._fast_proposals(open_last=True) if p.fu != REST and p.start >= start - 1e-9]
        if speech:
            margin = self.config.silence_margin_s
            lo = max(start, speech[0].start - margin)
            last_end = speech[-1].end if speech[-1].end is not None else until
            hi = min(until, last_end + margin)
            a = int(round((lo - start) * self.rate))
            b = max(a, int(round((hi - start) * self.rate)))
            audio, start = audio[a:b], start + a / self.rate
        self._settler.submit(UtteranceJob(start, audio, until, final))
        self._jobs_pending += 1
        self._audio = []
        self._utt_start = self._next_sample
        self._pending_until = until

    def _settle_silence(self, until: float, now: float) -> list[FuEvent]:
        """A long silence needs no decoding: settle it as rest and forget its audio."""
        cut = int(round(until * self.rate))
        if cut <= self._utt_start:
            return []
        audio = np.concatenate(self._audio) if self._audio else np.zeros(0, dtype=np.int16)
        self._audio = [audio[cut - self._utt_start :]]
        self._utt_start = cut
        self._pending_until = until
        return self.track.settle([Proposal(REST, self.track.settled_until, until)], until, now)

    def _settle(self, result: UtteranceResult, now: float) -> list[FuEvent]:
        self._jobs_pending -= 1
        job = result.job
        start = self.track.settled_until
        if result.words and not result.phones:  # could not align: keep the allphone view
            proposals = [p for p in self._fast_proposals(open_last=False) if p.start < job.until]
        else:
            proposals = proposals_from_phones(list(result.phones), open_last=False)
        spans = fill_rest(proposals, start, job.until, SHORT_SILENCE_S)
        return self.track.settle(spans, job.until, now)

    def _fast_proposals(self, open_last: bool) -> list[Proposal]:
        current = proposals_from_phones(phones_of(self._fast, self._fast_offset), open_last)
        before = [p for p in self._fast_before if p.end is None or p.end > self.track.settled_until]
        self._fast_before = before
        return merge_proposals(before + current)
