"""The `.face` file: a fitted face, small enough to send once at the start of a call.

    "LSFACE" | version u16 | body length u32 | body (msgpack) | SHA-256 of all before it

The body holds the shape (`shape.WARP_POINT_COUNT` model (x, y) points as
little-endian float32), the skin and hair tones, the atlas box the photo
covers and the photo's part of the atlas as a WebP image with alpha. Every
field is checked on reading; a file that is truncated, altered, from a
newer version or over `MAX_FACE_MODEL_BYTES` is refused with one line.

Both ends render what the file holds (the sender too, after a round trip),
so the caller sees the face the peer sees.
"""

from __future__ import annotations

import hashlib
import io
import os
import struct
from typing import Any

import msgpack
import numpy as np
from PIL import Image

from lipsynch.common.errors import InvalidInput
from lipsynch.common.wire.fields import MAX_FACE_MODEL_BYTES

from .fit import CROP_SCALE, HEAD_WIDTH, FaceFit
from .shape import WARP_POINT_COUNT
from .texture import SIZE

MAGIC = b"LSFACE"
VERSION = 1
_HEADER = struct.Struct(">6sHI")
_DIGEST = 32
#: WebP qualities tried in turn until the file fits the cap.
QUALITIES = (82, 72, 60, 45, 30)


class ModelFileError(InvalidInput):
    """A `.face` file (or the bytes of one from the wire) that cannot be used."""


def encode(fit: FaceFit) -> bytes:
    """The file's bytes; the texture's quality drops until the whole fits `MAX_FACE_MODEL_BYTES`."""
    for quality in QUALITIES:
        buf = io.BytesIO()
        Image.fromarray(fit.crop, "RGBA").save(buf, format="WEBP", quality=quality, method=4)
        body: bytes = msgpack.packb(
            {
                "shape": np.asarray(fit.shape, "<f4").tobytes(),
                "tone": [float(v) for v in fit.tone],
                "hair": [float(v) for v in fit.hair],
                "box": [int(v) for v in fit.box],
                "tex": buf.getvalue(),
            },
            use_bin_type=True,
        )
        head = _HEADER.pack(MAGIC, VERSION, len(body))
        data = head + body
        data += hashlib.sha256(data).digest()
        if len(data) <= MAX_FACE_MODEL_BYTES:
            return data
    raise ModelFileError(f"the fitted face does not fit in {MAX_FACE_MODEL_BYTES} bytes")


def decode(data: bytes, what: str = "the face model") -> FaceFit:
    """The fit a file holds, every field checked."""
    if len(data) > MAX_FACE_MODEL_BYTES:
        raise ModelFileError(
            f"{what} is {len(data)} bytes, more than the {MAX_FACE_MODEL_BYTES} a face model may be"
        )
    if len(data) < _HEADER.size or not data.startswith(MAGIC):
        raise ModelFileError(f"{what} is not a lipsynch face model (no LSFACE header)")
    magic, version, length = _HEADER.unpack_from(data)
    if version > VERSION:
        raise ModelFileError(
            f"{what} is format version {version}, newer than this lipsynch reads ({VERSION}): update lipsynch"
        )
    if version < 1:
        raise ModelFileError(f"{what} has an invalid format version {version}")
    if len(data) < _HEADER.size + length + _DIGEST:
        raise ModelFileError(
            f"{what} is truncated ({len(data)} bytes, the header says {_HEADER.size + length + _DIGEST})"
        )
    if len(data) > _HEADER.size + length + _DIGEST:
        raise ModelFileError(f"{what} has {len(data) - _HEADER.size - length - _DIGEST} bytes after its end")
    signed = data[: _HEADER.size + length]
    if hashlib.sha256(signed).digest() != data[_HEADER.size + length :]:
        raise ModelFileError(f"{what} is damaged or was altered (checksum mismatch)")
    try:
        body = msgpack.unpackb(signed[_HEADER.size :], raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types for bad input
        raise ModelFileError(f"{what} has an unreadable body: {exc}") from None
    return _fit_from_body(body, what)


def _fit_from_body(body: Any, what: str) -> FaceFit:
    def bad(field: str) -> ModelFileError:
        return ModelFileError(f"{what} has an invalid {field}")

    if not isinstance(body, dict) or set(body) != {"shape", "tone", "hair", "box", "tex"}:
        raise bad("body (fields missing or unknown)")
    raw = body["shape"]
    if not isinstance(raw, bytes) or len(raw) != WARP_POINT_COUNT * 2 * 4:
        raise bad("shape")
    shape = np.frombuffer(raw, "<f4").reshape(WARP_POINT_COUNT, 2).astype(np.float32)
    if not np.isfinite(shape).all() or np.abs(shape).max() > 2.0:
        raise bad("shape (points outside the head)")
    tones = []
    for key in ("tone", "hair"):
        value = body[key]
        if (
            not isinstance(value, list)
            or len(value) != 3
            or not all(isinstance(v, float) and 0.0 <= v <= 1.0 for v in value)
        ):
            raise bad(key)
        tones.append((value[0], value[1], value[2]))
    box = body["box"]
    if (
        not isinstance(box, list)
        or len(box) != 4
        or not all(type(v) is int for v in box)
        or not (0 <= box[0] < box[2] <= HEAD_WIDTH and 0 <= box[1] < box[3] <= SIZE)
    ):
        raise bad("texture box")
    tex = body["tex"]
    if not isinstance(tex, bytes):
        raise bad("texture")
    try:
        with Image.open(io.BytesIO(tex), formats=["WEBP"]) as img:
            expected = (
                max(1, round((box[2] - box[0]) * CROP_SCALE)),
                max(1, round((box[3] - box[1]) * CROP_SCALE)),
            )
            if img.size != expected:
                raise bad(f"texture size {img.size[0]}x{img.size[1]} (expected {expected[0]}x{expected[1]})")
            crop = np.asarray(img.convert("RGBA"))
    except ModelFileError:
        raise
    except Exception:  # Pillow raises many types for a corrupt image
        raise bad("texture (not a WebP image)") from None
    return FaceFit(shape, tones[0], tones[1], (box[0], box[1], box[2], box[3]), crop)


def write(path: str | os.PathLike[str], fit: FaceFit | bytes) -> int:
    """Write a fit, or the bytes of an encoded one (as they are: no second lossy encoding)."""
    data = fit if isinstance(fit, bytes) else encode(fit)
    try:
        with open(path, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise InvalidInput(f"cannot write {path}: {exc.strerror or exc}") from None
    return len(data)


def read(path: str | os.PathLike[str]) -> FaceFit:
    return decode(read_bytes(path), what=str(path))


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """The file's bytes, refused early when over the cap (checked in full by `decode`)."""
    try:
        size = os.path.getsize(path)
        if size > MAX_FACE_MODEL_BYTES:
            raise ModelFileError(
                f"{path} is {size} bytes, more than the {MAX_FACE_MODEL_BYTES} a face model may be"
            )
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise InvalidInput(f"cannot read the face model {path}: {exc.strerror or exc}") from None
