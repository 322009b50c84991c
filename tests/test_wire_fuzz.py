"""Fuzzing the decoder: any bytes either parse to a valid message or raise a ProtocolError."""

from __future__ import annotations

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lipsynch.common.errors import ProtocolError
from lipsynch.common.fu import FU_NAMES
from lipsynch.common.wire import MESSAGE_TYPES, Fu, Message, encode, parse

FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_scalars = (
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats(allow_nan=True)
    | st.text(max_size=20) | st.binary(max_size=40)
)  # fmt: skip
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=12,
)
_keys = st.sampled_from(["v", "t", "i", "f", "s", "r", "d", "e", "m", "p", "c", "n", "id", "st", "room",
                         "token", "party", "caps", "face", "peer", "reason", "code", "x"])  # fmt: skip


def _check(data: bytes) -> None:
    try:
        msg = parse(data)
    except ProtocolError as exc:
        assert str(exc)
        return
    # Whatever parses is a valid message that encodes again (and parses to itself).
    again = encode(msg)
    assert parse(again) == msg


@FUZZ
@given(st.binary(max_size=200))
def test_random_bytes(data: bytes) -> None:
    _check(data)


@FUZZ
@given(
    st.sampled_from(MESSAGE_TYPES + ("bogus",)),
    st.dictionaries(_keys, _values, max_size=8),
    st.sampled_from([1, 1, 1, 0, 2, True]),
)
def test_maps_shaped_like_messages(kind: str, fields: dict[str, object], version: object) -> None:
    frame = {**fields, "v": version, "t": kind}
    _check(msgpack.packb(frame, use_bin_type=True))


@FUZZ
@given(st.sampled_from(MESSAGE_TYPES), st.binary(max_size=64), st.integers(0, 63))
def test_corrupted_valid_frames(kind: str, noise: bytes, at: int) -> None:
    base = {
        "fu": Fu(7, 1, "AW", 12.5, 12.75, 12.6),
    }.get(kind)
    data = encode(base) if base is not None else msgpack.packb({"v": 1, "t": kind}, use_bin_type=True)
    at = min(at, len(data))
    _check(data[:at] + noise + data[at + len(noise) :])


_fus = st.builds(
    lambda seq, rev, fu, start_ms, dur_ms, emit: Fu(
        seq, rev, fu, start_ms / 1000, None if dur_ms is None else (start_ms + dur_ms) / 1000,
        None if emit is None else emit / 1000,
    ),
    st.integers(0, 2**32 - 1), st.integers(0, 2**16 - 1), st.sampled_from(FU_NAMES),
    st.integers(0, 2**31), st.none() | st.integers(1, 10**6), st.none() | st.integers(0, 2**31),
)  # fmt: skip


@FUZZ
@given(_fus)
def test_fu_round_trip_property(msg: Message) -> None:
    assert parse(encode(msg)) == msg
