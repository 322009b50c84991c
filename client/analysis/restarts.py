"""`RestartingAnalysis`: an analysis process that dies is started again, and the sound never waits.

Why: the analysis is a process of its own (`process.py`), and a process can
die mid-call (killed, out of memory, a crash in a native library). Before,
its FUs stopped while the audio went on, and the call failed at its end on
the analysis's error. Now the call goes on: blocks that arrive while a new
process loads its models are not analysed (the face rests over them), and
the new process's FUs join the stream where it starts.

`AnalysisRestarts` is the pure part. A new process counts media time and
FUs from zero, so it is fed blocks re-based to the first block it gets
(it need not analyse the silence before it), and its events are moved back
into the stream: times by that block's media time, sequence numbers past
every FU the stream has had. Restarts are bounded (`MAX_RESTARTS` a call):
an analysis that keeps dying is given up, with a log line, and the call
goes on without FUs.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable
from dataclasses import replace
from typing import Protocol

from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.common.errors import AnalysisError
from lipsynch.common.events import FuEvent

log = logging.getLogger("lipsynch.call")

#: How many times a call's analysis is started again before the call goes on without it.
MAX_RESTARTS = 3


class Restartable(Protocol):
    """One analysis process as `RestartingAnalysis` drives it (`AnalysisProcess`)."""

    async def put(self, block: AudioBlock) -> None: ...
    async def close(self) -> None: ...
    def terminate(self) -> None: ...
    def __aiter__(self) -> AsyncIterator[FuEvent]: ...


class AnalysisRestarts:
    """Where a (re)started analysis's blocks and events sit in the call's stream; whether to restart."""

    def __init__(self, max_restarts: int = MAX_RESTARTS) -> None:
        self.max_restarts = max_restarts
        self.restarts = 0
        self._base: int | None = 0  # the first sample the current analysis got (None: not yet)
        self._seq_base = 0
        self._next_seq = 0  # one past every sequence number handed out
        self.blocks_skipped = 0

    def died(self) -> bool:
        """The analysis died: True if another is to be started (the blocks until then are skipped)."""
        if self.restarts >= self.max_restarts:
            return False
        self.restarts += 1
        self._base = None
        self._seq_base = self._next_seq
        return True

    def block(self, block: AudioBlock) -> AudioBlock:
        """`block` as the current analysis counts samples (from its first block)."""
        if self._base is None:
            self._base = block.start_sample
        if not self._base:
            return block
        return AudioBlock(block.samples, block.start_sample - self._base, block.rate)

    def skipped(self) -> None:
        self.blocks_skipped += 1

    def event(self, event: FuEvent, rate: int) -> FuEvent:
        """An event of the current analysis, in the call's media time and numbering."""
        self._next_seq = max(self._next_seq, self._seq_base + event.seq + 1)
        shift = (self._base or 0) / rate
        if not shift and not self._seq_base:
            return event
        return replace(
            event,
            start=round(event.start + shift, 6),
            end=None if event.end is None else round(event.end + shift, 6),
            seq=event.seq + self._seq_base,
            emitted_at=None if event.emitted_at is None else round(event.emitted_at + shift, 6),
        )


class RestartingAnalysis:
    """The `Analysis` a call sends from (`sender.Analysis`), started again when its process dies.

    `start()` builds and loads a process (blocking: off the event loop); the
    first is given. Blocks `put` while a new one loads are skipped, never
    waited for.
    """

    def __init__(
        self,
        first: Restartable,
        start: Callable[[], Restartable],
        *,
        max_restarts: int = MAX_RESTARTS,
        rate: int = 16000,
    ) -> None:
        self._current: Restartable | None = first
        self._start = start
        self.rate = rate
        self.restarts = AnalysisRestarts(max_restarts)
        self._closed = False
        self._loading: asyncio.Task[Restartable] | None = None
        self._ready = asyncio.Event()
        self._ready.set()

    @property
    def analysis(self) -> Restartable | None:
        """The process analysing now (None while one loads, or once given up)."""
        return self._current

    async def put(self, block: AudioBlock) -> None:
        current = self._current
        if current is None or not self._ready.is_set():
            self.restarts.skipped()
            return
        await current.put(self.restarts.block(block))

    async def close(self) -> None:
        """End the stream: once a process being loaded is in, flush and close it."""
        self._closed = True
        await self._ready.wait()
        if self._current is not None:
            await self._current.close()

    def terminate(self) -> None:
        """Stop the analysis now, for good (the call is being torn down)."""
        self._closed = True
        if self._current is not None:
            self._current.terminate()

    def __aiter__(self) -> AsyncIterator[FuEvent]:
        return self._events()

    async def _events(self) -> AsyncIterator[FuEvent]:
        while self._current is not None:
            current = self._current
            try:
                async for event in current:
                    yield self.restarts.event(event, self.rate)
                return  # flushed: the stream ended
            except AnalysisError as exc:
                if self._closed and self._ready.is_set():
                    log.warning("%s as the call ended; its last FUs are lost", exc)
                    return
                await self._restart(current, exc)

    async def _restart(self, dead: Restartable, why: AnalysisError) -> None:
        self._ready.clear()
        self._current = None
        try:
            await dead.close()  # its threads and pipe (the process is gone)
        except AnalysisError:
            pass
        if not self.restarts.died():
            log.warning("%s; the call goes on without FUs (%d restarts)", why, self.restarts.restarts)
            self._ready.set()
            return
        n, most = self.restarts.restarts, self.restarts.max_restarts
        log.warning("%s; starting it again (restart %d of %d)", why, n, most)
        try:
            self._current = await asyncio.to_thread(self._start)
        except AnalysisError as exc:
            log.warning("the analysis could not be started again (%s); the call goes on without FUs", exc)
            self._current = None
        else:
            log.warning("the analysis is back (restart %d of %d)", n, most)
        self._ready.set()
