"""`AudioBlock`: a block of captured audio stamped with media time (DESIGN.md section 2).

Media time is an integer sample index with a rate, never a float clock:
``start_sample / rate`` is when the block's first sample was captured,
counted from the start of the stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lipsynch.common.errors import AudioFormatError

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
                f"an audio block must be mono int16, got {self.samples.dtype} shaped {self.samples.shape}")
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


def blocks_of(samples: np.ndarray, block_samples: int = 320, rate: int = RATE,
              start_sample: int = 0) -> list[AudioBlock]:
    """Cut a whole recording into consecutive blocks (the last one may be shorter)."""
    if block_samples <= 0:
        raise AudioFormatError(f"block size must be positive, got {block_samples}")
    return [AudioBlock(samples[i:i + block_samples], start_sample + i, rate)
            for i in range(0, len(samples), block_samples)]
