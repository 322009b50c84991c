"""Shared fixtures: where the repository's test data lives."""

from __future__ import annotations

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
