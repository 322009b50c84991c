"""The .face file: round trip, and every way a file can be bad gets one line."""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.cli import main
from lipsynch.client.face import model_file
from lipsynch.client.face.model_file import ModelFileError, decode, encode
from lipsynch.client.face.photo import OwnFace
from lipsynch.common.wire import MAX_FACE_MODEL_BYTES


def resign(data: bytes) -> bytes:
    """The same bytes with a valid checksum (to test the checks behind it)."""
    body = data[:-32]
    return body + hashlib.sha256(body).digest()


def test_round_trip_is_exact(fitted_face: OwnFace) -> None:
    again = decode(fitted_face.data)
    assert np.array_equal(again.shape, fitted_face.fit.shape)
    assert again.box == fitted_face.fit.box and again.tone == fitted_face.fit.tone
    assert np.array_equal(again.crop, fitted_face.fit.crop)
    assert decode(encode(again)).box == again.box
    assert len(fitted_face.data) <= MAX_FACE_MODEL_BYTES


def tampered(data: bytes, case: str) -> bytes:
    if case == "truncated":
        return data[: len(data) // 2]
    if case == "altered":
        flipped = bytearray(data)
        flipped[len(data) // 2] ^= 0x40
        return bytes(flipped)
    if case == "newer":
        return resign(data[:6] + struct.pack(">H", 99) + data[8:])
    if case == "oversize":
        return data + b"\0" * (MAX_FACE_MODEL_BYTES + 1 - len(data))
    if case == "not a model":
        return b"GIF89a" + bytes(200)
    if case == "bad texture":
        start = data.index(b"RIFF")
        broken = bytearray(data)
        broken[start + 20 : start + 60] = bytes(40)
        return resign(bytes(broken))
    raise AssertionError(case)


CASES = [
    ("truncated", "is truncated"),
    ("altered", "checksum mismatch"),
    ("newer", "newer than this lipsynch reads"),
    ("oversize", "more than the 60000"),
    ("not a model", "not a lipsynch face model"),
    ("bad texture", "invalid texture"),
]


@pytest.mark.parametrize("case, message", CASES)
def test_bad_files_are_refused_with_one_line(case: str, message: str, fitted_face: OwnFace) -> None:
    with pytest.raises(ModelFileError, match=message):
        decode(tampered(fitted_face.data, case))


@pytest.mark.parametrize("case, message", CASES[:3])
def test_face_command_refuses_a_bad_model(
    case: str, message: str, fitted_face: OwnFace, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.face"
    path.write_bytes(tampered(fitted_face.data, case))
    assert main(["face", "--model", str(path), "--out", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(path) in err[0]


def test_a_missing_model_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["face", "--model", str(tmp_path / "none.face"), "--out", str(tmp_path / "x.png")]) == 1
    assert "cannot read the face model" in capsys.readouterr().err


def test_write_and_read_a_file(fitted_face: OwnFace, tmp_path: Path) -> None:
    path = tmp_path / "me.face"
    assert model_file.write(path, fitted_face.data) == len(fitted_face.data)
    assert model_file.read_bytes(path) == fitted_face.data  # what was rendered is what is sent
    assert model_file.write(path, fitted_face.fit) <= MAX_FACE_MODEL_BYTES
    assert np.array_equal(model_file.read(path).shape, fitted_face.fit.shape)
