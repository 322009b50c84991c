"""The relay against real websockets clients on 127.0.0.1: calls, refusals, faults, limits."""

from __future__ import annotations

import asyncio
import logging
import socket
from contextlib import asynccontextmanager

import msgpack
import pytest
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

from lipsynch.common.wire import (
    SERVER_RX_PING,
    SERVER_RX_PONG,
    Audio,
    Bye,
    Error,
    Expr,
    Fu,
    Hello,
    PeerJoined,
    PeerLeft,
    Ping,
    Pong,
    Welcome,
    encode,
    parse,
)
from lipsynch.server import RelayServer, ServerConfig, close_codes

WAIT = 5.0  # an upper bound for any single event; tests wait on events, not on time


@asynccontextmanager
async def running(**overrides):
    defaults = {"port": 0, "hello_timeout": 1.0, "idle_timeout": 5.0, "close_timeout": 0.5}
    async with RelayServer(ServerConfig(**{**defaults, **overrides})) as server:
        yield server


async def http_get(server: RelayServer, path: str) -> tuple[int, str]:
    reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
    writer.write(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
    data = await asyncio.wait_for(reader.read(), WAIT)
    writer.close()
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), body.decode()


async def recv(ws: ClientConnection):
    return parse(await asyncio.wait_for(ws.recv(), WAIT))


async def join(server: RelayServer, room: str, party: str, **kw) -> tuple[ClientConnection, Welcome]:
    ws = await connect(server.url, compression=None, **kw)
    await ws.send(encode(Hello(room, server.token_for(room), party)))
    welcome = await recv(ws)
    assert isinstance(welcome, Welcome), welcome
    if welcome.peer_present:
        assert isinstance(await recv(ws), PeerJoined)
    return ws, welcome


async def call(server: RelayServer, room: str) -> tuple[ClientConnection, ClientConnection]:
    a, _ = await join(server, room, "alice")
    b, _ = await join(server, room, "bob")
    assert isinstance(await recv(a), PeerJoined)
    return a, b


async def closed(ws: ClientConnection) -> tuple[int | None, str | None]:
    await asyncio.wait_for(ws.wait_closed(), WAIT)
    return ws.close_code, ws.close_reason


async def still_serving(server: RelayServer, a: ClientConnection, b: ClientConnection) -> None:
    """The reference call relays both ways and /healthz says 200."""
    msg = Fu(42, 0, "m", 1.0, 1.1)
    await a.send(encode(msg))
    assert await recv(b) == msg
    await b.send(encode(msg))
    assert await recv(a) == msg
    assert (await http_get(server, "/healthz"))[0] == 200


async def test_a_call_relays_every_message_type_and_stamps_probes():
    async with running() as server:
        a, b = await call(server, "room1")
        sent = [
            Audio(0, 0.0, bytes(60)),
            Fu(0, 0, "AA", 0.0),
            Fu(0, 1, "AA", 0.0, 0.12, 0.05),
            Expr(0, "blink", ((0.5, 0.0), (0.55, 1.0), (0.7, 0.0))),
        ]
        for msg in sent:
            await a.send(encode(msg))
        assert [await recv(b) for _ in sent] == sent
        await a.send(encode(Ping(1, {"a_tx": 10.0})))
        ping = await recv(b)
        assert isinstance(ping, Ping) and ping.stamps["a_tx"] == 10.0 and ping.stamps[SERVER_RX_PING] > 1e9
        await b.send(encode(Pong(1, {**ping.stamps, "b_tx": 11.0})))
        pong = await recv(a)
        assert isinstance(pong, Pong)
        assert set(pong.stamps) >= {"a_tx", "b_tx", SERVER_RX_PING, SERVER_RX_PONG}
        await a.send(encode(Bye("done")))
        assert await closed(a) == (1000, "bye: done")
        assert await recv(b) == PeerLeft("peer said bye: done")
        status, text = await http_get(server, "/metrics")
        assert status == 200
        assert 'lipsynch_messages_sent_total{type="audio"} 1' in text
        assert "lipsynch_relay_latency_seconds_count 6" in text
        await b.close()


async def test_health_metrics_and_unknown_paths():
    async with running() as server:
        assert await http_get(server, "/healthz") == (200, "ok\n")
        status, text = await http_get(server, "/metrics")
        assert status == 200 and "# TYPE lipsynch_relay_latency_seconds histogram" in text
        status, text = await http_get(server, "/nowhere")
        assert status == 404 and "/ws" in text


