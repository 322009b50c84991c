"""The participant's connection to the relay: hello, reconnect with backoff, send, receive.

`Backoff` is the pure policy (delays grow from `initial` to `maximum`, with
jitter so that both parties of a dropped call do not retry in lock step).
`CallLink` is the asyncio adapter around one websocket at a time: it
introduces the party with `Hello`, turns the server's refusals into
`Refused` and an unreachable server into `ConnectFailed`, and when an
established connection drops it reconnects and says hello again, so the
call goes on. Given several relay URLs (relays sharing rooms through
Redis), each failed attempt moves on to the next one, and the backoff
delay comes after a whole round of them: a call whose relay dies goes on
through another. While it is reconnecting, audio and FU batches are dropped
(audio would be too late to play; FU batches are delta-coded against what
the peer last got, and the sender resynchronises after a reconnect), and
other messages (expressions) wait in a bounded queue.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from lipsynch.common import wire
from lipsynch.common.errors import CallError, ConnectFailed, ProtocolError, Refused

log = logging.getLogger("lipsynch.call")

#: Close codes after which trying again cannot help: bad token, unsupported version, room
#: full, token revoked, wrong path, a message that breaks the contract, server full; protocol violations.
#: Timeouts, a slow receiver, rate limiting and shutdown are worth a reconnect.
PERMANENT_CLOSE_CODES = frozenset({4001, 4002, 4003, 4004, 4011, 4400, 4503, 1002, 1003, 1007, 1008, 1009})


ROOM_FULL = 4003
#: The link's own keepalive: a ping every 2 s, the relay given up after 5 s without a pong. A relay
#: gone without a FIN (its host lost, a NAT that forgot us) is noticed and reconnected within 5-7 s,
#: where websockets' default of 10 + 10 s froze the face for up to 20; a 3 s stall passes with 2 s
#: to spare (the relay's own keepalive waits 4 s). Two small frames every 2 s: about 50 bit/s.
PING_INTERVAL = 2.0
PING_TIMEOUT = 5.0
#: How often the keepalive looks at its pong; a look this much later than due counts as one tick.
KEEPALIVE_TICK = 0.25


def _refused(reason: str, code: int) -> Refused:
    """`Refused`, carrying the close code (a reconnect retries a room that is full of our old seat)."""
    return Refused(reason, close_code=code)


#: Messages not worth keeping for after a reconnect.
_NOT_QUEUED = frozenset({"audio", "fus", "ping", "pong"})


@dataclass
class Backoff:
    """Reconnect delays: initial, initial * factor, ... capped at maximum, each +-jitter."""

    initial: float = 0.2
    factor: float = 2.0
    maximum: float = 3.0
    jitter: float = 0.2
    seed: int | None = None

    def delays(self) -> Iterator[float]:
        rng = random.Random(self.seed)
        delay = self.initial
        while True:
            yield delay * (1 + self.jitter * (2 * rng.random() - 1))
            delay = min(delay * self.factor, self.maximum)


@dataclass
class PongWait:
    """How long a ping has waited for its pong, counting only the time this process ran.

    A process stopped or starved of CPU wakes late, and the pong already in its socket is read after
    the timer that would give up on it: websockets' own keepalive then left a relay that had answered
    (a party stopped for 2 s after a 3 s stall, at load 9). Each look counts at most `cap` seconds, so
    a relay gone silent is still left within the timeout while this process runs on time.
    """

    cap: float = 2 * KEEPALIVE_TICK
    waited: float = 0.0

    def advance(self, elapsed: float) -> float:
        """Count a look `elapsed` seconds after the one before; the time waited so far."""
        self.waited += min(max(elapsed, 0.0), self.cap)
        return self.waited


class LinkClosed(CallError):
    """The link was closed on purpose by this side."""


class CallLink:
    """One party's websocket to the relay, kept up for the length of a call."""

    def __init__(
        self,
        url: str | Sequence[str],
        hello: wire.Hello,
        *,
        reconnect: bool = True,
        give_up_after: float = 30.0,
        first_connect_timeout: float = 5.0,
        backoff: Backoff | None = None,
        pending_limit: int = 512,
        on_state: Callable[[str], None] | None = None,
        ping_interval: float = PING_INTERVAL,
        ping_timeout: float = PING_TIMEOUT,
    ) -> None:
        self.ping_interval = ping_interval
        self.ping_timeout = ping_timeout
        self.urls = [url] if isinstance(url, str) else list(url)
        if not self.urls:
            raise ValueError("CallLink needs at least one relay URL")
        self._url_index = 0
        self.hello = hello
        self.reconnect = reconnect
        self.give_up_after = give_up_after
        self.first_connect_timeout = first_connect_timeout
        self.backoff = backoff or Backoff()
        self._ws: ClientConnection | None = None
        self._pending: deque[bytes] = deque(maxlen=pending_limit)
        self._closing = False
        self._connected = asyncio.Event()
        self._reconnect_task: asyncio.Task[None] | None = None
        self._keepalive_task: asyncio.Task[None] | None = None
        self._fatal: CallError | None = None
        self.on_state = on_state or (lambda state: None)
        self.welcome: wire.Welcome | None = None
        self.reconnects = 0
        self.audio_dropped = 0
        self.bytes_sent: dict[str, int] = {}
        self.messages_sent: dict[str, int] = {}
        self.bytes_received: dict[str, int] = {}
        self.messages_received: dict[str, int] = {}

    # -- connecting ------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The relay tried last (the one connected to, while connected)."""
        return self.urls[self._url_index]

    def _next_url(self) -> bool:
        """Move on to the next relay; True when that starts a new round (time for a backoff delay)."""
        self._url_index = (self._url_index + 1) % len(self.urls)
        return self._url_index == 0

    async def _open(self, timeout: float) -> ClientConnection:
        """One attempt: open the socket, say hello, wait for the welcome."""
        try:
            ws = await connect(
                self.url,
                open_timeout=timeout,
                max_size=wire.MAX_MESSAGE_BYTES,
                ping_interval=None,  # the link's own keepalive (`_keepalive`), started once welcomed
                close_timeout=1,
            )
        except InvalidURI as exc:
            raise ConnectFailed(f"{self.url} is not a websocket URL: {exc}") from None
        except InvalidHandshake as exc:
            raise ConnectFailed(f"{self.url} did not accept a websocket: {exc}") from None
        try:
            await ws.send(wire.encode(self.hello))
            data = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(data, str):
                raise ConnectFailed(f"{self.url} answered the hello with text, not a lipsynch message")
            msg = wire.parse(data)
        except ConnectionClosed as exc:
            await ws.close()
            raise self._closed_error(exc) from None
        except (ProtocolError, TimeoutError) as exc:
            await ws.close()
            raise ConnectFailed(f"{self.url} did not welcome us: {exc or 'no answer in time'}") from None
        if isinstance(msg, wire.Error):
            await ws.close()
            if msg.code not in PERMANENT_CLOSE_CODES:  # e.g. 1013: this relay cannot seat us now
                raise ConnectFailed(f"{self.url} cannot take the call now: {msg.reason} ({msg.code})")
            raise _refused(f"server refused the call: {msg.reason} ({msg.code})", msg.code)
        if not isinstance(msg, wire.Welcome):
            await ws.close()
            raise ConnectFailed(f"{self.url} answered the hello with {msg.TYPE!r}, not a welcome")
        self.welcome = msg
        if self._keepalive_task is not None:
            self._keepalive_task.cancel()
        self._keepalive_task = asyncio.get_running_loop().create_task(self._keepalive(ws))
        return ws

    async def _keepalive(self, ws: ClientConnection) -> None:
        """Ping every `ping_interval`; a pong not back after `ping_timeout` of this process's running
        time (`PongWait`) ends the connection, and the link reconnects."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(self.ping_interval)
            try:
                pong = asyncio.ensure_future(await ws.ping())  # a future already: typed as one
            except ConnectionClosed:
                return
            wait, last = PongWait(), loop.time()
            while not pong.done():
                await asyncio.wait([pong], timeout=KEEPALIVE_TICK)
                now = loop.time()
                if not pong.done() and wait.advance(now - last) >= self.ping_timeout:
                    log.warning("no answer from %s for %.0f s; closing the connection", self.url, wait.waited)
                    ws.transport.abort()  # recv() sees the connection lost, and reconnects
                    return
                last = now
            if pong.cancelled() or pong.exception() is not None:
                return  # the connection closed

    def _closed_error(self, exc: ConnectionClosed) -> CallError:
        frame = exc.rcvd
        if frame is None:
            return ConnectFailed(f"{self.url} closed the connection before welcoming us")
        if frame.code in PERMANENT_CLOSE_CODES:
            return _refused(
                f"server refused the call: {frame.reason or 'no reason given'} ({frame.code})", frame.code
            )
        return ConnectFailed(f"{self.url} closed the connection: {frame.reason or frame.code}")

    async def connect(self) -> wire.Welcome:
        """The first connection; a few quick retries, then `ConnectFailed` or `Refused`."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.first_connect_timeout
        delays = self.backoff.delays()
        while True:
            try:
                self._ws = await self._open(max(0.5, deadline - loop.time()))
                break
            except Refused:
                raise
            except (OSError, ConnectFailed, TimeoutError) as exc:
                reason = exc if isinstance(exc, ConnectFailed) else f"cannot reach {self.url}: {exc}"
                if len(self.urls) > 1:
                    log.warning("%s; trying the next relay", reason)
                if not self._next_url():
                    if loop.time() >= deadline:
                        raise ConnectFailed(str(reason)) from None
                    continue
                delay = next(delays)
                if loop.time() + delay >= deadline:
                    raise ConnectFailed(str(reason)) from None
                await asyncio.sleep(delay)
        self._connected.set()
        self.on_state("connected")
        assert self.welcome is not None
        return self.welcome

    async def _reconnect(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.give_up_after
        self.on_state("reconnecting")
        delays = self.backoff.delays()
        told_full = False
        while True:
            if self._closing:
                return
            try:
                self._ws = await self._open(2.0)
            except Refused as exc:
                if exc.close_code != ROOM_FULL or loop.time() >= deadline:
                    log.warning("reconnect refused: %s", exc)
                    self._fatal = exc
                    break
                # Our old seat may still be held, until the relay (or the cluster) sees we are gone.
                if not told_full:
                    log.info(
                        "%s: the room is full, our old seat may still be held; trying again for up to %.0f s",
                        self.url,
                        deadline - loop.time(),
                    )
                    told_full = True
                await asyncio.sleep(next(delays))
                continue
            except (OSError, ConnectFailed, TimeoutError) as exc:
                if len(self.urls) > 1:
                    log.warning("reconnect to %s failed (%s); trying the next relay", self.url, exc)
                delay = next(delays) if self._next_url() else 0.0
                if loop.time() + delay >= deadline:
                    where = self.url if len(self.urls) == 1 else f"any of {len(self.urls)} relays"
                    self._fatal = ConnectFailed(
                        f"lost the connection to {where} and could not get it back "
                        f"within {self.give_up_after:.0f} s"
                    )
                    break
                await asyncio.sleep(delay)
                continue
            self.reconnects += 1
            while self._pending:
                with contextlib.suppress(ConnectionClosed):
                    await self._ws.send(self._pending.popleft())
            self._connected.set()
            self.on_state("connected")
            return
        self._connected.set()  # wake waiters so they see the fatal error

    def _lost(self) -> None:
        if self._closing or not self.reconnect:
            return
        if self._reconnect_task is None or self._reconnect_task.done():
            self._connected.clear()
            self._ws = None
            self._reconnect_task = asyncio.get_running_loop().create_task(self._reconnect())

    # -- traffic -----------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._ws is not None and self._connected.is_set()

    async def send(self, msg: wire.Message) -> None:
        """Send now; while reconnecting drop audio and probes, queue FU/expression messages."""
        if self._fatal is not None:
            raise self._fatal
        data = wire.encode(msg)
        kind = msg.TYPE
        if not self.connected:
            if kind in _NOT_QUEUED:
                self.audio_dropped += kind == "audio"
            else:
                self._pending.append(data)
            return
        assert self._ws is not None
        try:
            await self._ws.send(data)
        except ConnectionClosed:
            if kind not in _NOT_QUEUED:
                self._pending.append(data)
            self._lost()
            return
        self.bytes_sent[kind] = self.bytes_sent.get(kind, 0) + len(data)
        self.messages_sent[kind] = self.messages_sent.get(kind, 0) + 1

    async def recv(self) -> wire.Message:
        """The next message from the server or the peer, across reconnects."""
        while True:
            if self._fatal is not None:
                raise self._fatal
            if self._closing:
                raise LinkClosed("the link is closed")
            if not self.connected:
                await self._connected.wait()
                continue
            assert self._ws is not None
            try:
                data = await self._ws.recv()
            except ConnectionClosed as exc:
                if self._closing:
                    raise LinkClosed("the link is closed") from None
                if not self.reconnect:
                    raise self._closed_error(exc) from None
                if exc.rcvd is not None and exc.rcvd.code in PERMANENT_CLOSE_CODES:
                    raise self._closed_error(exc) from None
                log.warning("connection lost (%s); reconnecting", exc.rcvd.reason if exc.rcvd else exc)
                self._lost()
                continue
            if isinstance(data, str):
                log.warning("ignored a text frame from the server")
                continue
            try:
                msg = wire.parse(data)
            except ProtocolError as exc:
                log.warning("ignored a bad message from the server: %s", exc)
                continue
            self.bytes_received[msg.TYPE] = self.bytes_received.get(msg.TYPE, 0) + len(data)
            self.messages_received[msg.TYPE] = self.messages_received.get(msg.TYPE, 0) + 1
            return msg

    async def close(self, reason: str = "bye") -> None:
        self._closing = True
        self._connected.set()
        if self._reconnect_task is not None:
            self._reconnect_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reconnect_task
        if self._keepalive_task is not None:
            self._keepalive_task.cancel()
        ws, self._ws = self._ws, None
        if ws is not None:
            with contextlib.suppress(Exception):
                await ws.send(wire.encode(wire.Bye(reason)))
                await ws.close(1000, reason[:100])
