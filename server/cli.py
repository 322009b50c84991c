"""Run the call relay: rooms of two parties over websockets.

  lipsynch server --host 0.0.0.0 --port 8765

Parties connect to ws://HOST:PORT/ws and send a hello naming a room, their
party name and an access token (`lipsynch token ROOM --party NAME` mints
one; so can any web backend's JWT library, see the README). GET /healthz
answers 200 while the server takes calls; GET /metrics serves Prometheus text. GET / is
the web participant: http://HOST:PORT/?room=R&token=T&name=N joins room R
from a browser (https:// behind a TLS proxy when HOST is not localhost; its
FUs come from `lipsynch analyst`, see the README).

The keys tokens are signed with come from, first match wins: --key-file F
(lines 'KID SECRET'; reread when it changes, so a key is rotated by adding
a line and later removing the old one); the LIPSYNCH_SECRET environment
variable; the default key file $XDG_CONFIG_HOME/lipsynch/secret
(~/.config/lipsynch/secret), created with a random key on first use.
`lipsynch token` reads the same places, so on one machine both agree
without any setup. --denylist F names a file of revoked token ids (jti),
one per line, reread when it changes: a revoked token is refused, and a
party in a call with it is disconnected (4011) within about a second.

Several relays, on one machine or many, share their rooms through Redis
with --redis redis://HOST:PORT/DB (or LIPSYNCH_REDIS): the two parties of
a call may then sit on different relays, with the same keys (tokens are
checked by the relay a party connects to). Each relay beats in Redis every
half second; the parties of a relay that stops beating for 2 s are gone,
and their peers are told. /healthz answers 503 once Redis has been
unreachable for longer than --redis-grace. A relay that cannot reach Redis
at start says so and exits 1, unless --redis-optional lets it run on its
own. With --redis-denylist the revoked token ids are the members of the
Redis set lipsynch:denylist, for every relay at once. Needs the `redis`
extra (pip install '.[redis]').

Refusals close the websocket with a code and a one-line reason: 4001 bad
token (expired, not yet valid, another room, another party, bad signature,
revoked, not a JWT, ...), 4002 unsupported protocol version, 4003 room full,
4008 no hello in time, 4009 receiver too slow, 4010 idle, 4011 token
revoked during the call, 4029 rate limit, 4400 bad message, 4503 server
full, 1009 frame too big, 1013 try again (the cluster cannot seat the party
now). SIGTERM or Ctrl-C closes every call
with a reason (code 1001) and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import os
import signal
import sys
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

from lipsynch.common.errors import ClusterUnavailable, InvalidInput, LipsynchError, ListenFailed

from .auth.keys import load_key_source
from .auth.tokens import CLOCK_SKEW
from .config import DEFAULT_PORT, ServerConfig
from .relay import RelayServer


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"port to listen on, 0 for any free one (default {DEFAULT_PORT})",
    )
    parser.add_argument(
        "--key-file",
        "--secret-file",
        dest="key_file",
        metavar="F",
        help="the key file tokens are signed with (see above)",
    )
    parser.add_argument("--denylist", metavar="F", help="a file of revoked token ids (jti), one per line")
    parser.add_argument(
        "--clock-skew",
        type=float,
        default=CLOCK_SKEW,
        metavar="S",
        help=f"leeway for a token's exp and nbf against this clock (default {CLOCK_SKEW:g} s)",
    )
    parser.add_argument(
        "--accept-room-tokens",
        action="store_true",
        help="also admit old-style room tokens (no expiry, any party), for a transition period",
    )
    parser.add_argument(
        "--hello-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="close connections that send no hello within S seconds (default 5)",
    )
    parser.add_argument(
        "--idle-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="close parties that send nothing, not even a keepalive pong, for S seconds (default 30)",
    )
    parser.add_argument("--redis", metavar="URL", default=os.environ.get("LIPSYNCH_REDIS") or None,
                        help="share rooms with other relays through this Redis, redis://HOST:PORT/DB "
                             "(default: $LIPSYNCH_REDIS; none: this relay on its own)")  # fmt: skip
    parser.add_argument("--node-id", default="", metavar="ID",
                        help="this relay's name in the cluster (default: a random one)")  # fmt: skip
    parser.add_argument("--redis-grace", type=float, default=3.0, metavar="S",
                        help="/healthz answers 503 once Redis is away for S s (default 3)")  # fmt: skip
    parser.add_argument("--redis-denylist", action="store_true",
                        help="with --redis: revoked token ids are the members of the Redis set "
                             "lipsynch:denylist, shared by every relay "
                             "(redis-cli SADD lipsynch:denylist JTI)")  # fmt: skip
    parser.add_argument("--redis-optional", action="store_true",
                        help="if Redis does not answer at start, warn and run on its own")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="log only warnings")


async def _listen(server: RelayServer, config: ServerConfig) -> None:
    try:
        await server.start()
    except OSError as exc:
        raise ListenFailed(f"cannot listen on {config.host}:{config.port}: {exc.strerror or exc}") from None


async def _main(config: ServerConfig, optional: bool = False) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    server = RelayServer(config)
    try:
        await server.start()
    except ClusterUnavailable as exc:
        if not optional:
            raise
        print(f"lipsynch relay: {exc}; running on its own (--redis-optional)", file=sys.stderr, flush=True)
        config = dataclasses.replace(config, redis_url=None)
        server = RelayServer(config)
        await _listen(server, config)
    except OSError as exc:
        await server.stop()
        raise ListenFailed(f"cannot listen on {config.host}:{config.port}: {exc.strerror or exc}") from None
    where = f", node {server.node} of the cluster at {config.redis_url}" if server.node else ""
    print(
        f"lipsynch relay on {server.url} (health: /healthz, metrics: /metrics{where})",
        file=sys.stderr, flush=True,
    )  # fmt: skip
    await stop.wait()
    await server.stop("server shutting down")
    print("lipsynch relay stopped", file=sys.stderr, flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(asctime)s %(name)s %(message)s",
        stream=sys.stderr,
    )
    logging.getLogger("lipsynch.server.websockets").setLevel(logging.WARNING)
    try:
        keys = load_key_source(args.key_file)
        config = ServerConfig(
            host=args.host,
            port=args.port,
            secret=keys.ring.signing_key().secret,
            key_file=keys.path,
            denylist_file=Path(args.denylist) if args.denylist else None,
            accept_room_tokens=args.accept_room_tokens,
            clock_skew=args.clock_skew,
            hello_timeout=args.hello_timeout,
            idle_timeout=args.idle_timeout,
            redis_url=args.redis,
            node_id=args.node_id,
            redis_grace=args.redis_grace,
            redis_denylist=args.redis_denylist,
        )
    except ValueError as exc:
        if isinstance(exc, LipsynchError):
            raise
        raise InvalidInput(str(exc)) from None
    if config.redis_url:
        _check_redis_client()
    return run_event_loop(_main(config, optional=args.redis_optional))


def _check_redis_client() -> None:
    import importlib.util

    if importlib.util.find_spec("redis") is None:
        raise InvalidInput("--redis needs redis-py: pip install '.[redis]' in the source tree")


def run_event_loop(main: Coroutine[Any, Any, int]) -> int:
    """uvloop where it is installed (a fifth less CPU per relayed message), else asyncio's loop."""
    try:
        import uvloop
    except ImportError:
        return asyncio.run(main)
    return uvloop.run(main)
