"""Writing rendered frames: PNG images and MP4 files with an audio track."""

from __future__ import annotations

from .mp4 import Mp4Writer
from .png import write_png

__all__ = ["Mp4Writer", "write_png"]
