"""A served party's audio packets back to audio blocks on its own sample clock (pure).

Packet `seq` holds samples ``seq * 320 ..`` of the party's capture, so a
block's media time is the party's (docs/design.md section 2.1) whatever the
network did. Packets come in order over one websocket; a gap (a reconnect)
is filled with the decoder's concealment, so the analysis sees a
continuous stream; a gap longer than `max_gap` frames, or a packet from
before the newest, is not analysed (`stats` counts both).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lipsynch.client.audio.blocks import AudioBlock

FRAME_SAMPLES = 320


@dataclass
class AnalystStats:
    packets: int = 0
    concealed: int = 0
    out_of_order: int = 0
    restarts: int = 0


class PacketsToBlocks:
    """`add(seq, payload)` returns the blocks to analyse, in order, concealing short gaps."""

    def __init__(self, decode: Callable[[bytes | None], np.ndarray], max_gap: int = 250) -> None:
        self.decode = decode
        self.max_gap = max_gap
        self.next_seq: int | None = None
        self.stats = AnalystStats()

    def add(self, seq: int, payload: bytes) -> list[AudioBlock]:
        self.stats.packets += 1
        blocks: list[AudioBlock] = []
        if self.next_seq is not None and seq < self.next_seq:
            self.stats.out_of_order += 1
            return blocks
        if self.next_seq is not None and seq - self.next_seq > self.max_gap:
            self.stats.restarts += 1  # too long to conceal: analysis goes on from here
            self.next_seq = seq
        if self.next_seq is not None:
            for missing in range(self.next_seq, seq):
                self.stats.concealed += 1
                blocks.append(AudioBlock(self._samples(None), missing * FRAME_SAMPLES))
        blocks.append(AudioBlock(self._samples(payload), seq * FRAME_SAMPLES))
        self.next_seq = seq + 1
        return blocks

    def _samples(self, payload: bytes | None) -> np.ndarray:
        samples = np.asarray(self.decode(payload), dtype=np.int16)
        if len(samples) != FRAME_SAMPLES:
            fixed = np.zeros(FRAME_SAMPLES, dtype=np.int16)
            fixed[: min(len(samples), FRAME_SAMPLES)] = samples[:FRAME_SAMPLES]
            samples = fixed
        return samples