BAD_FIRST_FRAMES = {
    "malformed msgpack": (b"\xc1\xc1", close_codes.BAD_MESSAGE),
    "unknown type": (msgpack.packb({"v": 1, "t": "video"}), close_codes.BAD_MESSAGE),
    "not a hello": (encode(Audio(0, 0.0, b"")), close_codes.BAD_MESSAGE),
    "text frame": ("hello", close_codes.BAD_MESSAGE),
    "future version": (msgpack.packb({"v": 2, "t": "hello"}), close_codes.UNSUPPORTED_VERSION),
    "wrong token": (encode(Hello("room1", "A" * 43, "eve")), close_codes.BAD_TOKEN),
}


@pytest.mark.parametrize("case", list(BAD_FIRST_FRAMES))
async def test_bad_hellos_are_refused_with_a_code_and_reason(case, caplog):
    caplog.set_level(logging.INFO, logger="lipsynch.server")
    frame, code = BAD_FIRST_FRAMES[case]
    async with running() as server:
        a, b = await call(server, "ref")
        ws = await connect(server.url)
        await ws.send(frame)
        error = await recv(ws)
        assert isinstance(error, Error) and error.code == code and error.reason
        assert await closed(ws) == (code, error.reason)
        await still_serving(server, a, b)
        lines = [r for r in caplog.records if r.name == "lipsynch.server" and f" {code} " in r.getMessage()]
        assert len(lines) == 1


async def test_an_unknown_room_token_and_a_third_party_are_refused():
    async with running() as server:
        a, b = await call(server, "room1")
        ws = await connect(server.url)
        await ws.send(encode(Hello("room2", server.token_for("room1"), "eve")))
        assert (await closed(ws))[0] == close_codes.BAD_TOKEN
        ws = await connect(server.url)
        await ws.send(encode(Hello("room1", server.token_for("room1"), "carol")))
        assert await closed(ws) == (close_codes.ROOM_FULL, "room room1 already has two parties")
        await still_serving(server, a, b)


MID_CALL_FAULTS = {
    "malformed msgpack": b"\x93\x01",
    "wrong field type": msgpack.packb({"v": 1, "t": "audio", "i": "one", "m": 0.0, "p": b""}),
    "unknown field": msgpack.packb({"v": 1, "t": "bye", "reason": "", "why": 1}),
    "unknown type": msgpack.packb({"v": 1, "t": "video", "frame": b"\x00" * 100}),
    "deep nesting": b"\x83\xa1v\x01\xa1t\xa3bye\xa6reason" + b"\x91" * 3000 + b"\xc0",
    "text frame": "a text frame",
    "second hello": "hello",
    "fragmented": [b"\x83\xa1v\x01", b"\xa1t\xa3bye\xa6reason\xa0"],
}


@pytest.mark.parametrize("case", list(MID_CALL_FAULTS))
async def test_a_bad_frame_mid_call_closes_only_its_sender(case, caplog):
    caplog.set_level(logging.INFO, logger="lipsynch.server")
    async with running() as server:
        ref_a, ref_b = await call(server, "ref")
        a, b = await call(server, "room1")
        frame = MID_CALL_FAULTS[case]
        if case == "second hello":
            frame = encode(Hello("room1", server.token_for("room1"), "alice"))
        await a.send(frame)
        code, reason = await closed(a)
        assert code == close_codes.BAD_MESSAGE and reason
        left = await recv(b)
        assert isinstance(left, PeerLeft) and "4400" in left.reason
        await still_serving(server, ref_a, ref_b)
        about_a = [r for r in caplog.records if r.name == "lipsynch.server" and "conn 3 " in r.getMessage()]
        assert len(about_a) == 2 and "joined" in about_a[0].getMessage(), [r.getMessage() for r in about_a]


async def test_an_oversized_frame_closes_with_1009(caplog):
    caplog.set_level(logging.INFO, logger="lipsynch.server")
    async with running(max_message_bytes=4096) as server:
        ref_a, ref_b = await call(server, "ref")
        a, b = await call(server, "room1")
        await a.send(bytes(5000))
        assert (await closed(a))[0] == 1009
        assert isinstance(await recv(b), PeerLeft)  # sent once the server logged the departure
        lines = [r.getMessage() for r in caplog.records if "conn 3 " in r.getMessage()]
        assert len(lines) == 2 and "1009" in lines[1] and "exceeds" in lines[1], lines
        await still_serving(server, ref_a, ref_b)
        assert 'lipsynch_errors_total{kind="oversized_frame"} 1' in (await http_get(server, "/metrics"))[1]


async def test_an_abrupt_disconnect_tells_the_peer_and_frees_the_room():
    async with running() as server:
        a, b = await call(server, "room1")
        a.transport.abort()
        left = await recv(b)
        assert isinstance(left, PeerLeft) and "disconnected" in left.reason
        c, welcome = await join(server, "room1", "carol")
        assert welcome.peer_present
        assert isinstance(await recv(b), PeerJoined)
        await c.send(encode(Fu(1, 0, "b", 2.0)))
        assert await recv(b) == Fu(1, 0, "b", 2.0)


