"""The peer's audio on a sound card, behind the call's own audio clock.

The call's audio clock is the `VirtualAudioClock` every receiver runs: it
pulls one frame from the jitter buffer every 20 ms of `time.monotonic`.
With a sound card, those frames also go to a sounddevice `OutputStream`
through a short queue (`FrameQueue`, pure). The device then plays each
frame its own output latency later, so the face is posed that much later
too (`latency`, from PortAudio's own figure), and the device's clock,
which runs a little faster or slower than the monotonic clock, is followed
by dropping or repeating one frame when the queue drifts past its bounds.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from lipsynch.common.errors import DeviceError

FRAME = 320


class FrameQueue:
    """Frames between the call's clock and the device's callback; pure."""

    def __init__(self, target: int = 3, high: int = 6) -> None:
        self.target = target
        self.high = high
        self._frames: deque[np.ndarray] = deque()
        self._last = np.zeros(FRAME, np.int16)
        self.dropped = 0
        self.repeated = 0
        self._primed = False

    def put(self, pcm: np.ndarray) -> None:
        self._frames.append(pcm)
        if len(self._frames) > self.high:  # the device runs slow: drop the oldest frame
            self._frames.popleft()
            self.dropped += 1

    def take(self) -> np.ndarray:
        """The next frame for the device: silence until primed, the last one again when empty."""
        if not self._primed:
            if len(self._frames) < self.target:
                return np.zeros(FRAME, np.int16)
            self._primed = True
        if not self._frames:  # the device runs fast: repeat, softly
            self.repeated += 1
            return (self._last // 2).astype(np.int16)
        self._last = self._frames.popleft()
        return self._last

    def __len__(self) -> int:
        return len(self._frames)


class DeviceAudioOut:
    """The default (or a named) output device, fed frame by frame."""

    def __init__(self, device: int | str | None = None, rate: int = 16000) -> None:
        try:
            import sounddevice as sd
        except OSError as exc:
            raise DeviceError(f"no audio output: {exc}") from None
        self.queue = FrameQueue()
        try:
            self._stream: Any = sd.OutputStream(
                samplerate=rate,
                blocksize=FRAME,
                channels=1,
                dtype="int16",
                device=device,
                latency="low",
                callback=self._callback,
            )
            self._stream.start()
        except (sd.PortAudioError, ValueError) as exc:
            raise DeviceError(f"cannot open an audio output ({exc}); see 'lipsynch devices'") from None
        self.latency = float(self._stream.latency) + self.queue.target * FRAME / rate

    def _callback(self, outdata: Any, frames: int, timing: Any, status: Any) -> None:
        pcm = self.queue.take()
        outdata[:, 0] = pcm[:frames] if len(pcm) >= frames else np.pad(pcm, (0, frames - len(pcm)))

    def write(self, pcm: np.ndarray) -> None:
        self.queue.put(pcm)

    def close(self) -> None:
        self._stream.stop()
        self._stream.close()
