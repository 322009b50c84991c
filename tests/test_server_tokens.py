"""Access tokens against a real relay on 127.0.0.1: refusals with reasons, revocation, key rotation."""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import os
import time
from contextlib import asynccontextmanager
from pathlib import Path

import jwt
import msgpack
from websockets.asyncio.client import ClientConnection, connect

from lipsynch.common.wire import Fu, PeerJoined, PeerLeft, Welcome, encode, parse
from lipsynch.server import RelayServer, ServerConfig, close_codes
from lipsynch.server.auth.denylist import MemoryDenylist
from lipsynch.server.auth.keys import SigningKey
from lipsynch.server.auth.tokens import CLOCK_SKEW, mint_room_token, mint_token

WAIT = 5.0
K1 = SigningKey("k1", b"relay-key-one-0123456789abcdef0123456789")
K2 = SigningKey("k2", b"relay-key-two-0123456789abcdef0123456789")
STRANGER = SigningKey("k1", b"someone-elses-key-0123456789abcdef012345")


def write_atomically(path: Path, text: str) -> None:
    """Replace a watched file as the docs ask: a copy, then a rename."""
    tmp = path.with_suffix(".new")
    tmp.write_text(text)
    os.replace(tmp, path)


def key_file_text(*keys: SigningKey) -> str:
    return "# kid secret\n" + "".join(f"{k.kid} {k.secret.decode()}\n" for k in keys)


@asynccontextmanager
async def relay(tmp_path: Path, *keys: SigningKey, **overrides):
    key_file = tmp_path / "keys"
    key_file.write_text(key_file_text(*(keys or (K1,))))
    settings = {"hello_timeout": 2.0, "close_timeout": 0.5, "reload_interval": 0.1, **overrides}
    config = ServerConfig(port=0, key_file=key_file, **settings)
    async with RelayServer(config) as server:
        yield server, key_file


async def recv(ws: ClientConnection):
    return parse(await asyncio.wait_for(ws.recv(), WAIT))


async def hello(server: RelayServer, room: str, token: str, party: str) -> ClientConnection:
    ws = await connect(server.url, compression=None, max_size=None)
    frame = msgpack.packb({"v": 1, "t": "hello", "room": room, "token": token, "party": party})
    await ws.send(frame)
    return ws


async def admitted(server: RelayServer, room: str, token: str, party: str) -> ClientConnection:
    ws = await hello(server, room, token, party)
    welcome = await recv(ws)
    assert isinstance(welcome, Welcome), welcome
    if welcome.peer_present:
        assert isinstance(await recv(ws), PeerJoined)
    return ws


async def refused(server: RelayServer, room: str, token: str, party: str) -> tuple[int | None, str | None]:
    ws = await hello(server, room, token, party)
    await asyncio.wait_for(ws.wait_closed(), WAIT)
    return ws.close_code, ws.close_reason


async def call(server: RelayServer, room: str, key: SigningKey) -> tuple[ClientConnection, ClientConnection]:
    a = await admitted(server, room, mint_token(key, room, "alice"), "alice")
    b = await admitted(server, room, mint_token(key, room, "bob"), "bob")
    assert isinstance(await recv(a), PeerJoined)
    return a, b


async def relays(a: ClientConnection, b: ClientConnection) -> None:
    msg = Fu(7, 0, "m", 1.0, 1.1)
    await a.send(encode(msg))
    assert await recv(b) == msg
    await b.send(encode(msg))
    assert await recv(a) == msg


def b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode()


def unsigned(header: dict, claims: dict, signature: bytes) -> str:
    return ".".join((b64(json.dumps(header).encode()), b64(json.dumps(claims).encode()), b64(signature)))


