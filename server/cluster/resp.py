"""The few words of RESP2, Redis's wire protocol, that a node's hot path speaks; no I/O.

A cross-node frame takes one PUBLISH from the sender's node and one pushed
``message`` at the receiver's. Through a general client each costs a
coroutine step, a timeout and a retry wrapper per command (measured:
about 0.4 ms of CPU per publish and delivery pair with redis-py); written
and parsed here, the publish is one `transport.write` and the delivery is
handled in the socket's own callback, like a websocket frame.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from lipsynch.common.errors import MalformedMessage

#: The largest bulk string or array a reply may declare (Redis's own bulk limit is 512 MB).
_MAX_LENGTH = 512 * 1024 * 1024


class RespError(Exception):
    """An error reply (``-ERR ...``): a value in the reply stream, not raised by the reader."""


#: A reply: bulk or simple string (bytes), integer, error, nil (None) or array (list of replies).
Reply = bytes | int | None | list[Any] | RespError


def command(*args: bytes | str | int) -> bytes:
    """One command as a RESP array of bulk strings."""
    out = [b"*%d\r\n" % len(args)]
    for arg in args:
        data = arg if isinstance(arg, bytes) else str(arg).encode("utf-8")
        out.append(b"$%d\r\n" % len(data))
        out.append(data)
        out.append(b"\r\n")
    return b"".join(out)


class RespReader:
    """Bytes in (`feed`), whole replies out (`replies`); a partial reply waits for more bytes."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._pos = 0

    def feed(self, data: bytes) -> None:
        self._buf += data

    def replies(self) -> Iterator[Reply]:
        """Every complete reply buffered so far; raises `MalformedMessage` on bytes that are not RESP."""
        while True:
            start = self._pos
            try:
                reply = self._read()
            except _Incomplete:
                self._pos = start
                break
            yield reply
        if self._pos:
            del self._buf[: self._pos]
            self._pos = 0

    def _line(self) -> bytes:
        end = self._buf.find(b"\r\n", self._pos)
        if end < 0:
            raise _Incomplete
        line = bytes(self._buf[self._pos : end])
        self._pos = end + 2
        return line

    def _length(self, text: bytes) -> int:
        try:
            n = int(text)
        except ValueError:
            raise MalformedMessage(f"RESP length {text[:20]!r} is not a number") from None
        if n > _MAX_LENGTH:
            raise MalformedMessage(f"RESP length {n} is too large")
        return n

    def _read(self) -> Reply:
        line = self._line()
        if not line:
            raise MalformedMessage("empty RESP line")
        kind, rest = line[:1], line[1:]
        if kind == b"$":
            n = self._length(rest)
            if n < 0:
                return None
            end = self._pos + n
            if len(self._buf) < end + 2:
                raise _Incomplete
            data = bytes(self._buf[self._pos : end])
            self._pos = end + 2
            return data
        if kind == b"*":
            n = self._length(rest)
            return None if n < 0 else [self._read() for _ in range(n)]
        if kind == b":":
            return self._length(rest)
        if kind == b"+":
            return rest
        if kind == b"-":
            return RespError(rest.decode("utf-8", "replace"))
        raise MalformedMessage(f"RESP reply starts with {kind!r}")


class _Incomplete(Exception):
    """The buffer ends inside a reply."""
