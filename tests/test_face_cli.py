"""`lipsynch face`: one pose, the contact sheet, the benchmark, and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lipsynch.client.cli import main
from lipsynch.client.measurement.mouth_pixels import mouth_opening_px


def load(path: Path) -> np.ndarray:
    with Image.open(path) as img:
        return np.asarray(img.convert("RGB"))


def test_renders_one_fu_with_an_expression(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "aw.png"
    assert main(["face", "--fu", "AW", "--expression", "smile:0.6", "--out", str(out)]) == 0
    img = load(out)
    assert img.shape == (480, 640, 3)
    assert mouth_opening_px(img) > 10  # AW's first position: jaw 94
    closed = tmp_path / "m.png"
    assert main(["face", "--fu", "m", "--out", str(closed)]) == 0
    assert mouth_opening_px(load(closed)) == 0.0


def test_size_and_second_diphthong_position(tmp_path: Path) -> None:
    out = tmp_path / "aw2.png"
    assert main(["face", "--fu", "AW", "--position", "2", "--size", "320x240", "--out", str(out)]) == 0
    with Image.open(out) as img:
        assert img.size == (320, 240)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["face", "--fu", "XX", "--out", "x.png"], "unknown FU"),
        (["face", "--fu", "AA", "--position", "2", "--out", "x.png"], "one position"),
        (["face", "--expression", "grin:0.5", "--out", "x.png"], "unknown expression"),
        (["face", "--expression", "smile:2", "--out", "x.png"], "between 0 and 1"),
        (["face", "--pose", "jaw=wide", "--out", "x.png"], "not a number"),
        (["face", "--size", "640by480", "--out", "x.png"], "--size"),
        (["face", "--fu", "AA"], "--out"),
    ],
)
def test_errors_are_one_line(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]


def test_contact_sheet(tmp_path: Path) -> None:
    out = tmp_path / "sheet.png"
    assert main(["face", "--sheet", "--out", str(out)]) == 0
    img = load(out)
    assert img.shape[0] > 1000 and img.shape[1] == 8 * 200  # 47 key positions, 8 a row


def test_benchmark_prints_json_last(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["face", "--benchmark", "--json", "--frames", "20", "--size", "160x120"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    assert result["frames"] == 20 and result["width"] == 160
    assert result["fps"] > 1.0
    assert any(line.startswith("fps") for line in lines[:-1])
