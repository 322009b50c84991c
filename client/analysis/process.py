"""`AnalysisProcess`: the analysis in a process of its own, behind `AnalysisWorker`'s interface.

Why a process: PocketSphinx holds the GIL for long stretches while it
searches. In a thread of the calling process it delayed the event loop
that sends audio by up to 750 ms (measured with the analysis of 25 s of
speech beside a 5 ms timer), and every such stall reached the receiver as
a gap and a burst that its jitter buffer then had to absorb. In a child
process it shares nothing with the audio and the face but a pipe.

The child (started with ``spawn``: the parent has threads and a GL context)
loads the models, says it is ready, then reads blocks from the pipe and
writes back the events each one produced. Blocks are written by a thread
of the parent, so `put` never blocks the event loop; a reader thread hands
events to the loop. The first guesses run at the call's own priority, the
settling pass (whole utterances, seconds behind the voice whatever it
does) ten steps lower. ::

    analysis = AnalysisProcess()
    analysis.wait_ready()              # off the event loop: models load (about 1 s)
    await analysis.put(block) ...
    async for event in analysis: ...
    await analysis.close()
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import queue
import signal
import threading
from multiprocessing.connection import Connection

import numpy as np

from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.common.errors import AnalysisError

from .restarts import RestartingAnalysis
from .streaming import LIVE_CALL, AnalyzerConfig
from .worker import END, EventOutbox, put_all

#: How much lower the child's CPU priority is than its parent's (nice steps): none. On a machine
#: too busy for everything, first guesses that fall behind the voice cost lip sync.
NICE_STEPS = 0
#: The settling pass (whole utterances, seconds behind the voice) runs this much lower still.
SETTLE_NICE_STEPS = 10


def _child(conn: Connection, config: AnalyzerConfig, nice: int) -> None:
    """The child process: load, report ready, then block in, events out, until the end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass
    try:
        from .streaming import make_analyzer
        from .utterances import ThreadedSettler

        settler = (
            ThreadedSettler(settings=config.settings, nice=SETTLE_NICE_STEPS)
            if config.search == "words"
            else None
        )
        analyzer = make_analyzer(config, settler)
        conn.send(("ready", None))
        while True:
            item = conn.recv()
            if item is None:
                conn.send(("events", analyzer.finish()))
                analyzer.close()
                conn.send(("end", None))
                return
            start, data, rate = item
            events = analyzer.feed(AudioBlock(np.frombuffer(data, dtype=np.int16).copy(), start, rate))
            if events:
                conn.send(("events", events))
    except (EOFError, BrokenPipeError):  # the parent went away: nothing to report to
        return
    except BaseException as exc:  # reported to the parent, raised there
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except (OSError, ValueError):
            pass


class AnalysisProcess(EventOutbox):
    """Blocks in with `put`, `FuEvent`s out by async iteration (or `get`); the work in a child process."""

    def __init__(self, config: AnalyzerConfig | None = None, *, nice: int = NICE_STEPS) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child_conn = ctx.Pipe()
        self._process = ctx.Process(
            target=_child,
            args=(child_conn, config or AnalyzerConfig(), nice),
            name="lipsynch-analysis",
            daemon=True,
        )
        self._process.start()
        child_conn.close()
        self._ready = False
        self._inbox: queue.Queue[object] = queue.Queue()
        self._outbox: asyncio.Queue[object] | None = None
        self._done: asyncio.Future[None] | None = None
        self._threads: list[threading.Thread] = []
        self._closed = False
        self.error: BaseException | None = None

    @property
    def pid(self) -> int | None:
        """The child's process id."""
        return self._process.pid

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Block until the child has loaded its models (call it off the event loop)."""
        if self._ready:
            return
        if not self._conn.poll(timeout):
            self.terminate()
            raise AnalysisError(f"the analysis process did not start within {timeout:.0f} s")
        try:
            kind, detail = self._conn.recv()
        except EOFError:
            code = self._process.exitcode
            raise AnalysisError(f"the analysis process exited at start (code {code})") from None
        if kind != "ready":
            self.terminate()
            raise AnalysisError(f"the analysis process failed to start: {detail}")
        self._ready = True

    def _start(self) -> None:
        if self._threads:
            return
        self.wait_ready()
        loop = asyncio.get_running_loop()
        outbox: asyncio.Queue[object] = asyncio.Queue()
        done: asyncio.Future[None] = loop.create_future()
        self._outbox, self._done = outbox, done

        def finished(error: BaseException | None) -> None:
            self.error = error
            outbox.put_nowait(END)
            if not done.done():
                done.set_result(None)

        def write() -> None:
            try:
                while True:
                    item = self._inbox.get()
                    if item is END:
                        self._conn.send(None)
                        return
                    assert isinstance(item, AudioBlock)
                    self._conn.send((item.start_sample, item.samples.tobytes(), item.rate))
            except (OSError, ValueError):  # the child is gone; the reader reports it
                return

        def read() -> None:
            error: BaseException | None = None
            try:
                while True:
                    kind, detail = self._conn.recv()
                    if kind == "events":
                        loop.call_soon_threadsafe(put_all, outbox, detail)
                    elif kind == "error":
                        error = AnalysisError(f"the analysis failed: {detail}")
                        break
                    elif kind == "end":
                        break
            except (EOFError, OSError):
                error = AnalysisError(f"the analysis process died (exit code {self._process.exitcode})")
            except RuntimeError:  # the loop closed while events were still coming: the call is over
                return
            try:
                loop.call_soon_threadsafe(finished, error)
            except RuntimeError:  # the loop is gone
                pass

        for target, name in ((write, "lipsynch-analysis-in"), (read, "lipsynch-analysis-out")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    async def close(self) -> None:
        """Finish the stream: wait until the child has flushed every FU, then let it exit."""
        await self._finish()
        await asyncio.to_thread(self._join)

    def _join(self) -> None:
        for thread in self._threads:
            thread.join()
        self._process.join(5.0)
        if self._process.is_alive():
            self.terminate()
        self._conn.close()

    def terminate(self) -> None:
        """Stop the child now (the call is being torn down)."""
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2.0)


def _loaded(config: AnalyzerConfig) -> AnalysisProcess:
    analysis = AnalysisProcess(config)
    analysis.wait_ready()
    return analysis


def start_analysis(config: AnalyzerConfig = LIVE_CALL) -> RestartingAnalysis:
    """The analysis a call sends from, its models loaded (call it off the event loop).

    Loading PocketSphinx's models takes a few hundred ms; done lazily on the
    first block it would hold up the first packets and send them in a burst.
    A call runs `LIVE_CALL` (first guesses only: see there why). Its process
    is started again if it dies (`restarts.RestartingAnalysis`).
    """
    return RestartingAnalysis(_loaded(config), lambda: _loaded(config))
