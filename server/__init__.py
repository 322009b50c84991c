"""The call relay: rooms of two parties, tokens, validation, backpressure, metrics.

Needs only msgpack and websockets (and numpy through common/): no GL, audio
or recognition packages. `RelayCore` is the logic without sockets;
`RelayServer` runs it on websockets.

    from lipsynch.server import RelayServer, ServerConfig
    async with RelayServer(ServerConfig(port=0)) as server:
        server.url, server.token_for("room1")
"""

from .config import ServerConfig
from .relay import RelayServer, serve
from .tokens import load_secret, mint_token, verify_token

__all__ = ["RelayServer", "ServerConfig", "load_secret", "mint_token", "serve", "verify_token"]