async def test_hundreds_of_silent_connections_time_out_while_a_call_goes_on():
    async with running(hello_timeout=0.3) as server:
        a, b = await call(server, "ref")
        silent = await asyncio.gather(*(connect(server.url) for _ in range(200)))
        await still_serving(server, a, b)  # keeps the reference call busy past the timeout
        results = await asyncio.gather(*(closed(ws) for ws in silent))
        assert {code for code, _ in results} == {close_codes.HELLO_TIMEOUT}
        await still_serving(server, a, b)
        metrics = (await http_get(server, "/metrics"))[1]
        assert 'lipsynch_errors_total{kind="hello_timeout"} 200' in metrics


async def test_an_idle_party_is_closed():
    # keepalive off: a pong is a sign of life, and pings come more often than this timeout
    async with running(idle_timeout=0.3, ping_interval=None) as server:
        a, b = await call(server, "room1")
        assert (await closed(a))[0] == close_codes.IDLE_TIMEOUT
        assert (await closed(b))[0] == close_codes.IDLE_TIMEOUT


async def test_a_flood_is_rate_limited_then_cut_off():
    async with running(rate_messages=200.0, rate_burst_messages=50.0) as server:
        ref_a, ref_b = await call(server, "ref")
        a, b = await call(server, "room1")
        frame = encode(Audio(0, 0.0, bytes(40)))
        try:
            for _ in range(5000):
                await a.send(frame)
        except ConnectionClosed:
            pass
        assert (await closed(a))[0] == close_codes.RATE_LIMITED
        received = 0
        while not isinstance(await recv(b), PeerLeft):
            received += 1
        assert 40 <= received <= 200
        await still_serving(server, ref_a, ref_b)
        metrics = (await http_get(server, "/metrics"))[1]
        assert 'lipsynch_drops_total{type="any",reason="rate_limited"}' in metrics


def _small_buffer_socket(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    sock.setblocking(False)
    return sock


async def test_a_slow_receiver_loses_audio_not_events_and_blocks_no_one():
    async with running(send_queue_messages=64, rate_messages=1e6, rate_bytes=1e9,
                       rate_burst_messages=1e6, rate_burst_bytes=1e9) as server:  # fmt: skip
        ref_a, ref_b = await call(server, "ref")
        a, _ = await join(server, "room1", "alice")
        slow, _ = await join(server, "room1", "slowpoke", sock=_small_buffer_socket(server.port), max_queue=1)
        assert isinstance(await recv(a), PeerJoined)
        payload = bytes(4000)
        fus = 0
        for k in range(1500):
            await a.send(encode(Audio(k, k * 0.02, payload)))
            if k % 30 == 0:
                await a.send(encode(Fu(fus, 0, "AA", k * 0.02)))
                fus += 1
        await still_serving(server, ref_a, ref_b)  # the sender was never blocked, nor the other call
        await a.send(encode(Bye("end")))
        audio, fu_seqs = 0, []
        while not isinstance(msg := await recv(slow), PeerLeft):
            if isinstance(msg, Fu):
                fu_seqs.append(msg.seq)
            else:
                audio += 1
        assert fu_seqs == list(range(fus))
        assert audio < 1500
        metrics = (await http_get(server, "/metrics"))[1]
        assert f'lipsynch_drops_total{{type="audio",reason="queue_full"}} {1500 - audio}' in metrics


async def test_stop_closes_every_call_with_the_reason():
    server = RelayServer(ServerConfig(port=0))
    await server.start()
    a, b = await call(server, "room1")
    lone, _ = await join(server, "room2", "x")
    await server.stop("maintenance")
    for ws in (a, b, lone):
        assert await closed(ws) == (1001, "maintenance")
    assert not server.healthy


async def test_a_party_that_stops_answering_keepalive_pings_is_dropped():
    async with running(ping_interval=0.1, ping_timeout=0.1) as server:
        a, _ = await join(server, "room1", "alice")
        # A bare TCP client: upgrades, sends its hello, then never reads or answers a ping again.
        reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
        writer.write(
            b"GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), WAIT)
        assert b" 101 " in head
        hello = encode(Hello("room1", server.token_for("room1"), "mute"))
        # A masked binary frame with a 16-bit length (a hello with an access token is 126+ bytes).
        writer.write(bytes((0x82, 0x80 | 126)) + len(hello).to_bytes(2, "big") + b"\0\0\0\0" + hello)
        assert isinstance(await recv(a), PeerJoined)
        left = await recv(a)
        assert isinstance(left, PeerLeft) and "1011" in left.reason
        metrics = (await http_get(server, "/metrics"))[1]
        assert 'lipsynch_errors_total{kind="keepalive_timeout"} 1' in metrics
        writer.close()
