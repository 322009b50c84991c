"""The asyncio playout of a received stream: audio out, the face posed on the audio clock.

`PlayoutLoop` drives a `lipsynch.client.receiver.core.ReceiverCore` (the
synchronous receiving core: messages in, the pose for any media time out)
in real time. The audio output is the core's `VirtualAudioClock`, paced in
real time from an absolute start (no accumulated sleeps). The display shows
frames at slots ``t0 + k / fps`` from the first audio heard; each frame is
posed for the media time that will be heard at its slot (the audio clock
now, plus the time to the slot) and rendered in the GL thread ahead of its
slot by the render time measured so far. The AV sync error recorded is the
posed media time minus the media time heard when the frame was shown (its
slot, or later if it was not ready): docs/design.md section 5.2.
A frame that misses its slot is shown late, and slots it overran are
filled by repeating it, so a recording's frames stay on their time stamps.

A machine too slow to draw every frame degrades the picture, never the
sound: each frame is aimed at the first slot it can still make, at most
half a slot late (`lipsynch.client.receiver.pacing.DisplayPace`), so the
display draws as many frames as the machine allows; below 80 % of the rate
it says so with the measured frame time and lateness (`on_warning`), and
again once it keeps up. The audio clock is paced on its own, so the audio
delay does not grow with the drawing's.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Protocol, runtime_checkable

import numpy as np

from lipsynch.client.media.clock import PlayedFrame
from lipsynch.client.receiver.core import ReceiverCore
from lipsynch.client.receiver.pacing import DisplayPace
from lipsynch.client.receiver.render_scale import RenderScale
from lipsynch.common.muscles import Pose

log = logging.getLogger("lipsynch.call")


class AudioOut(Protocol):
    """A sound card behind the audio clock (`audio_out.DeviceAudioOut`)."""

    latency: float

    def write(self, pcm: np.ndarray) -> None: ...
    def close(self) -> None: ...


@runtime_checkable
class ScalableSink(Protocol):
    """A sink that can draw the face smaller to keep up (`set_render_scale` runs in the GL thread)."""

    def set_render_scale(self, scale: float) -> None: ...


class FrameSink(Protocol):
    """Where the heard audio and the shown face go: an MP4 recording, a window.

    `render` runs in the GL thread; `show` in the writer thread, in slot order.
    """

    def prepare(self) -> None: ...
    def audio(self, samples: np.ndarray) -> None: ...
    def render(self, pose: Pose) -> object: ...
    def show(self, frame: object) -> None: ...
    def close(self) -> None: ...


class PlayoutLoop:
    """Paces the audio output and the display of one received stream in real time."""

    def __init__(
        self,
        core: ReceiverCore,
        sink: FrameSink | None,
        *,
        fps: float = 30.0,
        now: Callable[[], float] = time.monotonic,
        audio_out: AudioOut | None = None,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.core = core
        self.sink = sink
        self.audio_out = audio_out
        # With a sound card the frame the clock pulls is heard its output latency later.
        self.audio_delay = audio_out.latency if audio_out is not None else 0.0
        core.latency.device_latency = self.audio_delay
        self.fps = fps
        self.now = now
        self.clock = core.clock
        core.on_heard = self._on_heard
        self.t0: float | None = None  # pacing time of the first audio heard
        self._started = asyncio.Event()
        self._gl = ThreadPoolExecutor(1, thread_name_prefix="lipsynch-gl")
        self._writer = ThreadPoolExecutor(1, thread_name_prefix="lipsynch-writer")
        self._prepared = False
        self._last_image: object | None = None
        self._frames_out = 0
        self.samples_heard = 0
        self._first_drawn: float | None = None  # pacing time the first and the last fresh frame were ready
        self._last_drawn: float | None = None
        self.on_warning = on_warning or (lambda text: log.warning("%s", text))
        self.pace = DisplayPace(fps)  # which slot to draw next, and whether drawing keeps up
        #: how large the face is drawn, so that drawing keeps up (only for sinks that can draw smaller)
        self.render_scale = RenderScale(fps)
        self._scalable = sink if isinstance(sink, ScalableSink) else None

    @property
    def slowdowns(self) -> int:
        """Times the display was found too slow to draw (nearly) every slot."""
        return self.pace.slowdowns

    @property
    def display_fps(self) -> float:
        """Frames drawn with a fresh pose per second of display (repeated frames not counted)."""
        shown = self.core.stats.frames_shown
        if self._first_drawn is None or self._last_drawn is None or shown < 2:
            return 0.0
        return (shown - 1) / max(self._last_drawn - self._first_drawn, 1e-9)

    def _on_heard(self, item: PlayedFrame, pcm: np.ndarray) -> None:
        if self.t0 is None:
            self.t0 = item.at
            self._started.set()
        self.samples_heard += len(pcm)
        if self.audio_out is not None:
            self.audio_out.write(pcm)
        if self.sink is not None:
            self._writer.submit(self.sink.audio, pcm)

    async def _audio_loop(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            delay = self.clock.next_frame_at - self.now()
            if delay > 0:
                await asyncio.sleep(delay)
            self.clock.advance()

    async def _display_loop(self, stop: asyncio.Event) -> None:
        assert self.sink is not None
        sink = self.sink
        loop = asyncio.get_running_loop()
        await self._started.wait()
        assert self.t0 is not None
        k = 0
        while not stop.is_set():
            slot = self.t0 + k / self.fps
            wait = self.pace.start_at(slot) - self.now()
            if wait > 0:
                await asyncio.sleep(wait)
            now = self.now()
            self.clock.advance(now)
            heard_at = slot - self.audio_delay  # when the clock pulled what the slot will sound
            if heard_at <= now:  # a slot already heard: pose it for what was heard then
                media = self.clock.history.media_time(heard_at)
            else:
                media = self.clock.media_time() + (heard_at - now)
            pose = self.core.pose_for(media)
            began = self.now()
            image = await loop.run_in_executor(self._gl, sink.render, pose)
            ready = self.now()
            if self._first_drawn is None:
                self._first_drawn = ready
            self._last_drawn = ready
            self.core.latency.render.append(ready - began)
            # A recording shows each frame at its slot (its time stamp); a window when it is drawn.
            shown = slot if getattr(sink, "shows_at_slot", False) else max(ready, slot)
            self.clock.advance(max(ready, slot))
            self.core.latency.add_av_sync(media, self.clock.history.media_time(shown - self.audio_delay))
            self.core.latency.display_lateness.append(max(0.0, ready - slot))
            self.core.stats.frames_shown += 1
            late = ready > slot + 1e-3
            self.core.stats.frames_late += late
            nxt = self.pace.drawn(k, began, ready, self.t0)
            for _ in range(nxt - k):  # the slots this frame stands for
                self._writer.submit(sink.show, image)
            self.core.stats.frames_repeated += nxt - k - 1
            for text in self.pace.warnings():
                self.on_warning(text)
            if self._scalable is not None:
                scale = self.render_scale.drawn(ready - began)
                if scale is not None:
                    await loop.run_in_executor(self._gl, self._scalable.set_render_scale, scale)
                for text in self.render_scale.warnings():
                    self.on_warning(text)
            self._last_image = image
            k = nxt
            self._frames_out = k

    async def prepare(self) -> None:
        """The GL context and a first draw, in the GL thread, before the call starts."""
        if self.sink is not None and not self._prepared:
            await asyncio.get_running_loop().run_in_executor(self._gl, self.sink.prepare)
        self._prepared = True

    async def run(self, stop: asyncio.Event) -> None:
        """Play until `stop` is set; then flush the writer and close the sink."""
        await self.prepare()
        tasks = [asyncio.create_task(self._audio_loop(stop))]
        if self.sink is not None:
            tasks.append(asyncio.create_task(self._display_loop(stop)))
        stopper = asyncio.create_task(stop.wait())
        try:
            done, _ = await asyncio.wait([*tasks, stopper], return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                if task is not stopper:
                    task.result()  # raise what failed
        finally:
            for task in [*tasks, stopper]:
                task.cancel()
            await asyncio.gather(*tasks, stopper, return_exceptions=True)
            loop = asyncio.get_running_loop()
            if self.sink is not None and self._last_image is not None:
                # The picture lasts as long as the sound: hold the last frame to the end of the audio.
                heard_frames = int(self.samples_heard / 16000 * self.fps + 0.999)
                for _ in range(heard_frames - self._frames_out):
                    self._writer.submit(self.sink.show, self._last_image)
            if self.sink is not None:
                await loop.run_in_executor(self._writer, lambda: None)  # drain queued writes
                await loop.run_in_executor(self._gl, self.sink.close)
            self._gl.shutdown(wait=True)
            self._writer.shutdown(wait=True)
            if self.audio_out is not None:
                self.audio_out.close()
