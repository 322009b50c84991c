"""The call relay: rooms of two parties, tokens, validation, backpressure, metrics.

Needs only msgpack, websockets and PyJWT (and numpy through common/): no GL,
audio or recognition packages. `RelayCore` is the logic without sockets;
`RelayServer` runs it on websockets.

    from lipsynch.server import RelayServer, ServerConfig
    async with RelayServer(ServerConfig(port=0)) as server:
        server.url, server.token_for("room1")
"""

from .auth.keys import KeyRing, SigningKey, load_key_source
from .auth.tokens import TokenRefused, TokenVerifier, mint_token
from .config import ServerConfig
from .relay import RelayServer, serve

__all__ = [
    "KeyRing", "RelayServer", "ServerConfig", "SigningKey", "TokenRefused", "TokenVerifier",
    "load_key_source", "mint_token", "serve",
]  # fmt: skip
