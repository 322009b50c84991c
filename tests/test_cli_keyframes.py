"""`lipsynch keyframes`: JSON lines, --at, --table, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from lipsynch.client.cli import main


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_lines_per_frame(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "keyframes", "--fps", "30", "--fus", "n:0.100 AW:0.400 rest:0.200")
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 3 + 12 + 6
    first = rows[0]
    assert set(first) == {"frame", "t", "fu", "kind", "params"}
    assert set(first["params"]) == {"jaw", "ZMJ", "ILS", "ILI", "MENT", "RIS", "OO"}
    assert first == {
        "frame": 0,
        "t": 0.0,
        "fu": "n",
        "kind": "key",
        "params": {"jaw": 91.5, "ZMJ": 0, "ILS": 0, "ILI": 0, "MENT": 0, "RIS": 0, "OO": 0},
    }
    assert rows[7]["kind"] == "key" and rows[7]["params"]["ILS"] == 1.0
    assert [r["frame"] for r in rows] == list(range(21))


def test_at_prints_the_clock_driven_pose(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "keyframes", "--fus", "n:0.1 AW:0.4", "--at", "0.05,0.12,9")
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert [r["fu"] for r in rows] == ["n", "AW", "rest"]
    assert rows[0]["params"]["jaw"] == pytest.approx(92.75)
    assert rows[1]["params"]["ILS"] == pytest.approx(0.15)


def test_table(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "keyframes", "--table", "--fus", "n:0.1 AW:0.4")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split()[:4] == ["frame", "t", "(s)", "fu"]
    assert len(lines) == 1 + 15
    assert lines[8].split()[2:4] == ["AW", "key"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--fus", "n:0.1 QQ:0.2"], "unknown FU 'QQ'"),
        (["--fus", "n:0"], "must be positive"),
        (["--fus", "n:-0.2"], "must be positive"),
        (["--fus", "n:0.1", "--fps", "0"], "frame rate"),
        (["--fus", "n:0.1", "--fps", "-30"], "frame rate"),
        (["--fus", "n0.1"], "malformed FU item"),
        (["--fus", "n:x"], "not a number"),
        (["--fus", ""], "no FUs"),
        (["--fus", "n:0.1", "--at", "0.1,soon"], "--at"),
    ],
)
def test_bad_input_gets_one_line_and_nonzero_exit(
    capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    code, out, err = run(capsys, "keyframes", *args)
    assert code != 0
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("lipsynch: error: ") and message in err


def test_installed_command_never_prints_a_traceback() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "lipsynch.client.cli", "keyframes", "--fus", "AW:0.1 zz:1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("lipsynch: error: unknown FU 'zz'")


def test_top_level_help_lists_keyframes(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "keyframes" in out
    code, _, err = run(capsys, "no-such-command")
    assert code == 2 and "unknown command" in err
