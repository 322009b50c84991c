"""A raw RESP connection to Redis for cross-node frames: publish without waiting, pushes in callbacks.

redis-py carries the membership and heartbeat commands; the frames take
this path instead (see `resp`): a PUBLISH is written at once and its reply
counted when it comes (one TCP connection keeps the publishes in order, so
any number may be in flight), and a subscriber's pushed messages are parsed
and handed on in `data_received`, with no task switch per message.
"""

from __future__ import annotations

import asyncio
import logging
import ssl
import time
from collections import deque
from collections.abc import Callable

from redis.asyncio.connection import SSLConnection, UnixDomainSocketConnection, parse_url

from lipsynch.common.errors import MalformedMessage

from .resp import Reply, RespError, RespReader, command

log = logging.getLogger("lipsynch.server.cluster")

#: What a reply is to its command's sender: the reply and the monotonic time its command was written.
OnReply = Callable[[Reply, float], None]
#: Pushed messages (subscriber connections): the channel and the message's bytes.
OnPush = Callable[[bytes, bytes], None]


class RespConnection(asyncio.Protocol):
    """One connection: `send` commands, replies to `on_reply` in order, pushes to `on_push`."""

    def __init__(self, on_reply: OnReply, on_push: OnPush | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.on_reply = on_reply
        self.on_push = on_push
        self.clock = clock
        self.reader = RespReader()
        self.transport: asyncio.Transport | None = None
        #: When each command still waiting for its reply was written.
        self.pending: deque[float] = deque()
        self.lost = asyncio.get_running_loop().create_future()
        self.paused = False

    # ---------------------------------------------------------------- asyncio.Protocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]  # (uvloop's are not asyncio.Transport)

    def data_received(self, data: bytes) -> None:
        reader, on_push = self.reader, self.on_push
        reader.feed(data)
        try:
            for reply in reader.replies():
                if on_push is not None and type(reply) is list and len(reply) == 3 and reply[0] == b"message":
                    on_push(reply[1], reply[2])
                elif self.pending:
                    self.on_reply(reply, self.pending.popleft())
                else:
                    log.warning("Redis sent a reply nothing asked for: %.80r", reply)
        except MalformedMessage as exc:
            log.warning("Redis sent bytes that are not RESP (%s); closing the link", exc)
            self.close()

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None
        if not self.lost.done():
            self.lost.set_result(exc)

    def pause_writing(self) -> None:
        self.paused = True

    def resume_writing(self) -> None:
        self.paused = False

    # ---------------------------------------------------------------- use

    @property
    def connected(self) -> bool:
        return self.transport is not None and not self.transport.is_closing()

    def send(self, *args: bytes | str | int) -> None:
        """Write one command now (a reply comes later, to `on_reply`)."""
        self.send_raw(command(*args), 1)

    def send_raw(self, data: bytes, commands: int) -> None:
        """Write `commands` already-encoded commands in one write."""
        if self.transport is None:
            return
        self.transport.write(data)
        now = self.clock()
        self.pending.extend([now] * commands)

    def buffered(self) -> int:
        """Bytes written but not yet taken by the socket."""
        return self.transport.get_write_buffer_size() if self.transport is not None else 0

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


async def connect(url: str, on_reply: OnReply, on_push: OnPush | None = None, *,
                  timeout: float = 1.0) -> RespConnection:  # fmt: skip
    """Open a connection to the Redis at `url` (redis://, rediss://, unix://) and log in if it says so.

    Raises OSError or TimeoutError when Redis cannot be reached, `RespError` when it refuses the login.
    """
    options = parse_url(url)
    loop = asyncio.get_running_loop()
    factory: list[RespConnection] = []

    def make() -> RespConnection:
        conn = RespConnection(on_reply, on_push)
        factory.append(conn)
        return conn

    async with asyncio.timeout(timeout):
        cls = options.get("connection_class")
        if cls is UnixDomainSocketConnection:
            await loop.create_unix_connection(make, options["path"])
        else:
            tls = ssl.create_default_context() if cls is SSLConnection else None
            await loop.create_connection(make, options.get("host", "localhost"), options.get("port", 6379),
                                         ssl=tls)  # fmt: skip
        conn = factory[0]
        try:
            await _login(conn, options.get("username"), options.get("password"))
        except BaseException:
            conn.close()
            raise
    return conn


async def _login(conn: RespConnection, user: str | None, password: str | None) -> None:
    if password is None:
        return
    answered: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()

    def answer(reply: Reply, _: float) -> None:
        if not answered.done():
            answered.set_result(reply)

    on_reply, conn.on_reply = conn.on_reply, answer
    conn.send(*(("AUTH", user, password) if user else ("AUTH", password)))
    reply = await answered
    conn.on_reply = on_reply
    if isinstance(reply, RespError):
        raise reply
