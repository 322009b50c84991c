"""Shared fixtures: where the repository's test data lives, a free port, an X server."""

from __future__ import annotations

import os
import select
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "tests" / "data"
LIBRIVOX = DATA / "librivox"


@pytest.fixture
def librivox_dir() -> Path:
    return LIBRIVOX


@pytest.fixture
def librivox_clips() -> list[Path]:
    """The WAV files of the bundled LibriVox clips, sorted."""
    return sorted(LIBRIVOX.glob("*.wav"))


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on (for a relay that is down or restarts)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def xvfb() -> Iterator[str]:
    """An Xvfb server on a display it picks itself; -displayfd reports it once it accepts clients.

    -noreset: an X server otherwise resets when its last client leaves, and refuses the next test's
    window while it does ("Failed to open display", one run in three)."""
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write_fd), "-screen", "0", "1024x768x24", "-nolisten", "tcp", "-noreset"],
        pass_fds=(write_fd,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write_fd)
    try:
        ready, _, _ = select.select([read_fd], [], [], 20.0)
        assert ready, "Xvfb did not report a display within 20 s"
        number = os.read(read_fd, 64).decode().strip()
        assert number.isdigit(), f"Xvfb reported {number!r}"
        yield f":{number}"
    finally:
        os.close(read_fd)
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture
def display(xvfb: str, monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("DISPLAY", xvfb)
    return xvfb


PHOTO = DATA / "photos" / "astronaut.jpg"


@pytest.fixture(scope="session")
def photo_path() -> Path:
    """A public-domain portrait, smiling with its teeth showing (see tests/data/photos/README.md)."""
    return PHOTO


@pytest.fixture(scope="session")
def fitted_face(tmp_path_factory: pytest.TempPathFactory) -> object:
    """The head fitted to the test photo, as an `OwnFace` (its .face bytes and what they build)."""
    from lipsynch.client.face.photo import face_from_photo

    return face_from_photo(PHOTO)


@pytest.fixture(scope="session")
def face_file(fitted_face: object, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fitted face written as a .face file."""
    path = tmp_path_factory.mktemp("face") / "astronaut.face"
    path.write_bytes(fitted_face.data)  # type: ignore[attr-defined]
    return path
