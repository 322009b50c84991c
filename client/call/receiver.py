"""The receiving half of a participant: messages in, audio out, the face posed on the audio clock.

`ReceiverCore` is synchronous: it takes each parsed message with its
arrival time and hands it to the stream's `ReceiverPlayout` (jitter buffer
for audio, look-ahead scheduler for FU and expression events, the audio
clock between them), answers probes, and stamps every stage for the
latency log. `ReceiverCore.pose_for(media_time)` is what the face shows.

`Playout` is the asyncio side. The audio output is a `VirtualAudioClock`
paced in real time from an absolute start (no accumulated sleeps). The
display shows frames at slots ``t0 + k / fps`` from the first audio heard;
each frame is posed for the media time that will be heard at its slot (the
audio clock now, plus the time to the slot) and rendered in the GL thread
ahead of its slot by the render time measured so far. The AV sync error
recorded is the posed media time minus the media time heard when the frame
was shown (its slot, or later if it was not ready): DESIGN.md section 5.
A frame that misses its slot is shown late, and slots it overran are
filled by repeating it, so a recording's frames stay on their time stamps.

A machine too slow to draw every frame degrades the picture, never the
sound: each frame is aimed at the first slot it can still make, at most
half a slot late (`receiver.pacing.DisplayPace`), so the display draws as
many frames as the machine allows; below 80 % of the rate it says so with
the measured frame time and lateness (`on_warning`), and again once it keeps
up. The audio clock is paced on its own, so the audio delay does not grow
with the drawing's.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lipsynch.client.media.clock import PlayedFrame, VirtualAudioClock
from lipsynch.client.media.jitter import AudioPacket, JitterBuffer
from lipsynch.client.receiver.pacing import DisplayPace
from lipsynch.client.receiver.playout import ReceiverPlayout
from lipsynch.client.receiver.render_scale import RenderScale
from lipsynch.client.receiver.scheduler import LookAheadScheduler
from lipsynch.common import wire
from lipsynch.common.errors import ProtocolError
from lipsynch.common.events import FuEvent
from lipsynch.common.fu_stream import FuStreamDecoder
from lipsynch.common.muscles import Pose

from .latency import LatencyLog

log = logging.getLogger("lipsynch.call")

FRAME = 0.02  # seconds of audio per packet
#: The most audio the receiver buffers against jitter (s): beyond it a late packet is concealed,
#: so a machine or network too slow to keep up costs glitches, never a delay that keeps growing.
MAX_AUDIO_DELAY = 0.30


@dataclass
class ReceiverStats:
    audio: int = 0
    fus: int = 0
    expressions: int = 0
    probes: int = 0
    peer_left: str | None = None
    peer_joined: int = 0
    frames_shown: int = 0
    frames_late: int = 0
    frames_repeated: int = 0
    fu_batches_refused: int = 0


class ReceiverCore:
    """The peer's stream (`ReceiverPlayout`: jitter buffer, decoder, clock, scheduler) fed by messages.

    Arrival and playout instants are on the pacing clock `now`; latency
    stamps on the wall clock the sender and the relay share, `wall_offset`
    seconds ahead of it.
    """

    def __init__(
        self,
        latency: LatencyLog,
        *,
        fps: float = 30.0,
        now: Callable[[], float] = time.monotonic,
        wall_offset: float | None = None,
    ) -> None:
        self.latency = latency
        self._wall_offset = time.time() - time.monotonic() if wall_offset is None else wall_offset
        self.playout = ReceiverPlayout(
            now,
            scheduler=LookAheadScheduler(fps),
            jitter_buffer=JitterBuffer(FRAME, min_delay=0.10, max_delay=MAX_AUDIO_DELAY),
            on_audio=self._heard,
        )
        self.on_heard: Callable[[PlayedFrame, np.ndarray], None] | None = None
        self.stats = ReceiverStats()
        self._fu_seen: set[int] = set()
        self.fu_latest: dict[int, FuEvent] = {}  # newest revision of every FU received
        self.fu_stream = FuStreamDecoder()
        self.stalls: list[float] = []  # media times at which the output stalled
        self.first_media: float | None = None
        self.last_media: float | None = None
        self._fu_waiting: list[tuple[float, float]] = []  # (start, arrival) until heard

    @property
    def jitter(self) -> JitterBuffer:
        return self.playout.jitter_buffer

    @property
    def scheduler(self) -> LookAheadScheduler:
        return self.playout.scheduler

    @property
    def clock(self) -> VirtualAudioClock:
        return self.playout.clock

    def wall(self, pacing_time: float) -> float:
        return pacing_time + self._wall_offset

    def on_message(self, msg: wire.Message, arrival: float) -> list[wire.Message]:
        """Take one message that arrived at `arrival` (pacing clock); return the replies to send."""
        if isinstance(msg, wire.Audio):
            self.stats.audio += 1
            self.playout.on_audio_packet(AudioPacket(msg.seq, msg.media_time, msg.payload), arrival)
            if self.first_media is None:
                self.first_media = msg.media_time
            self.last_media = max(self.last_media or 0.0, msg.media_time + FRAME)
            self.latency.stamp(msg.seq, "receive", self.wall(arrival))
        elif isinstance(msg, wire.FuBatch):
            try:
                events = self.fu_stream.decode(msg.records)
            except ProtocolError as exc:  # out of step with the sender: wait for its next SYNC
                log.warning("FU batch refused (%s); waiting for the sender to resynchronise", exc)
                self.stats.fu_batches_refused += 1
                self.fu_stream = FuStreamDecoder()
                events = []
            for event in events:
                self._fu(event, arrival)
        elif isinstance(msg, wire.Fu):
            self._fu(msg.to_event(), arrival)
        elif isinstance(msg, wire.Expr):
            self.stats.expressions += 1
            self.playout.on_expression(msg.to_event(), arrival)
        elif isinstance(msg, wire.Ping):
            self.stats.probes += 1
            self._probe(msg.stamps)
            return [wire.Pong(msg.id, dict(msg.stamps) | {"peer_rx": self.wall(arrival)})]
        elif isinstance(msg, wire.PeerLeft):
            self.stats.peer_left = msg.reason
        elif isinstance(msg, wire.PeerJoined):
            self.stats.peer_joined += 1
            self.stats.peer_left = None
        return []

    def _fu(self, event: FuEvent, arrival: float) -> None:
        self.stats.fus += 1
        self.playout.on_fu(event, arrival)
        self.fu_latest[event.seq] = event
        if event.seq not in self._fu_seen:
            self._fu_seen.add(event.seq)
            emit = None if event.emitted_at is None else event.emitted_at - event.start
            self.latency.add_fu(emit, None)
            self._fu_waiting.append((event.start, arrival))

    def restart_stream(self) -> None:
        """This side reconnected: FU batches may have been lost, wait for the sender's SYNC."""
        self.fu_stream = FuStreamDecoder()

    def _probe(self, stamps: dict[str, float]) -> None:
        seq = int(stamps.get("seq", -1))
        if seq < 0:
            return
        for stage in ("capture", "send"):
            if stage in stamps:
                self.latency.stamp(seq, stage, stamps[stage])
        if wire.SERVER_RX_PING in stamps:
            self.latency.stamp(seq, "server", stamps[wire.SERVER_RX_PING])

    def _heard(self, item: PlayedFrame, pcm: np.ndarray) -> None:
        frame = item.frame
        if frame is None:
            return  # playout has not started: silence, not part of the call
        if frame.kind == "audio":
            self.latency.stamp(frame.seq, "playout", self.wall(item.at))
        elif frame.kind == "stall":
            self.stalls.append(frame.media_time)
        waiting = []
        for start, arrival in self._fu_waiting:
            if start <= frame.media_time + FRAME:
                heard_at = item.at + max(0.0, start - frame.media_time)
                self.latency.add_fu(None, heard_at - arrival)
            else:
                waiting.append((start, arrival))
        self._fu_waiting = waiting
        if self.on_heard is not None:
            self.on_heard(item, pcm)

    def underruns_mid_stream(self) -> int:
        """Stalls before the last audio received: the stream ending is not an underrun."""
        end = (self.last_media or 0.0) - FRAME
        return sum(1 for m in self.stalls if m < end)

    @property
    def drained(self) -> bool:
        """Nothing left to play: the buffer is empty."""
        return self.jitter.depth == 0

    def pose_for(self, media_time: float) -> Pose:
        return self.scheduler.pose(media_time)


class AudioOut(Protocol):
    """A sound card behind the audio clock (`audio_out.DeviceAudioOut`)."""

    latency: float

    def write(self, pcm: np.ndarray) -> None: ...
    def close(self) -> None: ...


class FrameSink(Protocol):
    """Where the heard audio and the shown face go: an MP4 recording, a window.

    `render` runs in the GL thread; `show` in the writer thread, in slot order.
    """

    def prepare(self) -> None: ...
    def audio(self, samples: np.ndarray) -> None: ...
    def render(self, pose: Pose) -> object: ...
    def show(self, frame: object) -> None: ...
    def close(self) -> None: ...


class Playout:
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
        self._scalable = sink is not None and hasattr(sink, "set_render_scale")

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
            if self._scalable:
                scale = self.render_scale.drawn(ready - began)
                if scale is not None:
                    await loop.run_in_executor(self._gl, sink.set_render_scale, scale)  # type: ignore[attr-defined]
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
