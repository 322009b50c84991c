"""The bit-packed key frame has exactly the paper's size and round-trips within 2^-B."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipsynch.common.errors import InvalidField, InvalidInput
from lipsynch.common.fu import key_positions
from lipsynch.common.keyframe_codec import KeyFrameCodec, paper_keyframe_bits, side_names
from lipsynch.common.muscles import JAW, JAW_CLOSED, JAW_MAX, MOUTH_MUSCLES, MUSCLES


def all_thirteen(codec: KeyFrameCodec) -> dict[str, float]:
    frame = {name: 0.5 for name in side_names(MOUTH_MUSCLES)}
    frame[JAW] = 95.0
    return frame


@pytest.mark.parametrize("bits", [8, 12, 16, 24])
def test_six_pairs_and_the_jaw_take_exactly_the_papers_bits(bits: int) -> None:
    codec = KeyFrameCodec(MOUTH_MUSCLES, factor_bits=bits)
    assert codec.muscle_count == 12
    expected = 13 * (math.ceil(math.log2(12 + 1)) + bits)
    assert paper_keyframe_bits(12, bits) == expected
    frame = all_thirteen(codec)
    assert len(frame) == 13
    assert codec.frame_bits(len(frame)) == expected
    assert len(codec.encode(frame)) == math.ceil(expected / 8)


def test_full_model_muscle_count() -> None:
    codec = KeyFrameCodec(MUSCLES)
    assert codec.muscle_count == 2 * len(MUSCLES) == 24
    assert codec.index_bits == 5
    frame = all_thirteen(codec)
    assert codec.frame_bits(13) == paper_keyframe_bits(24) == 13 * (5 + 16) == 273
    assert len(codec.encode(frame)) * 8 - 273 < 8


def test_entries_from_a_pose_send_both_sides_and_only_active_ones() -> None:
    (aw2,) = (key_positions("AW").positions or ())[1:]
    entries = KeyFrameCodec.entries_from_pose(aw2)
    assert entries == {"ILS.L": 1.0, "ILS.R": 1.0, "ILI.L": 1.0, "ILI.R": 1.0, JAW: 91.0}
    assert KeyFrameCodec.entries_from_pose(key_positions("p").first or {}) == {}


names = st.sampled_from(side_names(MUSCLES) + (JAW,))


@st.composite
def frames(draw: st.DrawFn) -> dict[str, float]:
    chosen = draw(st.lists(names, unique=True, max_size=25))
    out = {}
    for name in chosen:
        if name == JAW:
            out[name] = draw(st.floats(JAW_CLOSED, JAW_MAX))
        else:
            out[name] = draw(st.floats(0.0, 1.0))
    return out


@settings(max_examples=400, deadline=None)
@given(frames(), st.integers(8, 32))
def test_round_trip_stays_within_one_step(frame: dict[str, float], bits: int) -> None:
    codec = KeyFrameCodec(MUSCLES, factor_bits=bits)
    data = codec.encode(frame)
    assert len(data) == math.ceil(codec.frame_bits(len(frame)) / 8)
    decoded = codec.decode(data)
    assert list(decoded) == list(frame)
    for name, value in frame.items():
        span = JAW_MAX - JAW_CLOSED if name == JAW else 1.0
        assert abs(decoded[name] - value) / span <= 2.0**-bits


def test_decode_rejects_bad_frames() -> None:
    codec = KeyFrameCodec(MOUTH_MUSCLES)
    one = codec.encode({"ZMJ.L": 0.5})
    with pytest.raises(InvalidField, match="twice"):
        codec.decode(_twice(codec))
    with pytest.raises(InvalidField, match="index"):
        codec.decode(bytes([0xF0, 0, 0]))  # index 15 of 13 symbols
    with pytest.raises(InvalidField, match="padding"):
        codec.decode(one[:-1] + bytes([one[-1] | 0x01]))
    with pytest.raises(InvalidInput):
        codec.encode({"ZMJ.L": 1.5})
    with pytest.raises(InvalidInput):
        codec.encode({"NOSE.L": 0.5})
    with pytest.raises(InvalidInput):
        KeyFrameCodec(MOUTH_MUSCLES, factor_bits=4)


def _twice(codec: KeyFrameCodec) -> bytes:
    single = codec.encode({"ZMJ.L": 0.25, "ILS.L": 0.25})
    # Rewrite the second entry's index to the first's: ZMJ.L is index 0.
    value = int.from_bytes(single, "big")
    pad = len(single) * 8 - 2 * codec.entry_bits
    value >>= pad
    second_index_shift = codec.factor_bits
    value &= ~(((1 << codec.index_bits) - 1) << second_index_shift)
    return (value << pad).to_bytes(len(single), "big")
