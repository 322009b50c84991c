"""`AnalysisWorker`: the asyncio adapter that keeps recognition off the event loop.

A `StreamingAnalyzer` runs in one worker thread fed by a queue of blocks;
the events it produces come back through `call_soon_threadsafe` into an
asyncio queue, in order. ::

    worker = AnalysisWorker()
    async for block in source:
        await worker.put(block)
    await worker.close()          # flushes: every FU final
    async for event in worker:    # or consume concurrently while putting
        ...
"""

from __future__ import annotations

import asyncio
import queue
import threading
from collections.abc import AsyncIterator
from typing import cast

from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.common.errors import InvalidInput
from lipsynch.common.events import FuEvent

from .streaming import Analyzer, AnalyzerConfig, make_analyzer
from .utterances import ThreadedSettler

END = object()


class EventOutbox:
    """The reading side both analysis adapters share: events by `get` or async iteration.

    A subclass provides `_start()` (which sets `_outbox`, an asyncio queue of
    events ending with `END`) and `error`, raised to the reader at the end.
    """

    _outbox: asyncio.Queue[object] | None
    _inbox: queue.Queue[object]
    _done: asyncio.Future[None] | None
    _closed: bool
    error: BaseException | None

    def _start(self) -> None:
        raise NotImplementedError

    async def put(self, block: AudioBlock) -> None:
        """Queue one block for analysis (never blocks the loop)."""
        if self._closed:
            raise InvalidInput("the analysis is closed")
        self._start()
        self._inbox.put(block)

    @property
    def pending(self) -> int:
        """Blocks queued and not yet handed to the analysis."""
        return self._inbox.qsize()

    async def _finish(self) -> None:
        """End the stream and wait until every event has been handed out."""
        if not self._closed:
            self._closed = True
            self._start()
            self._inbox.put(END)
        assert self._done is not None
        await self._done

    async def get(self) -> FuEvent | None:
        """The next event, or None once the stream has been flushed."""
        self._start()
        assert self._outbox is not None
        item = await self._outbox.get()
        if item is END:
            self._outbox.put_nowait(END)  # stay at the end for later readers
            if self.error is not None:
                raise self.error
            return None
        assert isinstance(item, FuEvent)
        return item

    def __aiter__(self) -> AsyncIterator[FuEvent]:
        return self._iterate()

    async def _iterate(self) -> AsyncIterator[FuEvent]:
        while (event := await self.get()) is not None:
            yield event


class AnalysisWorker(EventOutbox):
    """Blocks in with `put`, `FuEvent`s out by async iteration (or `get`).

    Built without an analyzer, it makes one whose utterance decoding runs in a
    second thread (`ThreadedSettler`), so a long utterance never holds up the
    next block's FUs: the way to run the analysis in real time.
    """

    def __init__(self, analyzer: Analyzer | None = None, config: AnalyzerConfig | None = None) -> None:
        self._analyzer = analyzer
        self._config = config
        self._inbox: queue.Queue[object] = queue.Queue()
        self._outbox: asyncio.Queue[object] | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self._done: asyncio.Future[None] | None = None
        self.error: BaseException | None = None

    @property
    def analyzer(self) -> Analyzer | None:
        return self._analyzer

    def _start(self) -> None:
        if self._thread is not None:
            return
        loop = asyncio.get_running_loop()
        self._outbox = asyncio.Queue()
        self._done = loop.create_future()
        outbox, done = self._outbox, self._done

        def finished(error: BaseException | None) -> None:
            self.error = error
            outbox.put_nowait(END)
            if not done.done():
                done.set_result(None)

        def run() -> None:
            error: BaseException | None = None
            try:
                analyzer = self._analyzer
                if analyzer is None:  # utterances decode in a thread of their own: no stalls
                    config = self._config or AnalyzerConfig()
                    settler = ThreadedSettler(settings=config.settings) if config.search == "words" else None
                    analyzer = make_analyzer(config, settler)
                    self._analyzer = analyzer
                while True:
                    item = self._inbox.get()
                    # the inbox holds audio blocks and, last, END (a bare object, which does not narrow)
                    events = analyzer.finish() if item is END else analyzer.feed(cast(AudioBlock, item))
                    if events:
                        loop.call_soon_threadsafe(put_all, outbox, events)
                    if item is END:
                        analyzer.close()
                        break
            except BaseException as exc:  # handed to the reader, re-raised there
                error = exc
            try:
                loop.call_soon_threadsafe(finished, error)
            except RuntimeError:  # the loop is gone
                pass

        self._thread = threading.Thread(target=run, name="lipsynch-analysis", daemon=True)
        self._thread.start()

    async def close(self) -> None:
        """Finish the stream and wait for the worker thread to flush."""
        await self._finish()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join)


def put_all(outbox: asyncio.Queue[object], events: list[FuEvent]) -> None:
    for event in events:
        outbox.put_nowait(event)