async def test_a_fresh_token_admits_and_every_other_token_gets_4001_and_its_reason(tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    now = time.time()
    good = mint_token(K1, "room1", "alice")
    claims = {"room": "room1", "sub": "alice", "iat": int(now), "exp": int(now) + 600, "jti": "x1"}
    swapped = good[:-5] + ("A" if good[-5] != "A" else "B") + good[-4:]
    cases = {
        "another party": (good, "token is for another party", "mallory"),
        "another room": (mint_token(K1, "room2", "alice"), "token is for another room", "alice"),
        "another key": (mint_token(STRANGER, "room1", "alice"), "token has a bad signature", "alice"),
        "one character changed": (swapped, "token has a bad signature", "alice"),
        "after its exp": (
            mint_token(K1, "room1", "alice", ttl=10, now=now - 10 - CLOCK_SKEW - 5),
            "token expired",
            "alice",
        ),
        "before its nbf": (
            mint_token(K1, "room1", "alice", not_before=now + CLOCK_SKEW + 60),
            "token is not yet valid",
            "alice",
        ),
        "not a JWT": ("hello-there", "token is not a JWT", "alice"),
        "100 kB": ("eyJ" + "A" * 100_000, "bad token: hello token is longer than 4096", "alice"),
        "alg none": (unsigned({"alg": "none"}, claims, b""), "token algorithm not accepted", "alice"),
        "RS256": (
            unsigned({"alg": "RS256", "kid": "k1"}, claims, os.urandom(256)),
            "token algorithm not accepted",
            "alice",
        ),
        "claims of the wrong types": (
            jwt.encode({**claims, "room": ["room1"], "exp": "later"}, K1.secret, algorithm="HS256"),
            "token has a claim of the wrong type",
            "alice",
        ),
        "old room token": (mint_room_token(K1.secret, "room1"), "old-style room tokens", "alice"),
    }
    async with relay(tmp_path) as (server, _):
        ref_a, ref_b = await call(server, "ref", K1)
        first = await admitted(server, "room1", good, "alice")
        for name, (token, reason, party) in cases.items():
            code, got = await refused(server, "room1", token, party)
            assert code == close_codes.BAD_TOKEN and got is not None and got.startswith(reason), (name, got)
        await relays(ref_a, ref_b)
        assert (await recv_nothing(first)) is None  # the admitted party was never disturbed
        metrics = server.metrics.render()
        assert 'kind="bad_token_expired"} 1' in metrics and 'kind="bad_token_wrong_party"} 1' in metrics
        assert server.healthy
    logged = "\n".join(r.getMessage() for r in caplog.records)
    assert "closed 4001" in logged
    for secret in (K1.secret.decode(), STRANGER.secret.decode()):
        assert secret not in logged
    for token, _, _ in cases.values():
        assert token[-20:] not in logged  # no token (a bearer credential) is logged either


async def recv_nothing(ws: ClientConnection) -> object:
    try:
        return parse(await asyncio.wait_for(ws.recv(), 0.05))
    except TimeoutError:
        return None


async def test_a_revoked_jti_is_refused_and_cuts_a_running_call_within_5_s(tmp_path):
    denylist = tmp_path / "revoked"
    denylist.write_text("# jti, one per line\n")
    # The default reload interval (1 s): what a deployed relay does.
    async with relay(tmp_path, denylist_file=denylist, reload_interval=1.0) as (server, _):
        ref_a, ref_b = await call(server, "ref", K1)
        a = await admitted(server, "room1", mint_token(K1, "room1", "alice", jti="jti-alice"), "alice")
        revoked = mint_token(K1, "room1", "bob", jti="jti-bob")
        b = await admitted(server, "room1", revoked, "bob")
        assert isinstance(await recv(a), PeerJoined)
        await relays(a, b)
        began = time.monotonic()
        write_atomically(denylist, "# jti, one per line\njti-bob  revoked at 12:00\n")
        await asyncio.wait_for(b.wait_closed(), WAIT)
        took = time.monotonic() - began
        assert (b.close_code, b.close_reason) == (close_codes.TOKEN_REVOKED, "token revoked")
        assert took < 5.0, took
        print(f"revoked party disconnected {took:.2f} s after the denylist changed")
        left = await recv(a)
        assert isinstance(left, PeerLeft) and "4011" in left.reason
        assert await refused(server, "room1", revoked, "bob") == (close_codes.BAD_TOKEN, "token revoked")
        await relays(ref_a, ref_b)
        a2 = await admitted(server, "room1", mint_token(K1, "room1", "bob"), "bob")  # a fresh token works
        assert isinstance(await recv(a), PeerJoined)
        await relays(a, a2)


async def eventually_admitted(server: RelayServer, room: str, token: str, party: str) -> ClientConnection:
    """Admitted once the relay has reread its key file (it polls every 0.1 s here)."""
    deadline = time.monotonic() + WAIT
    while True:
        ws = await hello(server, room, token, party)
        first = await recv_or_close(ws)
        if isinstance(first, Welcome):
            return ws
        assert time.monotonic() < deadline, f"still refused: {first}"
        await asyncio.sleep(0.1)


async def eventually_refused(server: RelayServer, room: str, token: str, party: str) -> str | None:
    deadline = time.monotonic() + WAIT
    while True:
        ws = await hello(server, room, token, party)
        first = await recv_or_close(ws)
        if not isinstance(first, Welcome):
            assert ws.close_code == close_codes.BAD_TOKEN
            return ws.close_reason
        await ws.close()
        assert time.monotonic() < deadline, "still admitted"
        await asyncio.sleep(0.1)


async def recv_or_close(ws: ClientConnection) -> object:
    msg = await recv(ws)
    if not isinstance(msg, Welcome):
        await asyncio.wait_for(ws.wait_closed(), WAIT)
    return msg


async def test_a_key_rotated_while_two_calls_run(tmp_path):
    async with relay(tmp_path, K1) as (server, key_file):
        calls = [await call(server, "call1", K1), await call(server, "call2", K1)]
        new_key_token = mint_token(K2, "late1", "carol")
        assert (await refused(server, "late1", new_key_token, "carol"))[1] == "token has a bad signature"
        write_atomically(key_file, key_file_text(K1, K2))  # add the new key
        carol = await eventually_admitted(server, "late1", new_key_token, "carol")
        dave = await admitted(server, "late1", mint_token(K1, "late1", "dave"), "dave")  # old key: still fine
        assert isinstance(await recv(carol), PeerJoined)
        for a, b in calls + [(carol, dave)]:
            await relays(a, b)
        write_atomically(key_file, key_file_text(K2))  # retire the old key
        reason = await eventually_refused(server, "late2", mint_token(K1, "late2", "erin"), "erin")
        assert reason == "token has a bad signature"
        await admitted(server, "late2", mint_token(K2, "late2", "erin"), "erin")
        for a, b in calls + [(carol, dave)]:  # calls admitted under the retired key go on
            await relays(a, b)
        write_atomically(key_file, "not a key file at all\n")  # a bad edit keeps the keys in use
        server.reload_tokens()
        await admitted(server, "late3", mint_token(K2, "late3", "fay"), "fay")


async def test_an_embedding_program_revokes_through_its_own_denylist(tmp_path):
    revoked = MemoryDenylist()
    key_file = tmp_path / "keys"
    key_file.write_text(key_file_text(K1))
    async with RelayServer(ServerConfig(port=0, key_file=key_file, reload_interval=0.1),
                           denylist=revoked) as server:  # fmt: skip
        a = await admitted(server, "room1", mint_token(K1, "room1", "alice", jti="ja"), "alice")
        b = await admitted(server, "room1", mint_token(K1, "room1", "bob", jti="jb"), "bob")
        assert isinstance(await recv(a), PeerJoined)
        revoked.revoke("ja")
        await asyncio.wait_for(a.wait_closed(), WAIT)
        assert (a.close_code, a.close_reason) == (close_codes.TOKEN_REVOKED, "token revoked")
        assert isinstance(await recv(b), PeerLeft)
