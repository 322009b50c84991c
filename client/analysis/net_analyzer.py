"""`NetAnalyzer`: the trained recogniser as a streaming analysis, audio blocks in, FU events out.

Log-mel frames (`features`) go through the phone network (`phone_net`,
its convolution states cached, so each 10 ms costs one column), whose
posteriors the fixed-lag decoder (`fu_decoder`) turns into one FU per
frame. A new FU is emitted, open, on the frame it is decided; it ends where
the next one starts (the wire's FUs are contiguous), so nothing is ever
revised. Every FU is decided exactly (lookahead + lag + 1) frames after it
starts, 90 ms with the shipped weights and settings, and goes out at the
end of the block that brought that frame: in a call's 20 ms blocks, 90 or
100 ms after its start.

The same interface as `StreamingAnalyzer` (`feed`, `finish`, `close`,
`now`, `cpu_seconds`), so the worker, the analysis process and `eval`
run either.
"""

from __future__ import annotations

import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from lipsynch.client.audio.blocks import RATE, AudioBlock, next_samples
from lipsynch.common.errors import AudioFormatError, InvalidInput
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import CLOSED_FUS

from .features import HOP, LogMelStream
from .fu_decoder import DecoderSettings, FixedLagDecoder
from .phone_net import BUNDLED, PhoneNet, load

FRAME_S = HOP / RATE


@lru_cache(maxsize=4)
def bundled_net(path: str = str(BUNDLED)) -> PhoneNet:
    """The shipped weights, loaded once per process."""
    return load(path)


class NetAnalyzer:
    """Feed `AudioBlock`s in order; get the `FuEvent`s each block produced (never revisions)."""

    def __init__(
        self,
        rate: int = RATE,
        net: PhoneNet | None = None,
        settings: DecoderSettings | None = None,
        weights: str | Path | None = None,
    ) -> None:
        if rate != RATE:
            raise AudioFormatError(f"the analysis needs {RATE} Hz audio, got {rate} Hz (convert it first)")
        self.rate = rate
        self.net = net or (load(weights) if weights is not None else bundled_net())
        self.settings = settings or DecoderSettings()
        self._features = LogMelStream()
        self._stream = self.net.stream()
        self._decoder = FixedLagDecoder(self.net.meta.classes, self.net.log_prior, self.settings)
        self._fed = 0
        self._outputs = 0  # network output rows produced
        self._seq = 0
        self._current: str | None = None  # the FU being shown (the last one emitted)
        self._current_start = 0.0
        self._finished = False
        self.cpu_seconds = 0.0

    @property
    def latency_frames(self) -> int:
        """Frames between an FU's first frame and its emission, beyond its own frame."""
        return self.net.meta.lookahead + self.settings.lag

    @property
    def now(self) -> float:
        """Media time of the newest analysed sample."""
        return self._features.frames * FRAME_S

    def feed(self, block: AudioBlock) -> list[FuEvent]:
        if self._finished:
            raise InvalidInput("the analysis has finished; start a new analyzer")
        samples = next_samples(block, self._fed, self.rate)
        t0 = time.thread_time()
        self._fed = block.end_sample
        events = self._frames(self._features.feed(samples))
        self.cpu_seconds += time.thread_time() - t0
        return events

    def _frames(self, feats: np.ndarray, end_frames: int | None = None) -> list[FuEvent]:
        if len(feats) == 0:
            return []
        logp = self._stream.feed(feats)
        first_output = self._outputs
        self._outputs += len(logp)
        skip = max(0, self.net.meta.lookahead - first_output)  # rows about frames before the start
        return self._emit(self._decoder.feed(logp[skip:]), end_frames)

    def _emit(self, decided: list[str], end_frames: int | None = None) -> list[FuEvent]:
        """New FUs for the decided frames, emitted now (or, when flushing, at the stream's end)."""
        events: list[FuEvent] = []
        first = self._decoder.decided - len(decided)
        now = round(self.now if end_frames is None else end_frames * FRAME_S, 6)
        for i, fu in enumerate(decided):
            same = fu == self._current or (fu in CLOSED_FUS and self._current in CLOSED_FUS)
            if same:
                continue
            start = round((first + i) * FRAME_S, 6)
            self._current, self._current_start = fu, start
            events.append(FuEvent(fu, start, None, self._seq, 0, now))
            self._seq += 1
        return events

    def finish(self) -> list[FuEvent]:
        """Flush at the end of the stream: the last frames decided, the last FU's end set."""
        if self._finished:
            return []
        t0 = time.thread_time()
        a = self.net.meta.lookahead
        frames = self._features.frames
        # what the network still owes: the last `lookahead` frames, heard against silence after them (the
        # same stream goes on with zeros, so its last real samples are in the first padding windows)
        events: list[FuEvent] = []
        if a and frames:
            events = self._frames(self._features.feed(np.zeros(a * HOP, dtype=np.int16)), frames)
        events += self._emit(self._decoder.finish(), frames)
        end = round(frames * FRAME_S, 6)
        if self._current is not None and end > self._current_start:  # every frame is decided by now
            events.append(FuEvent(self._current, self._current_start, end, self._seq - 1, 1, end))
        self._finished = True
        self.cpu_seconds += time.thread_time() - t0
        return events

    def close(self) -> None:
        pass
