"""The sending half of a participant: audio blocks in, wire messages out.

`SenderCore` is synchronous: each captured block becomes an Opus `Audio`
message (media time from the block's sample index), every `probe_every`-th
also a `Ping` probe carrying the block's capture and send wall times (the
only wall-clock stamps on the wire), and the automatic expressions due by
then (blinks, scripted expressions shortly before they start). Each batch
of FU events from the analysis becomes `Fu` messages, and the vowels among
the final ones feed the brow raiser.

The analysis itself runs in `AnalysisWorker`'s thread, fed block by block;
the asyncio adapter (`participant.py`) moves messages to the link.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.client.media.opus import OpusEncoder
from lipsynch.common import wire
from lipsynch.common.events import ExpressionEvent, FuEvent

from .expression_sources import BlinkGenerator, BrowRaiser, KeyExpressions

FRAME_SAMPLES = 320
#: Scripted expressions are sent this long before they start: early enough to arrive
#: ahead of playout, late enough to keep the stream a stream.
SCRIPT_LEAD = 0.5


@dataclass
class SenderStats:
    blocks: int = 0
    fus: int = 0
    fu_revisions: int = 0
    expressions: int = 0


class SenderCore:
    """Turns captured audio, FU events and key presses into wire messages."""

    def __init__(self, *, bitrate: int = 20000, probe_every: int = 5, auto_expressions: bool = True,
                 script: Sequence[ExpressionEvent] = (), seed: int = 7) -> None:
        self.encoder = OpusEncoder(bitrate=bitrate)
        self.probe_every = probe_every
        self.blinks = BlinkGenerator(seed=seed) if auto_expressions else None
        self.brows = BrowRaiser() if auto_expressions else None
        self.keys = KeyExpressions()
        self._script = sorted(script, key=lambda e: e.start)
        self._final_seen: set[int] = set()
        self.latest: dict[int, FuEvent] = {}  # newest revision of every FU sent
        self._seq = 0
        self._probe = 0
        self.media_time = 0.0  # end of the newest captured block
        self.stats = SenderStats()

    def audio(self, block: AudioBlock) -> tuple[int, wire.Audio]:
        """The Opus packet of one block and its sequence number."""
        samples = block.samples
        if len(samples) < FRAME_SAMPLES:  # the last block of a file
            samples = np.concatenate([samples, np.zeros(FRAME_SAMPLES - len(samples), np.int16)])
        seq = self._seq
        self._seq += 1
        self.stats.blocks += 1
        self.media_time = block.end
        if self.brows is not None:
            self.brows.add_audio(block.samples, block.start_sample)
        return seq, wire.Audio(seq, block.start, self.encoder.encode(samples))

    def probe(self, seq: int, captured: float, sent: float) -> wire.Ping | None:
        """A latency probe for audio packet `seq`, every `probe_every` packets."""
        if seq % self.probe_every:
            return None
        self._probe += 1
        return wire.Ping(self._probe, {"seq": float(seq), "capture": captured, "send": sent})

    def due_expressions(self) -> list[wire.Message]:
        """Blinks that have started and scripted expressions about to start."""
        events: list[ExpressionEvent] = []
        if self.blinks is not None:
            events += self.blinks.advance(self.media_time)
        while self._script and self._script[0].start - SCRIPT_LEAD <= self.media_time:
            events.append(self._script.pop(0))
        return self._expressions(events)

    def fus(self, events: Iterable[FuEvent]) -> list[wire.Message]:
        out: list[wire.Message] = []
        final: list[FuEvent] = []
        for event in events:
            out.append(wire.Fu.from_event(event))
            self.latest[event.seq] = event
            if event.revision == 0:
                self.stats.fus += 1
            else:
                self.stats.fu_revisions += 1
            if event.end is not None and event.seq not in self._final_seen:
                self._final_seen.add(event.seq)
                final.append(event)
        if self.brows is not None and final:
            out += self._expressions(self.brows.add_fus(final))
        return out

    def key(self, key: str) -> list[wire.Message]:
        event = self.keys.press(key, self.media_time)
        return self._expressions([event] if event else [])

    def _expressions(self, events: Iterable[ExpressionEvent]) -> list[wire.Message]:
        out: list[wire.Message] = [wire.Expr.from_event(e) for e in events]
        self.stats.expressions += len(out)
        return out
