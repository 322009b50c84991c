"""Frames from a camera device or a recording, through PyAV, with their times in seconds.

A recording's frames carry their own timestamps, counted from its first
frame: the call lines them up with the audio's media time (both start at
0). A camera's frames are stamped by the reader when they arrive. Frames
larger than `MAX_SIZE` are scaled down in the decoder: the landmark model
works on 192x192 crops, and 640x480 is plenty to find the face.

Every failure to open is a `DeviceError` in one line (no such device, busy,
not a video), raised in the reading thread and told to the call, which goes
on from the voice alone.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from lipsynch.common.errors import DeviceError

#: The largest frame handed to the tracker (width, height); larger ones are scaled down.
MAX_SIZE = (640, 480)
#: The camera a bare `--camera` opens.
DEFAULT_DEVICE = "/dev/video0" if sys.platform.startswith("linux") else "0"


@dataclass(frozen=True)
class FrameSpec:
    """Where frames come from: a camera device (live) or a recording file (paced by the call)."""

    device: str | None = None
    video: Path | None = None

    @property
    def live(self) -> bool:
        return self.video is None

    def describe(self) -> str:
        return f"the camera {self.device}" if self.video is None else f"the video {self.video}"


def device_path(device: str | None) -> str:
    """`--camera` with nothing, a number, or a path: the device to open."""
    if not device:
        return DEFAULT_DEVICE
    if device.isdigit() and sys.platform.startswith("linux"):
        return f"/dev/video{device}"
    return device


def _fitted(width: int, height: int) -> tuple[int, int]:
    scale = min(1.0, MAX_SIZE[0] / max(width, 1), MAX_SIZE[1] / max(height, 1))
    return max(16, int(width * scale) // 2 * 2), max(16, int(height * scale) // 2 * 2)


def _open(spec: FrameSpec) -> Any:
    import av

    what = spec.describe()
    try:
        if spec.video is not None:
            if not spec.video.is_file():
                raise DeviceError(f"cannot read {what}: no such file")
            return av.open(str(spec.video))
        fmt = (
            "v4l2"
            if sys.platform.startswith("linux")
            else ("avfoundation" if sys.platform == "darwin" else "dshow")
        )
        return av.open(
            device_path(spec.device), format=fmt, options={"video_size": "640x480", "framerate": "30"}
        )
    except DeviceError:
        raise
    except av.error.FileNotFoundError:
        raise DeviceError(f"cannot open {what}: no such device or file") from None
    except (av.error.PermissionError, av.error.BlockingIOError) as exc:
        raise DeviceError(
            f"cannot open {what}: {exc.strerror or 'refused'} (is another program using it?)"
        ) from None
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise DeviceError(f"cannot open {what}: {reason}") from None


def read_frames(spec: FrameSpec) -> Iterator[tuple[float, np.ndarray]]:
    """(seconds from the first frame, (H, W, 3) uint8 RGB) for every frame, in order."""
    import av

    container = _open(spec)
    try:
        if not container.streams.video:
            raise DeviceError(f"cannot read {spec.describe()}: it has no video")
        stream = container.streams.video[0]
        stream.thread_count = 1  # one core for decoding and tracking together
        size = _fitted(stream.codec_context.width or MAX_SIZE[0], stream.codec_context.height or MAX_SIZE[1])
        first: float | None = None
        count = 0
        rate = float(stream.average_rate or 30)
        try:
            for frame in container.decode(stream):
                if frame.pts is not None and frame.time_base is not None:
                    t = float(frame.pts * Fraction(frame.time_base))
                else:
                    t = count / rate
                first = t if first is None else first
                count += 1
                rgb = frame.to_ndarray(format="rgb24", width=size[0], height=size[1])
                yield t - first, rgb
        except av.error.FFmpegError as exc:
            if count == 0:
                raise DeviceError(f"cannot read {spec.describe()}: {exc}") from None
            # a recording cut short ends where it breaks; what was read counts
    finally:
        container.close()
