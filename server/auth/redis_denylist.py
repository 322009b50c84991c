"""Revoked tokens shared by every node of a cluster: the members of one Redis set.

    redis-cli SADD lipsynch:denylist JTI      # revoke, on every node within about a second

`RedisDenylist` is a `denylist.Denylist`: `is_revoked` answers from a copy
in memory (no I/O at a hello), and a task of its own reads the set every
`interval` seconds (SMEMBERS; the set holds revoked, unexpired tokens only,
so it stays small), so that `refresh()` can hand the relay what is new.
While Redis is away the last copy stands.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import TYPE_CHECKING

from lipsynch.common.errors import ClusterUnavailable

if TYPE_CHECKING:  # redis-py is imported when the denylist starts
    from redis.asyncio import Redis

log = logging.getLogger("lipsynch.server.cluster")

DEFAULT_KEY = "lipsynch:denylist"


class RedisDenylist:
    """The jtis in the Redis set `key`, read every `interval` seconds."""

    def __init__(self, url: str, key: str = DEFAULT_KEY, interval: float = 1.0) -> None:
        self.url, self.key, self.interval = url, key, interval
        self._revoked: frozenset[str] = frozenset()
        self._new: set[str] = set()
        self._client: Redis | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Read the set once (`ClusterUnavailable` if Redis does not answer), then keep reading it."""
        import redis.asyncio as redis
        from redis.exceptions import RedisError

        self._client = redis.Redis.from_url(self.url, socket_connect_timeout=1.0, socket_timeout=2.0)
        try:
            await self._read()
        except (RedisError, OSError) as exc:
            await self._client.aclose()
            raise ClusterUnavailable(f"cannot read the denylist {self.key} at {self.url}: {exc}") from None
        self._new.clear()  # revoked before this relay started: refused at hello, nobody to cut off
        self._task = asyncio.create_task(self._poll())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._client is not None:
            await self._client.aclose()

    def is_revoked(self, jti: str) -> bool:
        return jti in self._revoked

    def refresh(self) -> frozenset[str]:
        new, self._new = frozenset(self._new), set()
        return new

    async def _read(self) -> None:
        if self._client is None:
            raise RuntimeError("the denylist has not started")
        members = await self._client.smembers(self.key)
        now = frozenset(m.decode("utf-8", "replace") if isinstance(m, bytes) else str(m) for m in members)
        self._new |= now - self._revoked
        self._revoked = now

    async def _poll(self) -> None:
        from redis.exceptions import RedisError

        while True:
            await asyncio.sleep(self.interval)
            try:
                await self._read()
            except (RedisError, OSError) as exc:
                log.debug("denylist %s not read: %s", self.key, exc)
