"""Relays sharing rooms through a real Redis: real redis-server and `lipsynch server --redis` processes.

Two relay processes (nodes) and one redis-server on 127.0.0.1, started once
for the module; the fault tests (Redis restarted, a relay killed) start
their own. Parties are websockets clients, `CallLink`s, in-process
`Participant`s and `lipsynch call` processes.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

from lipsynch.common.wire import (
    SERVER_RX_PING,
    Audio,
    Hello,
    Message,
    PeerJoined,
    PeerLeft,
    Ping,
    Welcome,
    encode,
    parse,
)
from lipsynch.server.auth.tokens import mint_token

from .call_bounds import assert_delay_bounded
from .conftest import free_port
from .processes import CLI, SECRET, RedisProcess, RelayProcess, secret_file

WAIT = 10.0
CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0870.wav"
SHORT_CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"


class Cluster:
    def __init__(self, folder: Path, nodes: int = 2, *extra: str) -> None:
        self.redis = RedisProcess()
        self.secret = secret_file(folder)
        self.nodes: list[RelayProcess] = []
        try:
            for _ in range(nodes):
                self.nodes.append(RelayProcess(self.redis.url, self.secret, *extra))
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        for relay in self.nodes:
            relay.kill()
        self.redis.stop()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    yield c
    for relay in c.nodes:
        assert relay.alive(), "a relay died during the module's tests"
        assert "Traceback" not in relay.stop()
    c.close()


@pytest.fixture
def own_cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path, 2, "--redis-grace", "1")
    yield c
    c.close()


def token(room: str) -> str:
    return mint_token(SECRET.encode(), room)


async def join(url: str, room: str, name: str) -> tuple[ClientConnection, Welcome]:
    ws = await connect(url)
    await ws.send(encode(Hello(room, token(room), name)))
    welcome = parse(await asyncio.wait_for(ws.recv(), WAIT))
    assert isinstance(welcome, Welcome), welcome
    return ws, welcome


async def expect(ws: ClientConnection, kind: type, timeout: float = WAIT) -> Message:
    """The next message of type `kind` (others skipped)."""
    deadline = time.monotonic() + timeout
    while True:
        msg = parse(await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic())))
        if isinstance(msg, kind):
            return msg


def metrics(relay: RelayProcess) -> dict[str, float]:
    text = urllib.request.urlopen(relay.http + "/metrics", timeout=5).read().decode()
    out: dict[str, float] = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            out[name] = float(value)
    return out


def health(relay: RelayProcess) -> int:
    try:
        return int(urllib.request.urlopen(relay.http + "/healthz", timeout=5).status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


async def test_a_call_across_two_relays_relays_every_frame_and_tells_of_joins_and_leaves(cluster):
    n1, n2 = cluster.nodes
    a, welcome_a = await join(n1.url, "across", "alice")
    assert not welcome_a.peer_present
    b, welcome_b = await join(n2.url, "across", "bob")
    assert welcome_b.peer_present
    assert await expect(b, PeerJoined) == PeerJoined("alice", welcome_a.party_id)
    assert await expect(a, PeerJoined) == PeerJoined("bob", welcome_b.party_id)
    sent = [encode(Audio(i, i * 0.02, bytes([i]) * 40)) for i in range(50)]
    for data in sent:
        await a.send(data)
    got = [await asyncio.wait_for(b.recv(), WAIT) for _ in sent]
    assert got == sent  # in order, byte for byte
    await b.send(encode(Ping(1, {"tx": time.time()})))
    probe = await expect(a, Ping)
    assert SERVER_RX_PING in probe.stamps  # stamped by bob's relay, where it was received
    await b.close()
    left = await expect(a, PeerLeft)
    assert left.reason.startswith("peer left")
    await a.close()
    m1, m2 = metrics(n1), metrics(n2)
    assert m1['lipsynch_cross_node_messages_total{direction="out"}'] >= 50  # the audio
    assert m2['lipsynch_cross_node_messages_total{direction="in"}'] >= 50
    assert m1['lipsynch_cross_node_messages_total{direction="in"}'] >= 3  # bob's join, probe and leave
    assert m2['lipsynch_cross_node_bytes_total{direction="in"}'] > 50 * 40
    assert m1["lipsynch_redis_connected"] == 1 and m1["lipsynch_redis_roundtrip_seconds_count"] >= 1
    assert m1["lipsynch_redis_publish_seconds_count"] >= 1
    assert m2["lipsynch_cross_node_transit_seconds_count"] >= 1
    assert health(n1) == 200


async def test_a_room_is_full_across_the_cluster(cluster):
    n1, n2 = cluster.nodes
    a, _ = await join(n1.url, "full", "alice")
    b, _ = await join(n2.url, "full", "bob")
    for url in (n1.url, n2.url):
        ws = await connect(url)
        await ws.send(encode(Hello("full", token("full"), "carol")))
        await asyncio.wait_for(ws.wait_closed(), WAIT)
        assert ws.close_code == 4003, ws.close_reason
    await a.close()
    await b.close()


async def test_frames_never_reach_another_room_whatever_the_node(cluster):
    n1, n2 = cluster.nodes
    rooms = [f"iso{i}" for i in range(4)]
    senders, receivers = [], []
    for i, room in enumerate(rooms):
        here, there = (n1, n2) if i % 2 else (n2, n1)
        senders.append((await join(here.url, room, "s"))[0])
        receivers.append((await join(there.url, room, "r"))[0])
        await expect(senders[-1], PeerJoined)  # a party sends once it knows its peer is there
    for round_ in range(20):
        for i, ws in enumerate(senders):
            await ws.send(encode(Audio(round_, round_ * 0.02, bytes([i]) * 20)))
    for i, ws in enumerate(receivers):
        tags = set()
        for _ in range(20):
            msg = await expect(ws, Audio)
            tags.add(msg.payload)
        assert tags == {bytes([i]) * 20}, f"room {rooms[i]} got another room's frames"
    for ws in senders + receivers:
        await ws.close()


@pytest.mark.slow
async def test_twenty_calls_split_across_the_relays_lose_nothing(cluster):
    """A small load: 20 calls, each party on another relay, 50 frames a second each way for 2 s."""
    n1, n2 = cluster.nodes
    before = [metrics(n) for n in (n1, n2)]
    pairs = []
    for call in range(20):
        a, _ = await join((n1 if call % 2 else n2).url, f"load{call}", "a")
        b, _ = await join((n2 if call % 2 else n1).url, f"load{call}", "b")
        await expect(a, PeerJoined)
        pairs.append((a, b))
    frames, relay_ms = 100, []

    async def talk(src: ClientConnection) -> None:
        start = time.monotonic()
        for i in range(frames):
            await asyncio.sleep(max(0.0, start + i * 0.02 - time.monotonic()))
            probe = i % 10 == 0
            await src.send(encode(Ping(i, {"tx": time.time()}) if probe else Audio(i, i * 0.02, bytes(40))))

    async def listen(dst: ClientConnection) -> int:
        n = 0
        while n < frames:
            msg = parse(await asyncio.wait_for(dst.recv(), WAIT))
            if isinstance(msg, Ping):
                relay_ms.append(1000 * (time.time() - msg.stamps[SERVER_RX_PING]))
            n += isinstance(msg, (Audio, Ping))
        return n

    tasks = [talk(a) for a, _ in pairs] + [talk(b) for _, b in pairs]
    counts = await asyncio.gather(*tasks, *[listen(b) for _, b in pairs], *[listen(a) for a, _ in pairs])
    assert counts[len(tasks) :] == [frames] * 40
    after = [metrics(n) for n in (n1, n2)]
    drops = sum(v for m in after for k, v in m.items() if k.startswith("lipsynch_drops_total"))
    drops -= sum(v for m in before for k, v in m.items() if k.startswith("lipsynch_drops_total"))
    assert drops == 0
    assert len(relay_ms) == 40 * frames // 10  # every probe stamped by the sender's relay
    # (its latency figures come from scripts/bench_relay.py: here the clients share one process)
    for a, b in pairs:
        await a.close()
        await b.close()


@pytest.mark.slow
async def test_a_call_whose_parties_sit_on_different_relays_has_its_figures(cluster, tmp_path):
    """`lipsynch call` A on one relay sends a clip; B on the other writes its figures (--stats)."""
    n1, n2 = cluster.nodes
    stats = tmp_path / "b.json"
    common = ["call", "--room=figures", f"--token={token('figures')}", "--headless"]
    quiet = {"stdin": subprocess.DEVNULL, "stdout": subprocess.DEVNULL, "stderr": subprocess.PIPE}
    b = subprocess.Popen([*CLI, *common, "--server", n2.url, "--party", "B", "--stats", str(stats)], **quiet)
    a = subprocess.Popen([*CLI, *common, "--server", n1.url, "--party", "A", "--audio", str(SHORT_CLIP),
                          "--probe-every", "1", "--wait-peer", "20"], **quiet)  # fmt: skip
    try:
        _, err_a = a.communicate(timeout=150)
        _, err_b = b.communicate(timeout=60)
    finally:
        for proc in (a, b):
            if proc.poll() is None:
                proc.kill()
    assert a.returncode == 0, err_a.decode()[-800:]
    assert b.returncode == 0, err_b.decode()[-800:]
    report = json.loads(stats.read_text())
    m2e = report["mouth_to_ear_ms"]
    # the 3 s clip is 150 packets, every one probed, but those skipped to catch up after a busy spell
    assert m2e["count"] >= 140 - report["playout"]["skipped"], m2e
    # within the jitter buffer's cap and the stages where this machine delivered the packets in time
    # (call_bounds.py); the 250 ms target is scripts/bench_cross_node_call.py's
    assert 0 < m2e["p95"], m2e
    assert_delay_bounded(report, 400, at="p95")
    # (underruns are left to scripts/bench_cross_node_call.py: on a loaded machine one relay has them too)
    assert metrics(n2)['lipsynch_cross_node_messages_total{direction="in"}'] >= 140


async def _pump(src: ClientConnection, stop: asyncio.Event) -> None:
    i = 0
    while not stop.is_set():
        await src.send(encode(Audio(i, i * 0.02, bytes(30))))
        i += 1
        await asyncio.sleep(0.02)


async def _count(dst: ClientConnection, arrivals: list[float]) -> None:
    try:
        while True:
            if isinstance(parse(await dst.recv()), Audio):
                arrivals.append(time.monotonic())
    except ConnectionClosed:
        pass


async def _until(predicate, timeout: float, what: str) -> float:
    started = time.monotonic()
    while not predicate():
        assert time.monotonic() - started < timeout, f"{what} within {timeout} s"
        await asyncio.sleep(0.02)
    return time.monotonic() - started


@pytest.mark.slow
async def test_a_redis_restart_spares_local_calls_and_cross_node_calls_resume(own_cluster):
    import redis.asyncio as redis

    n1, n2 = own_cluster.nodes
    local_a, _ = await join(n1.url, "local", "a")
    local_b, _ = await join(n1.url, "local", "b")
    cross_a, _ = await join(n1.url, "cross", "a")
    cross_b, _ = await join(n2.url, "cross", "b")
    await expect(cross_a, PeerJoined)
    stop = asyncio.Event()
    local, cross = [], []
    tasks = [asyncio.create_task(c) for c in (_pump(local_a, stop), _pump(cross_a, stop),
                                              _count(local_b, local), _count(cross_b, cross))]  # fmt: skip
    await _until(lambda: len(cross) >= 10, WAIT, "cross-node audio flows")
    own_cluster.redis.stop()
    down_at = time.monotonic()
    await asyncio.sleep(1.6)
    assert await asyncio.to_thread(health, n1) == 503  # unreachable for longer than --redis-grace 1
    heard = [t for t in local if t > down_at + 0.3]
    assert len(heard) >= 30, "the call on one relay went on while Redis was away"  # 50 a second
    gap_starts = len(cross)
    own_cluster.redis.start()
    back_at = time.monotonic()
    resumed = await _until(lambda: len(cross) >= gap_starts + 5, 5.0, "cross-node audio resumed")
    assert resumed <= 2.0, f"cross-node frames resumed {resumed:.2f} s after Redis came back"
    stop.set()
    await asyncio.gather(*tasks[:2])
    client = redis.Redis(host="127.0.0.1", port=own_cluster.redis.port)
    seats = 0

    async def seated() -> None:
        nonlocal seats
        while (seats := await client.hlen("lipsynch:room:cross")) < 2:
            await asyncio.sleep(0.05)

    try:
        await asyncio.wait_for(seated(), 3.0)  # each relay seats its parties again at its next beat
    except TimeoutError:
        pytest.fail(f"{seats} of the 2 parties seated again in the empty Redis")
    finally:
        await client.aclose()
    m1 = await asyncio.to_thread(metrics, n1)
    assert m1["lipsynch_redis_outages_total"] == 1 and m1["lipsynch_redis_outage_seconds_total"] >= 1.0
    assert m1['lipsynch_drops_total{type="audio",reason="redis_down"}'] >= 10
    assert await asyncio.to_thread(health, n1) == 200
    assert time.monotonic() - back_at < 10
    for ws in (local_a, local_b, cross_a, cross_b):
        await ws.close()
    await asyncio.gather(*tasks[2:])
    assert n1.alive() and n2.alive()
    assert "Traceback" not in n1.stop() + n2.stop()


@pytest.mark.slow
async def test_a_killed_relay_s_parties_come_back_through_the_other(own_cluster):
    from lipsynch.client.call.participant import Participant, ParticipantOptions

    n1, n2 = own_cluster.nodes
    a = await asyncio.create_subprocess_exec(
        *CLI, "call", "--server", f"{n1.url},{n2.url}", "--room=failover", f"--token={token('failover')}",
        "--party", "A", "--headless", "--audio", str(CLIP), "--wait-peer", "20",
        stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    options = ParticipantOptions([n2.url, n1.url], "failover", token("failover"), party="B", idle_end=5.0)
    b = Participant(options, source=None)
    call = asyncio.create_task(b.run())
    try:
        await _until(lambda: b.receiver.stats.audio >= 25, 30, "A's audio reached B")
        joined = b.receiver.stats.peer_joined
        n1.kill()
        before = b.receiver.stats.audio
        # B is told A's relay went away, unless A is back through n2 first (it took its old seat over)
        told = await _until(lambda: b.result.peer_left is not None or b.receiver.stats.peer_joined > joined,
                            5, "B was told of A")  # fmt: skip
        if b.result.peer_left is not None:
            assert "relay went away" in b.result.peer_left
        back = await _until(lambda: b.receiver.stats.audio >= before + 25, 10, "A's audio came back")
        assert told + back < 10, (told, back)
        assert b.receiver.stats.peer_joined > joined  # A joined B again, on n2
        assert metrics(n2)["lipsynch_cluster_nodes_lost_total"] <= 1
    finally:
        if a.returncode is None:
            a.kill()
        err = (await a.communicate())[1].decode()
        call.cancel()
        await asyncio.gather(call, return_exceptions=True)
    assert "Traceback" not in err


async def test_redis_unreachable_at_start_is_one_line_and_exit_1_unless_optional(tmp_path):
    secret = secret_file(tmp_path)
    url = f"redis://127.0.0.1:{free_port()}/0"
    proc = await asyncio.create_subprocess_exec(
        *CLI, "server", "--port", "0", "--secret-file", str(secret), "--redis", url, "--quiet",
        stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    _, err = await asyncio.wait_for(proc.communicate(), WAIT)
    lines = err.decode().strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, lines
    assert lines[0].startswith(f"lipsynch: error: cannot reach Redis at {url}")
    relay = RelayProcess(url, secret, "--redis-optional")
    try:
        assert "running on its own" in relay.lines[0]
        ws, welcome = await join(relay.url, "solo", "alice")
        assert not welcome.peer_present
        await ws.close()
        assert health(relay) == 200
    finally:
        out = relay.stop()
    assert relay.proc.returncode == 0 and "Traceback" not in out


def test_the_server_says_how_to_get_the_redis_client_when_it_is_missing(tmp_path):
    argv = ["server", "--redis", "redis://127.0.0.1:1/0", "--secret-file", str(secret_file(tmp_path))]
    script = (
        "import sys; sys.modules['redis'] = None\n"
        "from lipsynch.client.cli import main\n"
        f"sys.exit(main({argv!r}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=WAIT)
    assert proc.returncode == 1
    assert "pip install '.[redis]'" in proc.stderr and "Traceback" not in proc.stderr


async def test_a_link_given_several_relays_skips_one_that_is_down(cluster):
    from lipsynch.client.call.link import Backoff, CallLink

    n1, _ = cluster.nodes
    dead = f"ws://127.0.0.1:{free_port()}/ws"
    link = CallLink([dead, n1.url], Hello("skip", token("skip"), "alice"), backoff=Backoff(seed=1))
    welcome = await asyncio.wait_for(link.connect(), WAIT)
    assert welcome.room == "skip" and link.url == n1.url
    await link.close()


async def test_a_token_revoked_in_the_shared_redis_set_is_cut_off_and_refused(cluster):
    import redis.asyncio as redis

    relay = RelayProcess(cluster.redis.url, cluster.secret, "--redis-denylist")
    client = redis.Redis.from_url(cluster.redis.url)
    try:
        revoked = mint_token(SECRET.encode(), "revoke", jti="jti-revoked-in-redis")
        a = await connect(relay.url)
        await a.send(encode(Hello("revoke", revoked, "alice")))
        assert isinstance(parse(await asyncio.wait_for(a.recv(), WAIT)), Welcome)
        b, _ = await join(cluster.nodes[1].url, "revoke", "bob")  # the peer, on another relay
        await expect(b, PeerJoined)
        await client.sadd("lipsynch:denylist", "jti-revoked-in-redis")
        await asyncio.wait_for(a.wait_closed(), WAIT)
        assert a.close_code == 4011, a.close_reason
        assert isinstance(await expect(b, PeerLeft), PeerLeft)
        again = await connect(relay.url)
        await again.send(encode(Hello("revoke", revoked, "alice")))
        await asyncio.wait_for(again.wait_closed(), WAIT)
        assert again.close_code == 4001 and "revoked" in again.close_reason
        await b.close()
    finally:
        await client.delete("lipsynch:denylist")
        await client.aclose()
        out = relay.stop()
    assert "Traceback" not in out
