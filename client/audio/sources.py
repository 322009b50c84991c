"""Audio sources: async iterators of `AudioBlock`s stamped with media time.

`FileAudioSource` plays a recording, as fast as possible or paced in real
time against an injected clock (pacing from the absolute start time, never
by accumulating sleeps, so it does not drift). `MicrophoneSource` wraps a
sounddevice `InputStream`: its callback only copies the block and hands it
to the event loop with `call_soon_threadsafe`.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from lipsynch.common.errors import DeviceError

from .blocks import RATE, AudioBlock
from .files import read_audio_file

DEFAULT_BLOCK = 320  # 20 ms at 16 kHz


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """Wall time for pacing: `time.monotonic` and `asyncio.sleep`."""

    def now(self) -> float:
        return time.monotonic()

    async def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)


class FileAudioSource:
    """The blocks of a recording; `realtime` releases each block when its last sample is due."""

    def __init__(
        self,
        path: str | Path,
        block_samples: int = DEFAULT_BLOCK,
        realtime: bool = False,
        clock: Clock | None = None,
    ) -> None:
        self.samples = read_audio_file(path)
        self.block_samples = block_samples
        self.realtime = realtime
        self.clock: Clock = clock or MonotonicClock()
        self.rate = RATE

    @property
    def duration(self) -> float:
        return len(self.samples) / self.rate

    def __aiter__(self) -> AsyncIterator[AudioBlock]:
        return self._blocks()

    async def _blocks(self) -> AsyncIterator[AudioBlock]:
        t0 = self.clock.now()
        for i in range(0, len(self.samples), self.block_samples):
            block = AudioBlock(self.samples[i : i + self.block_samples], i, self.rate)
            if self.realtime:
                await self.clock.sleep_until(t0 + block.end)
            else:
                await asyncio.sleep(0)  # let the loop breathe between blocks
            yield block


def list_devices() -> list[dict[str, Any]]:
    """Every audio device PortAudio sees (empty when there is none or no PortAudio)."""
    try:
        import sounddevice as sd

        return [dict(d) for d in sd.query_devices()]
    except (OSError, ImportError):
        return []
    except Exception as exc:  # PortAudioError is not exported uniformly across versions
        if type(exc).__name__ == "PortAudioError":
            return []
        raise


class MicrophoneSource:
    """Blocks from an input device, 16 kHz mono int16, stamped by a sample counter."""

    def __init__(
        self,
        device: int | str | None = None,
        block_samples: int = DEFAULT_BLOCK,
        max_queued: int = 500,
        stream_factory: Callable[..., Any] | None = None,
    ) -> None:
        self.device = device
        self.block_samples = block_samples
        self.max_queued = max_queued
        self.dropped_blocks = 0
        self._factory = stream_factory
        self._queue: asyncio.Queue[np.ndarray] | None = None
        self._stream: Any = None
        self._next_sample = 0

    def _open(self) -> None:
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[np.ndarray] = asyncio.Queue()
        self._queue = queue

        def deliver(block: np.ndarray) -> None:
            if queue.qsize() >= self.max_queued:
                self.dropped_blocks += 1
            queue.put_nowait(block)

        def callback(indata: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
            loop.call_soon_threadsafe(deliver, indata[:, 0].copy())

        try:
            import sounddevice as sd

            factory = self._factory or sd.InputStream
            self._stream = factory(
                samplerate=RATE,
                channels=1,
                dtype="int16",
                blocksize=self.block_samples,
                device=self.device,
                callback=callback,
            )
            self._stream.start()
        except Exception as exc:  # PortAudioError, ValueError for a bad device, OSError without PortAudio
            raise DeviceError(
                f"no usable microphone ({str(exc).splitlines()[0] if str(exc) else exc}); "
                "run 'lipsynch devices' to list the audio devices"
            ) from None

    def __aiter__(self) -> AsyncIterator[AudioBlock]:
        return self._blocks()

    async def _blocks(self) -> AsyncIterator[AudioBlock]:
        if not any(d.get("max_input_channels", 0) > 0 for d in list_devices()) and self._factory is None:
            raise DeviceError("no audio input device; run 'lipsynch devices' to list the audio devices")
        self._open()
        assert self._queue is not None
        try:
            while True:
                samples = await self._queue.get()
                block = AudioBlock(samples, self._next_sample, RATE)
                self._next_sample += len(samples)
                yield block
        finally:
            self.close()

    def close(self) -> None:
        if self._stream is not None:
            try:
                self._stream.stop()
                self._stream.close()
            finally:
                self._stream = None
