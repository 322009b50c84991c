"""`AudioBlock`: a block of captured audio stamped with media time (docs/design.md section 2.1).

Media time is an integer sample index with a rate, never a float clock:
``start_sample / rate`` is when the block's first sample was captured,
counted from the start of the stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lipsynch.common.errors import AudioFormatError, InvalidInput

RATE = 16000


@dataclass(frozen=True)
class AudioBlock:
    """`samples` (int16, mono) starting at sample `start_sample` of a stream at `rate` Hz."""

    samples: np.ndarray
    start_sample: int
    rate: int = RATE

    def __post_init__(self) -> None:
        if self.samples.dtype != np.int16 or self.samples.ndim != 1:
            raise AudioFormatError(
                f"an audio block must be mono int16, got {self.samples.dtype} shaped {self.samples.shape}"
            )
        if self.start_sample < 0 or self.rate <= 0:
            raise AudioFormatError("an audio block needs start_sample >= 0 and a positive rate")

    @property
    def start(self) -> float:
        return self.start_sample / self.rate

    @property
    def end(self) -> float:
        return (self.start_sample + len(self.samples)) / self.rate

    @property
    def end_sample(self) -> int:
        return self.start_sample + len(self.samples)

    @property
    def duration(self) -> float:
        return len(self.samples) / self.rate


def blocks_of(
    samples: np.ndarray, block_samples: int = 320, rate: int = RATE, start_sample: int = 0
) -> list[AudioBlock]:
    """Cut a whole recording into consecutive blocks (the last one may be shorter)."""
    if block_samples <= 0:
        raise AudioFormatError(f"block size must be positive, got {block_samples}")
    return [
        AudioBlock(samples[i : i + block_samples], start_sample + i, rate)
        for i in range(0, len(samples), block_samples)
    ]


def next_samples(block: AudioBlock, fed: int, rate: int) -> np.ndarray:
    """`block`'s samples for an analysis that has had `fed` samples at `rate`, checked.

    A block at another rate, or one that overlaps what was fed, is refused;
    a gap before it (dropped audio) is filled with silence, so media time
    stays right.
    """
    if block.rate != rate:
        raise AudioFormatError(f"block at {block.rate} Hz fed to a {rate} Hz analysis")
    if block.start_sample < fed:
        raise InvalidInput(
            f"audio block at sample {block.start_sample} overlaps what was analysed (up to {fed})"
        )
    if block.start_sample > fed:
        return np.concatenate([np.zeros(block.start_sample - fed, dtype=np.int16), block.samples])
    return block.samples
