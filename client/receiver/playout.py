"""One received stream kept in step: jitter buffer, Opus decoder, audio clock and scheduler.

`ReceiverPlayout` is what a call's receiving side (or the simulation) drives:
it is handed arrivals (`on_audio`, `on_fu`, `on_expression`, `on_head`) and
asked for the pose to show now (`pose()`): the muscles from the scheduler and,
once the peer has sent one, its head pose (`head_track`) under
`common.head_pose.HEAD_KEYS`, for the same media time. It owns the one rule that ties the audio to
the face: the audio buffer's delay never goes below what the scheduler's
look-ahead needs (``scheduler.playout_delay - frame``: the scheduler counts
from capture, the buffer from the arrival of a complete frame), nor below
the `min_delay` the buffer was built with, and the face is posed for the
media time the audio clock reports. The buffer's measure of the network's
jitter goes to the scheduler, whose delay cap allows for it.

It is pure and synchronous like its parts: the wall clock is injected (a
`ManualClock` in a simulation, `time.monotonic` in a real-time run). Call
`advance()` (or any method, which advances first) before delivering an
arrival, so frames due before it are pulled first.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Protocol

import numpy as np
import numpy.typing as npt

from lipsynch.client.media.clock import PlayedFrame, VirtualAudioClock
from lipsynch.client.media.jitter import AudioPacket, JitterBuffer
from lipsynch.client.media.opus import FRAME_DURATION, OpusDecoder
from lipsynch.common.events import ExpressionEvent, FuEvent
from lipsynch.common.head_pose import HEAD_KEYS, Sample

from .head_track import HeadPoseTrack
from .scheduler import LookAheadScheduler

AudioSink = Callable[[PlayedFrame, npt.NDArray[np.int16]], None]


class AudioDecoder(Protocol):
    """What turns a packet's payload into samples at `rate` (`OpusDecoder`; None: conceal a lost one)."""

    rate: int

    def decode(self, packet: bytes | None) -> npt.NDArray[np.int16]: ...


class ReceiverPlayout:
    """The receiving half of a call, driven by arrivals and a wall clock."""

    def __init__(
        self,
        now: Callable[[], float],
        *,
        scheduler: LookAheadScheduler | None = None,
        jitter_buffer: JitterBuffer | None = None,
        decoder: AudioDecoder | None = None,
        frame_duration: float = FRAME_DURATION,
        on_audio: AudioSink | None = None,
        start: float | None = None,
    ) -> None:
        self.frame_duration = frame_duration
        self.scheduler = scheduler if scheduler is not None else LookAheadScheduler()
        self.jitter_buffer = jitter_buffer if jitter_buffer is not None else JitterBuffer(frame_duration)
        self.audio_floor = self.jitter_buffer.min_delay
        self.decoder: AudioDecoder = decoder if decoder is not None else OpusDecoder()
        self.on_audio = on_audio
        self.head = HeadPoseTrack()
        self.clock = VirtualAudioClock(
            self.jitter_buffer, now, frame_duration=frame_duration, start=start, on_frame=self._played
        )
        self._sync_delay()

    def _sync_delay(self) -> None:
        self.scheduler.network_jitter = self.jitter_buffer.jitter
        look_ahead = self.scheduler.playout_delay - self.frame_duration
        self.jitter_buffer.min_delay = max(self.audio_floor, look_ahead)

    def _played(self, item: PlayedFrame) -> None:
        if item.frame is None:
            samples = np.zeros(int(round(self.frame_duration * self.decoder.rate)), dtype=np.int16)
        else:
            samples = self.decoder.decode(item.frame.payload)
        if self.on_audio is not None:
            self.on_audio(item, samples)

    # -- arrivals ----------------------------------------------------------------

    def on_audio_packet(self, packet: AudioPacket, arrival: float) -> None:
        self.clock.advance(arrival)
        self.jitter_buffer.add(packet, arrival)
        if packet.seq % 25 == 0:  # the network's jitter moves slowly: twice a second is enough
            self._sync_delay()

    def on_fu(self, event: FuEvent, arrival: float) -> None:
        self.clock.advance(arrival)
        self.scheduler.add_fu(event, arrival)
        self._sync_delay()

    def on_expression(self, event: ExpressionEvent, arrival: float) -> None:
        self.clock.advance(arrival)
        self.scheduler.add_expression(event, arrival)

    def on_head(self, samples: Iterable[Sample], arrival: float) -> None:
        self.clock.advance(arrival)
        self.head.add(samples)

    # -- output ------------------------------------------------------------------

    def advance(self, until: float | None = None) -> list[PlayedFrame]:
        """Play every frame due by `until` (default: now)."""
        return self.clock.advance(until)

    def media_time(self) -> float:
        return self.clock.media_time()

    def pose(self) -> dict[str, float]:
        """The pose for the media time reaching the speaker now."""
        return self.pose_at(self.clock.media_time())

    def pose_at(self, media_time: float) -> dict[str, float]:
        """The muscles for `media_time`, and the head once the peer has sent one."""
        pose = self.scheduler.pose(media_time)
        if self.head.active:
            pose.update(zip(HEAD_KEYS, self.head.at(media_time), strict=True))
        return pose

    @property
    def playout_delay(self) -> float:
        return self.scheduler.playout_delay
