"""Shared fixtures: where the repository's test data lives."""

from __future__ import annotations

import socket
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
