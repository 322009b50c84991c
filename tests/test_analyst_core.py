"""The analyst's packets-to-blocks step, with real Opus: media time from the party's sample clock."""

from __future__ import annotations

import numpy as np

from lipsynch.client.analyst_service.core import PacketsToBlocks
from lipsynch.client.media.opus import OpusDecoder, OpusEncoder


def packets(count: int) -> list[bytes]:
    encoder = OpusEncoder()
    t = np.arange(320 * count) / 16000
    tone = (8000 * np.sin(2 * np.pi * 220 * t)).astype(np.int16)
    return [encoder.encode(tone[i * 320 : (i + 1) * 320]) for i in range(count)]


def test_blocks_carry_the_senders_sample_clock_and_gaps_are_concealed() -> None:
    opus = packets(30)
    to_blocks = PacketsToBlocks(OpusDecoder().decode, max_gap=5)
    starts = []
    for seq in [*range(10), *range(12, 20)]:  # two packets lost
        starts += [b.start_sample for b in to_blocks.add(seq + 100, opus[seq])]
    assert starts == [320 * s for s in range(100, 120)]
    assert to_blocks.stats.concealed == 2
    assert to_blocks.add(105, opus[5]) == [] and to_blocks.stats.out_of_order == 1
    blocks = to_blocks.add(140, opus[20])  # too long a gap to conceal: analysis goes on from here
    assert [b.start_sample for b in blocks] == [140 * 320] and to_blocks.stats.restarts == 1
    loud = to_blocks.add(141, opus[21])[0].samples
    assert np.abs(loud.astype(float)).max() > 2000  # real decoded sound, not silence
