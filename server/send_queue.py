"""The bounded queue of frames waiting to be written to one receiver.

A slow receiver must never hold up its sender, the relay or other calls, so
the relay never waits on a receiver: it puts frames here and a writer drains
them at the receiver's pace. When the queue is full, audio goes first (the
oldest queued packet: stale audio is worth least to a jitter buffer), then
probes; FU, expression and control frames are never dropped. If the queue
is full of those, the receiver cannot keep up even without audio, and
`put` reports an overflow: the relay closes that receiver.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass

from lipsynch.common.wire import Audio, Ping, Pong


class Priority(enum.IntEnum):
    """What is dropped first when the queue is full (lowest first)."""

    AUDIO = 0
    PROBE = 1
    EVENT = 2


PRIORITY_BY_TYPE: dict[str, Priority] = {
    Audio.TYPE: Priority.AUDIO,
    Ping.TYPE: Priority.PROBE,
    Pong.TYPE: Priority.PROBE,
}


def priority_of(kind: str) -> Priority:
    return PRIORITY_BY_TYPE.get(kind, Priority.EVENT)


@dataclass(slots=True)
class QueuedFrame:
    kind: str
    data: bytes
    #: Monotonic time the relay received the frame; None for frames the server itself wrote.
    received: float | None


@dataclass
class PutResult:
    #: Frames dropped to make room (or the new frame itself), oldest first.
    dropped: list[QueuedFrame]
    #: The queue is full of frames that may not be dropped: close the receiver.
    overflow: bool = False


#: What `put` returns when the frame was queued and nothing dropped (shared: do not modify).
QUEUED = PutResult(dropped=[])


class SendQueue:
    """FIFO of frames with a message and a byte bound; drops by `Priority` when full."""

    def __init__(self, max_messages: int, max_bytes: int) -> None:
        self.max_messages = max_messages
        self.max_bytes = max_bytes
        self._frames: deque[QueuedFrame] = deque()
        self.bytes = 0

    def __len__(self) -> int:
        return len(self._frames)

    def _full(self, extra: int) -> bool:
        return len(self._frames) + 1 > self.max_messages or self.bytes + extra > self.max_bytes

    def _evict(self, below: Priority) -> QueuedFrame | None:
        """Remove the oldest frame of the lowest priority under `below`, if any."""
        for level in Priority:
            if level >= below:
                return None
            for frame in self._frames:
                if priority_of(frame.kind) is level:
                    self._frames.remove(frame)
                    self.bytes -= len(frame.data)
                    return frame
        return None

    def put(self, frame: QueuedFrame) -> PutResult:
        size = len(frame.data)
        if len(self._frames) < self.max_messages and self.bytes + size <= self.max_bytes:
            self._frames.append(frame)
            self.bytes += size
            return QUEUED
        result = PutResult(dropped=[])
        if size > self.max_bytes:
            result.dropped.append(frame)
            return result
        level = priority_of(frame.kind)
        while self._full(size):
            # Audio and probes may displace each other's oldest; events displace either.
            victim = self._evict(Priority.EVENT if level is Priority.EVENT else Priority(level + 1))
            if victim is None:
                if level is Priority.EVENT:
                    result.overflow = True
                else:
                    result.dropped.append(frame)
                return result
            result.dropped.append(victim)
        self._frames.append(frame)
        self.bytes += size
        return result

    def pop(self) -> QueuedFrame | None:
        if not self._frames:
            return None
        frame = self._frames.popleft()
        self.bytes -= len(frame.data)
        return frame

    def clear(self) -> None:
        self._frames.clear()
        self.bytes = 0
