"""The participant's link to a real relay on 127.0.0.1: refusals, a server that is down, reconnects."""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from lipsynch.client.call.link import KEEPALIVE_TICK, PING_TIMEOUT, Backoff, CallLink, PongWait
from lipsynch.client.measurement.fault_proxy import FaultProxy, parse_faults
from lipsynch.common import wire
from lipsynch.common.errors import ConnectFailed, Refused
from lipsynch.server.config import ServerConfig
from lipsynch.server.relay import RelayServer
from tests.conftest import free_port

SECRET = b"0123456789abcdef0123456789abcdef"


def hello(server: RelayServer, room: str = "r1", party: str = "A", token: str | None = None) -> wire.Hello:
    return wire.Hello(room, token or server.token_for(room), party)


def fast_backoff() -> Backoff:
    return Backoff(initial=0.05, maximum=0.2, seed=1)


async def test_two_parties_exchange_messages() -> None:
    async with RelayServer(ServerConfig(port=0, secret=SECRET)) as server:
        a = CallLink(server.url, hello(server, party="A"))
        b = CallLink(server.url, hello(server, party="B"))
        welcome_a = await a.connect()
        assert welcome_a.peer_present is False
        welcome_b = await b.connect()
        assert welcome_b.peer_present is True
        assert isinstance(await asyncio.wait_for(a.recv(), 5), wire.PeerJoined)
        await a.send(wire.Fu(1, 0, "AA", 0.5, 0.6))
        got = await asyncio.wait_for(b.recv(), 5)
        while not isinstance(got, wire.Fu):
            got = await asyncio.wait_for(b.recv(), 5)
        assert got.fu == "AA" and got.start == 0.5
        assert a.messages_sent == {"fu": 1} and a.bytes_sent["fu"] == len(wire.encode(got))
        await a.close("done")
        left = await asyncio.wait_for(b.recv(), 5)
        assert isinstance(left, wire.PeerLeft)
        await b.close()


async def test_wrong_token_is_refused_with_the_servers_reason() -> None:
    async with RelayServer(ServerConfig(port=0, secret=SECRET)) as server:
        link = CallLink(server.url, hello(server, token="not-the-token"), backoff=fast_backoff())
        with pytest.raises(Refused, match="4001"):
            await link.connect()


async def test_third_party_is_refused() -> None:
    async with RelayServer(ServerConfig(port=0, secret=SECRET)) as server:
        links = [CallLink(server.url, hello(server, party=p)) for p in "AB"]
        for link in links:
            await link.connect()
        with pytest.raises(Refused, match="4003"):
            await CallLink(server.url, hello(server, party="C")).connect()
        for link in links:
            await link.close()


async def test_server_down_fails_fast_with_a_clear_message() -> None:
    url = f"ws://127.0.0.1:{free_port()}/ws"
    link = CallLink(url, wire.Hello("r1", "tok", "A"), first_connect_timeout=1.0, backoff=fast_backoff())
    loop = asyncio.get_running_loop()
    began = loop.time()
    with pytest.raises(ConnectFailed, match="cannot reach"):
        await link.connect()
    assert loop.time() - began < 3.0


async def test_link_reconnects_after_a_server_restart_and_the_call_goes_on() -> None:
    port = free_port()
    config = ServerConfig(port=port, secret=SECRET, close_timeout=0.3)
    server = RelayServer(config)
    await server.start()
    token = server.token_for("r1")
    states: list[str] = []
    a = CallLink(server.url, wire.Hello("r1", token, "A"), backoff=fast_backoff(), on_state=states.append)
    b = CallLink(server.url, wire.Hello("r1", token, "B"), backoff=fast_backoff())
    await a.connect()
    await b.connect()
    await server.stop("restart")
    restarted = RelayServer(config)
    await restarted.start()
    try:
        receive = asyncio.create_task(_next_of(b, wire.Fu))
        for _ in range(200):  # sent while a is reconnecting: queued, then delivered
            if a.connected and a.reconnects:
                break
            await asyncio.sleep(0.02)
        await a.send(wire.Fu(7, 0, "m", 1.0, 1.1))
        got = await asyncio.wait_for(receive, 10)
        assert got.seq == 7
        assert a.reconnects >= 1 and "reconnecting" in states
    finally:
        await a.close()
        await b.close()
        await restarted.stop()


async def _next_of(link: CallLink, kind: type[wire.Fu]) -> wire.Fu:
    while True:
        msg = await link.recv()
        if isinstance(msg, kind):
            return msg


def test_backoff_grows_to_its_cap_with_jitter() -> None:
    delays = Backoff(initial=0.1, factor=2, maximum=1.0, jitter=0.1, seed=3).delays()
    values = [next(delays) for _ in range(8)]
    assert 0.09 <= values[0] <= 0.11
    assert all(0.9 <= v <= 1.1 for v in values[4:])
    assert values[1] > values[0] and values[2] > values[1]


async def test_a_relay_that_goes_silent_without_closing_is_left_within_seconds() -> None:
    """The relay's host vanishes (no FIN, no close): only the link's own keepalive can tell.

    The relay here neither pings nor times anyone out, and the proxy freezes the connection for
    good, so nothing but the link's pings notices. websockets' default (10 s + 10 s) took 10-20 s.
    """
    config = ServerConfig(port=0, secret=SECRET, ping_interval=None, ping_timeout=None, idle_timeout=600)
    async with RelayServer(config) as server:
        plan = parse_faults(["stall@1+60"])
        async with FaultProxy(("127.0.0.1", server.port), plan) as proxy:
            states: list[str] = []
            loop = asyncio.get_running_loop()
            reconnecting = loop.create_future()

            def on_state(state: str) -> None:
                states.append(state)
                if state == "reconnecting" and not reconnecting.done():
                    reconnecting.set_result(proxy.elapsed())

            link = CallLink(proxy.url(), hello(server), backoff=fast_backoff(), on_state=on_state)
            await link.connect()
            receiving = asyncio.create_task(_drain(link))
            try:
                noticed = await asyncio.wait_for(reconnecting, 30)
            finally:
                receiving.cancel()
                await link.close()
            # The stall began at 1 s: pings every 2 s and a 5 s timeout give 5-7 s; 10 s is past
            # anything but the old default (the old keepalive could not have noticed before 11 s).
            assert noticed - 1.0 < 10.0, (noticed, states)


async def _drain(link: CallLink) -> None:
    with contextlib.suppress(Exception):
        while True:
            await link.recv()


def test_a_pongs_wait_counts_only_the_time_this_process_ran() -> None:
    """A look at the pong 2 s late (the process stopped, or starved) counts as one tick or two, so a
    pong read after the wake-up is not given up on; looks on time add up to the timeout."""
    wait = PongWait()
    assert wait.advance(KEEPALIVE_TICK) == pytest.approx(KEEPALIVE_TICK)
    assert wait.advance(2.0) == pytest.approx(KEEPALIVE_TICK + wait.cap)
    assert wait.advance(-1.0) == pytest.approx(KEEPALIVE_TICK + wait.cap)  # a clock never runs back
    on_time = PongWait()
    looks = round(PING_TIMEOUT / KEEPALIVE_TICK)
    assert [on_time.advance(KEEPALIVE_TICK) for _ in range(looks)][-1] == pytest.approx(PING_TIMEOUT)
