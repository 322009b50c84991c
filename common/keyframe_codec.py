"""The paper's bit-packed key frame: a muscle index and a B-bit factor per entry.

A key frame lists the muscles (each side separately, as the paper counts
them) and the jaw joint that are active, each as ``ceil(log2(N + 1))`` index
bits and B factor bits, with N the number of muscles in the model; the
``+ 1`` symbol is the jaw joint. Six pairs and the jaw are 13 entries:
``13 * (ceil(log2(N + 1)) + B)`` bits, exactly the paper's figure. There is
no header: the entry count follows from the byte length, because an entry
is longer than the at most 7 bits of padding (B >= 8).

Factors are quantised uniformly: a muscle over [0, 1], the jaw over
[JAW_CLOSED, JAW_MAX] degrees; decode(encode(x)) is within half a step,
less than 2^-B of the range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from .errors import InvalidField, InvalidInput
from .muscles import JAW, JAW_CLOSED, JAW_MAX, MUSCLES, neutral_value

SIDES: tuple[str, str] = ("L", "R")


def side_names(pairs: Sequence[str]) -> tuple[str, ...]:
    """Per-side muscle names: ZMJ -> ZMJ.L, ZMJ.R."""
    return tuple(f"{pair}.{side}" for pair in pairs for side in SIDES)


def paper_keyframe_bits(muscle_count: int, factor_bits: int = 16, entries: int = 13) -> int:
    """The paper's bound: 13 * (ceil(log2(N + 1)) + B) bits for six pairs and the jaw."""
    return entries * (math.ceil(math.log2(muscle_count + 1)) + factor_bits)


class KeyFrameCodec:
    """Encodes {per-side muscle or "jaw": factor} to bytes and back."""

    def __init__(self, pairs: Sequence[str] = MUSCLES, factor_bits: int = 16) -> None:
        if not 8 <= factor_bits <= 32:
            raise InvalidInput(f"factor bits must be 8..32, got {factor_bits}")
        if len(set(pairs)) != len(pairs) or not pairs:
            raise InvalidInput("muscle pairs must be distinct and not empty")
        self.pairs = tuple(pairs)
        self.factor_bits = factor_bits
        self.symbols: tuple[str, ...] = side_names(self.pairs) + (JAW,)
        self.muscle_count = len(self.symbols) - 1
        self.index_bits = max(1, math.ceil(math.log2(self.muscle_count + 1)))
        self.entry_bits = self.index_bits + factor_bits
        self._index = {name: i for i, name in enumerate(self.symbols)}
        self._levels = (1 << factor_bits) - 1

    def frame_bits(self, entries: int) -> int:
        return entries * self.entry_bits

    def quantisation_step(self, name: str) -> float:
        span = (JAW_MAX - JAW_CLOSED) if name == JAW else 1.0
        return span / self._levels

    @staticmethod
    def entries_from_pose(pose: Mapping[str, float], pairs: Sequence[str] = MUSCLES) -> dict[str, float]:
        """The active entries of a symmetric pose: each side of each pulled pair, the jaw if open."""
        entries: dict[str, float] = {}
        for pair in pairs:
            value = pose.get(pair, 0.0)
            if value != neutral_value(pair):
                for side in SIDES:
                    entries[f"{pair}.{side}"] = value
        jaw = pose.get(JAW, JAW_CLOSED)
        if jaw != JAW_CLOSED:
            entries[JAW] = jaw
        return entries

    def _quantise(self, name: str, value: float) -> int:
        if not math.isfinite(value):
            raise InvalidInput(f"{name} factor is not finite")
        if name == JAW:
            norm = (value - JAW_CLOSED) / (JAW_MAX - JAW_CLOSED)
        else:
            norm = value
        if not -1e-12 <= norm <= 1 + 1e-12:
            raise InvalidInput(f"{name} = {value} is outside the codec's range")
        return round(min(max(norm, 0.0), 1.0) * self._levels)

    def _dequantise(self, name: str, q: int) -> float:
        norm = q / self._levels
        if name == JAW:
            return JAW_CLOSED + norm * (JAW_MAX - JAW_CLOSED)
        return norm

    def encode(self, frame: Mapping[str, float]) -> bytes:
        acc = 0
        nbits = 0
        for name, value in frame.items():
            if name not in self._index:
                raise InvalidInput(f"{name!r} is not a muscle of this codec")
            acc = (acc << self.entry_bits) | (self._index[name] << self.factor_bits)
            acc |= self._quantise(name, value)
            nbits += self.entry_bits
        pad = (-nbits) % 8
        return (acc << pad).to_bytes((nbits + pad) // 8, "big")

    def decode(self, data: bytes) -> dict[str, float]:
        total = len(data) * 8
        count = total // self.entry_bits
        pad = total - count * self.entry_bits
        if pad >= 8:
            raise InvalidField(f"key frame of {len(data)} bytes has {pad} bits of padding")
        acc = int.from_bytes(data, "big")
        if acc & ((1 << pad) - 1):
            raise InvalidField("key frame padding is not zero")
        acc >>= pad
        out: dict[str, float] = {}
        mask = (1 << self.factor_bits) - 1
        for k in range(count - 1, -1, -1):
            entry = (acc >> (k * self.entry_bits)) & ((1 << self.entry_bits) - 1)
            index = entry >> self.factor_bits
            if index >= len(self.symbols):
                raise InvalidField(f"key frame names muscle index {index}, the model has {len(self.symbols)}")
            name = self.symbols[index]
            if name in out:
                raise InvalidField(f"key frame names {name} twice")
            out[name] = self._dequantise(name, entry & mask)
        return out
