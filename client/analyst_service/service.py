"""`lipsynch analyst`: the asyncio side of the analysis service.

`AnalystSession` is one connection: it loads its analysis (`AnalysisWorker`,
in a process of its own) first, then joins the room as an analyst, so the
relay pairs it with a party (`PeerJoined`) only once it can analyse; then it
decodes that party's Opus, feeds the streaming analysis and sends the
resulting FU batches and expressions through the relay, which delivers them
to the party's peer. The FU stream, revision filter, blinks and brow raises
are the Python sender's (`SenderCore`), so a browser party's face moves as a
Python party's does. A session ends when its party leaves or the connection
drops.

`AnalystService` keeps `max_parties` sessions in the room (the relay seats
at most two analysts a room, one per party: a third connection would be
refused), each loaded before it joins, so both parties of a room that want
an analyst get one ready as soon as they join, whichever joins first; a
session that ends is replaced, which also reconnects after a relay restart.
Loading first matters: the models take one to several seconds to load on
a busy machine, and a session paired before it was ready missed the start
of its party's speech (or, with its next session not yet started, left the
room's second party without an analyst for that long).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable

from lipsynch.client.call.link import ROOM_FULL, Backoff, CallLink, LinkClosed
from lipsynch.client.call.sender import Analysis, SenderCore
from lipsynch.common import wire
from lipsynch.common.errors import CallError, ConnectFailed, Refused
from lipsynch.common.events import FuEvent

from .core import PacketsToBlocks

log = logging.getLogger("lipsynch.analyst")

#: As the Python participant: at most one FU batch per 50 ms.
FU_BATCH_GAP = 0.05
CAPABILITIES = ("analyst", "fu", "expr")


class AnalystSession:
    """One analyst connection, serving at most one party."""

    def __init__(
        self,
        server: str,
        room: str,
        token: str,
        *,
        analysis: Callable[[], Analysis],
        on_paired: Callable[[AnalystSession], None] | None = None,
        name: str = "analyst",
        on_connected: Callable[[], None] | None = None,
    ) -> None:
        hello = wire.Hello(room, token, name, capabilities=CAPABILITIES)
        self.link = CallLink(server, hello, reconnect=False)
        self.analysis_factory = analysis
        self.on_paired = on_paired
        self.on_connected = on_connected
        self.served: str | None = None
        self.sender = SenderCore()
        self.fus_sent = 0
        self.blocks: PacketsToBlocks | None = None
        self._worker: Analysis | None = None
        self._pending: list[FuEvent] = []
        self._wake = asyncio.Event()

    async def run(self) -> None:
        """Until the served party leaves or the link closes; `Refused`/`ConnectFailed` if it never opens."""
        from lipsynch.client.media.opus import OpusDecoder

        decoder = OpusDecoder()
        self.blocks = PacketsToBlocks(decoder.decode)
        fu_task: asyncio.Task[None] | None = None
        try:
            self._worker = await self._load()  # ready before it is paired
            await self.link.connect()
            if self.on_connected is not None:
                self.on_connected()
            while True:
                try:
                    msg = await self.link.recv()
                except (LinkClosed, CallError):
                    return
                if isinstance(msg, wire.PeerJoined):
                    if self.served is None:
                        self.served = msg.party
                        log.info("analysing %r (%s)", msg.party, msg.party_id)
                        fu_task = asyncio.create_task(self._fu_loop())
                        if self.on_paired is not None:
                            self.on_paired(self)
                    self.sender.restart_stream()  # a new peer knows nothing of earlier FUs
                elif isinstance(msg, wire.PeerLeft):
                    if self.served is not None:
                        log.info("%r left: %s", self.served, msg.reason)
                        return
                elif isinstance(msg, wire.Audio) and self.served is not None:
                    await self._audio(msg)
        finally:
            if self._worker is not None:
                task = asyncio.current_task()
                if task is not None and task.cancelling() and hasattr(self._worker, "terminate"):
                    self._worker.terminate()  # stopping: the backlog is not worth waiting for
                else:
                    with contextlib.suppress(Exception):
                        await self._worker.close()
            if fu_task is not None:
                fu_task.cancel()
                await asyncio.gather(fu_task, return_exceptions=True)
            await self.link.close("analyst done")

    async def _load(self) -> Analysis:
        """The analysis, loaded in a thread; if the session is cancelled meanwhile, ended once loaded."""
        load = asyncio.ensure_future(asyncio.to_thread(self.analysis_factory))
        try:
            return await asyncio.shield(load)
        except asyncio.CancelledError:

            def end(done: asyncio.Future[Analysis]) -> None:
                if done.cancelled() or done.exception() is not None:
                    return
                worker = done.result()
                if hasattr(worker, "terminate"):
                    worker.terminate()

            load.add_done_callback(end)
            raise

    async def _audio(self, msg: wire.Audio) -> None:
        assert self.blocks is not None and self._worker is not None
        for block in self.blocks.add(msg.seq, msg.payload):
            # What SenderCore.audio does besides encoding: the media time and the brows' audio.
            self.sender.media_time = block.end
            if self.sender.brows is not None:
                self.sender.brows.add_audio(block.samples, block.start_sample)
            await self._worker.put(block)
        for out in self.sender.due_expressions():
            await self.link.send(out)

    async def _fu_loop(self) -> None:
        worker = self._worker
        assert worker is not None

        async def read() -> None:
            try:
                async for event in worker:
                    self._pending.append(event)
                    self._wake.set()
            finally:
                self._wake.set()

        reader = asyncio.create_task(read())
        loop = asyncio.get_running_loop()
        last = -1.0
        try:
            while not (reader.done() and not self._pending):
                await self._wake.wait()
                self._wake.clear()
                await asyncio.sleep(max(0.0, last + FU_BATCH_GAP - loop.time()))
                last = loop.time()
                batch, self._pending = self._pending, []
                for out in self.sender.fus(batch):
                    self.fus_sent += isinstance(out, wire.FuBatch)
                    await self.link.send(out)
        finally:
            reader.cancel()
            await asyncio.gather(reader, return_exceptions=True)


class AnalystService:
    """Keeps `max_parties` analyst sessions in the room, each ready before it joins."""

    def __init__(
        self,
        server: str,
        room: str,
        token: str,
        *,
        analysis: Callable[[], Analysis],
        max_parties: int = 2,
        on_state: Callable[[str], None] | None = None,
    ) -> None:
        self.server, self.room, self.token = server, room, token
        self.analysis = analysis
        self.max_parties = max_parties
        self.on_state = on_state or (lambda s: None)
        self.sessions: set[asyncio.Task[None]] = set()
        self._changed = asyncio.Event()
        self.served_total = 0
        self.connected = False  # a session got in once: the relay, room and token are right

    async def _session(self) -> None:
        def mark(session: AnalystSession) -> None:
            self.served_total += 1
            self.on_state(f"serving {session.served!r}")

        session = AnalystSession(
            self.server,
            self.room,
            self.token,
            analysis=self.analysis,
            on_paired=mark,
            on_connected=self._connected,
        )
        try:
            await session.run()
        finally:
            self._changed.set()

    def _connected(self) -> None:
        if not self.connected:
            self.connected = True
            self.on_state(f"waiting in room {self.room} for a party that wants an analyst")

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Serve until `stop` is set; a refused hello (bad token) raises `Refused`."""
        stop = stop or asyncio.Event()
        delays = Backoff(maximum=3.0).delays()
        try:
            while not stop.is_set():
                self._changed.clear()  # before the scan: a session ending from here on wakes the wait
                for task in [t for t in self.sessions if t.done()]:
                    self.sessions.discard(task)
                    exc = task.exception()
                    seats_taken = isinstance(exc, Refused) and exc.close_code == ROOM_FULL
                    if seats_taken and self.connected:
                        # the room's analyst seats are taken (an old connection not yet gone, or
                        # another service): not this service's fault, so wait and try again
                        log.warning("analyst: %s; trying again", exc)
                        await asyncio.sleep(next(delays))
                    elif isinstance(exc, Refused):
                        raise exc
                    elif isinstance(exc, ConnectFailed | OSError) and not self.connected:
                        raise ConnectFailed(str(exc)) from None  # never got in: say so and stop
                    elif isinstance(exc, ConnectFailed | OSError):
                        log.warning("analyst: %s; trying again", exc)
                        await asyncio.sleep(next(delays))
                    elif exc is not None:
                        raise exc
                while len(self.sessions) < self.max_parties and not stop.is_set():
                    self.sessions.add(asyncio.create_task(self._session()))
                waiter = asyncio.create_task(self._changed.wait())
                stopper = asyncio.create_task(stop.wait())
                await asyncio.wait([waiter, stopper], return_when=asyncio.FIRST_COMPLETED)
                waiter.cancel()
                stopper.cancel()
        finally:
            for task in list(self.sessions):
                task.cancel()
            await asyncio.gather(*self.sessions, return_exceptions=True)
