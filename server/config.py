"""The relay's tunables in one typed, validated dataclass (tests shrink the timeouts)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from lipsynch.common.errors import InvalidInput
from lipsynch.common.wire import MAX_MESSAGE_BYTES

from .auth.keys import MIN_KEY_BYTES, generate_secret
from .auth.tokens import CLOCK_SKEW

DEFAULT_PORT = 8765
WS_PATH = "/ws"
_NODE_ID = re.compile(r"[A-Za-z0-9._-]{1,64}")


@dataclass(frozen=True)
class ServerConfig:
    """Where the relay listens and how much each connection may cost it.

    Rates are per connection; the send queue bounds what the relay holds for
    a receiver that reads too slowly (audio is dropped first, see `SendQueue`).
    """

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    #: The key access tokens are signed with, when there is no key file. Default: a fresh random one
    #: (use `RelayServer.token_for`).
    secret: bytes = field(default_factory=generate_secret, repr=False)
    #: A key file (`auth/keys.py`): `RelayServer` reads it instead of `secret`, and rereads it when it
    #: changes (rotation).
    key_file: Path | None = None
    #: A file of revoked jtis (`auth/denylist.py`), which `RelayServer` rereads when it changes.
    denylist_file: Path | None = None
    #: Admit old-style room tokens (an HMAC of the room name) for a transition period.
    accept_room_tokens: bool = False
    #: Leeway in seconds for a token's exp, nbf and iat against this server's clock.
    clock_skew: float = CLOCK_SKEW
    #: How often the key file and the denylist are checked for changes (seconds).
    reload_interval: float = 1.0
    max_message_bytes: int = MAX_MESSAGE_BYTES
    #: Frames before the hello may be this large, so that an oversized token is refused as a bad
    #: token (4001) rather than as a frame too big; after the hello `max_message_bytes` holds.
    max_hello_bytes: int = 128 * 1024
    hello_timeout: float = 5.0
    #: Close a party from which nothing arrives, not even a keepalive pong, for this long.
    idle_timeout: float = 30.0
    #: websockets keepalive: ping every interval, close when no pong within the timeout. A party that
    #: stops answering (its host gone, no FIN reaching the relay) is closed, and its peer told, within
    #: interval + timeout + close_timeout = 4.5 s; a link stalled for 3 s (segments lost and sent
    #: again, a party starved of CPU) is not, with 1 s to spare. Pings: 4 small frames a second.
    ping_interval: float | None = 0.25
    ping_timeout: float | None = 4.0
    #: How long a closing handshake is waited for before the connection is dropped.
    close_timeout: float = 0.25
    send_queue_messages: int = 256
    send_queue_bytes: int = 256 * 1024
    rate_messages: float = 250.0
    rate_burst_messages: float = 500.0
    rate_bytes: float = 256 * 1024.0
    rate_burst_bytes: float = 512 * 1024.0
    max_connections: int = 4096
    max_rooms: int = 2048
    #: Share rooms with other relays through this Redis (redis://HOST:PORT/DB); None: on its own.
    redis_url: str | None = None
    #: This relay's id in the cluster (default: a random one per process).
    node_id: str = ""
    #: Beat every `heartbeat` s; a node whose key is `node_ttl` s old is gone, its parties with it.
    heartbeat: float = 0.5
    node_ttl: float = 2.0
    #: /healthz turns 503 once Redis has been unreachable for longer than this.
    redis_grace: float = 3.0
    #: With `redis_url`: revoked jtis are the members of the Redis set ``lipsynch:denylist``.
    redis_denylist: bool = False

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise InvalidInput(f"port must be 0..65535, got {self.port}")
        if len(self.secret) < MIN_KEY_BYTES:
            raise InvalidInput(f"the server secret must be at least {MIN_KEY_BYTES} bytes")
        if not (math.isfinite(self.clock_skew) and 0 <= self.clock_skew <= 600):
            raise InvalidInput(f"clock_skew must be 0..600 seconds, got {self.clock_skew}")
        for name in (
            "hello_timeout",
            "idle_timeout",
            "close_timeout",
            "rate_messages",
            "rate_bytes",
            "rate_burst_messages",
            "rate_burst_bytes",
            "reload_interval",
            "heartbeat",
            "node_ttl",
            "redis_grace",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInput(f"{name} must be a positive number, got {value}")
        for name in (
            "send_queue_messages",
            "send_queue_bytes",
            "max_connections",
            "max_rooms",
            "max_message_bytes",
            "max_hello_bytes",
        ):
            if getattr(self, name) < 1:
                raise InvalidInput(f"{name} must be at least 1")

        if self.node_ttl < 2 * self.heartbeat:
            raise InvalidInput("node_ttl must be at least two heartbeats")
        if self.node_id and not _NODE_ID.fullmatch(self.node_id):
            raise InvalidInput(f"node id {self.node_id!r} must be 1-64 letters, digits, '.', '_' or '-'")

    @property
    def sweep_interval(self) -> float:
        """How often hello and idle deadlines are checked: a quarter of the shortest one."""
        return min(1.0, self.hello_timeout / 4, self.idle_timeout / 4)
