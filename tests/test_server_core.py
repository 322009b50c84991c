"""The relay's logic without sockets: RelayCore, SendQueue, TokenBucket, metrics (tokens: test_tokens.py)."""

from __future__ import annotations

import pytest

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
from lipsynch.server import close_codes
from lipsynch.server.auth.tokens import mint_token
from lipsynch.server.config import ServerConfig
from lipsynch.server.core import Close, RelayCore, Wake
from lipsynch.server.rate_limit import RateLimiter, TokenBucket, Verdict
from lipsynch.server.send_queue import QueuedFrame, SendQueue

SECRET = b"0123456789abcdef0123456789abcdef"


class FakeWall:
    def __init__(self) -> None:
        self.now = 1_800_000_000.0

    def __call__(self) -> float:
        return self.now


def make_core(**overrides) -> tuple[RelayCore, FakeWall]:
    wall = FakeWall()
    return RelayCore(ServerConfig(secret=SECRET, **overrides), wall_clock=wall), wall


def drain(core: RelayCore, conn: int) -> list:
    queue = core.parties[conn].queue
    out = []
    while (frame := queue.pop()) is not None:
        out.append(parse(frame.data))
    return out


def hello(room: str = "r1", party: str = "alice", token: str | None = None) -> bytes:
    return encode(Hello(room, token if token is not None else mint_token(SECRET, room), party))


def closes(actions) -> list[Close]:
    return [a for a in actions if isinstance(a, Close)]


def call(core: RelayCore, now: float = 0.0) -> tuple[int, int]:
    a, _ = core.connect(now)
    b, _ = core.connect(now)
    core.receive(a, hello(party="alice"), now)
    core.receive(b, hello(party="bob"), now)
    drain(core, a)
    drain(core, b)
    return a, b


def test_two_parties_meet_and_relay():
    core, _ = make_core()
    a, _ = core.connect(0.0)
    b, _ = core.connect(0.0)
    assert core.receive(a, hello(party="alice"), 0.1) == [Wake(a)]
    (welcome,) = drain(core, a)
    assert isinstance(welcome, Welcome) and not welcome.peer_present and welcome.room == "r1"
    core.receive(b, hello(party="bob"), 0.2)
    welcome_b, joined_b = drain(core, b)
    assert isinstance(welcome_b, Welcome) and welcome_b.peer_present
    assert joined_b == PeerJoined("alice", welcome.party_id)
    assert drain(core, a) == [PeerJoined("bob", welcome_b.party_id)]
    frame = encode(Fu(1, 0, "AA", 0.5))
    assert core.receive(a, frame, 0.3) == [Wake(b)]
    queued = core.parties[b].queue.pop()
    assert queued is not None and queued.data == frame and queued.received == 0.3
    assert core.metrics.messages_in["fu"] == 1 and core.metrics.calls_total == 1


def test_probes_get_the_server_receive_time():
    core, wall = make_core()
    a, b = call(core)
    wall.now = 1_800_000_123.25
    core.receive(a, encode(Ping(9, {"a_tx": 1.0})), 1.0)
    assert drain(core, b) == [Ping(9, {"a_tx": 1.0, SERVER_RX_PING: 1_800_000_123.25})]
    wall.now += 0.01
    core.receive(b, encode(Pong(9, {"a_tx": 1.0, "b_rx": 2.0})), 1.0)
    (pong,) = drain(core, a)
    assert pong.stamps[SERVER_RX_PONG] == pytest.approx(1_800_000_123.26)


def test_messages_without_a_peer_are_dropped_and_counted():
    core, _ = make_core()
    a, _ = core.connect(0.0)
    core.receive(a, hello(), 0.0)
    assert core.receive(a, encode(Audio(0, 0.0, b"x")), 0.1) == []
    assert core.metrics.drops[("audio", "no_peer")] == 1


@pytest.mark.parametrize(
    "first, code",
    [
        (hello(token="A" * 43), close_codes.BAD_TOKEN),
        (hello(room="r2", token=mint_token(SECRET, "r1")), close_codes.BAD_TOKEN),
        (encode(Audio(0, 0.0, b"")), close_codes.BAD_MESSAGE),
        (b"\x92\x01\x02", close_codes.BAD_MESSAGE),
        ("a text frame", close_codes.BAD_MESSAGE),
        (b"\x82\xa1v\x07\xa1t\xa5hello", close_codes.UNSUPPORTED_VERSION),
    ],
)
def test_a_bad_first_message_is_refused(first, code):
    core, _ = make_core()
    conn, _ = core.connect(0.0)
    (close,) = closes(core.receive(conn, first, 0.0))
    assert close.code == code and close.reason
    assert core.rooms == {}
    # Nothing more is heard from a closing connection.
    assert core.receive(conn, hello(), 0.1) == []


def test_a_third_party_is_refused_and_the_call_goes_on():
    core, _ = make_core()
    a, b = call(core)
    c, _ = core.connect(1.0)
    (close,) = closes(core.receive(c, hello(party="carol"), 1.0))
    assert close.code == close_codes.ROOM_FULL and "r1" in close.reason
    assert core.receive(a, encode(Bye("x")), 1.1)[0] == Close(a, close_codes.NORMAL, "bye: x")
    assert drain(core, b) == [PeerLeft("peer said bye: x")]


def test_disconnect_tells_the_peer_and_frees_the_room():
    core, _ = make_core()
    a, b = call(core)
    core.disconnect(a, 1006, "")
    (left,) = drain(core, b)
    assert isinstance(left, PeerLeft) and "disconnected" in left.reason and "1006" in left.reason
    c, _ = core.connect(2.0)
    core.receive(c, hello(party="carol"), 2.0)
    assert drain(core, c)[0] == Welcome(core.parties[c].party_id, "r1", True)
    core.disconnect(b, 1000, "")
    core.disconnect(c, 1000, "")
    assert core.rooms == {} and core.metrics.connections_open == 0 and core.metrics.parties_joined == 0


def test_server_only_messages_and_a_second_hello_are_refused():
    core, _ = make_core()
    for msg in (Welcome("x", "r1", True), Error(4000, "x"), PeerLeft("x")):
        a, b = call(core)
        (close,) = closes(core.receive(a, encode(msg), 1.0))
        assert close.code == close_codes.BAD_MESSAGE and msg.TYPE in close.reason
        core.disconnect(a, 4400, "")
        core.disconnect(b, 1000, "")
    a, _ = call(core)
    assert closes(core.receive(a, hello(), 1.0))[0].code == close_codes.BAD_MESSAGE


def test_hello_and_idle_timeouts():
    core, _ = make_core(hello_timeout=0.2, idle_timeout=1.0)
    silent, _ = core.connect(0.0)
    a, b = call(core, now=0.0)
    assert core.expire(0.19) == []
    (close,) = closes(core.expire(0.2))
    assert close == Close(silent, close_codes.HELLO_TIMEOUT, "no hello within 0.2 s")
    core.receive(a, encode(Fu(1, 0, "AA", 0.0)), 0.9)
    idle = closes(core.expire(1.0))
    assert [c.conn_id for c in idle] == [b] and idle[0].code == close_codes.IDLE_TIMEOUT
    assert any(isinstance(m, PeerLeft) for m in drain(core, a))


def test_a_keepalive_pong_keeps_a_quiet_party():
    core, _ = make_core(idle_timeout=1.0)
    a, b = call(core, now=0.0)
    core.touch(b, 0.9)  # b only answers the server's pings
    core.receive(a, encode(Fu(1, 0, "AA", 0.0)), 0.9)
    assert closes(core.expire(1.5)) == []
    assert [c.conn_id for c in closes(core.expire(2.0))] == [a, b]


def test_a_flood_is_dropped_then_closed():
    core, _ = make_core(rate_messages=100.0, rate_burst_messages=20.0)
    a, b = call(core)
    frame = encode(Audio(0, 0.0, b"x" * 10))
    verdicts = [core.receive(a, frame, 1.0) for _ in range(60)]
    delivered = sum(1 for v in verdicts if v == [Wake(b)])
    assert 15 <= delivered <= 20
    assert core.metrics.drops[("any", "rate_limited")] >= 10
    closed_at = [k for k, v in enumerate(verdicts) if closes(v)]
    assert len(closed_at) == 1 and 35 <= closed_at[0] <= 45
    expected = Close(a, close_codes.RATE_LIMITED, "message rate limit exceeded")
    assert closes(verdicts[closed_at[0]]) == [expected]
    assert all(v == [] for v in verdicts[closed_at[0] + 1 :])


def test_a_paced_sender_is_never_limited():
    core, _ = make_core(rate_messages=100.0, rate_burst_messages=20.0)
    a, b = call(core)
    for k in range(1000):
        assert core.receive(a, encode(Audio(k, k * 0.02, b"x" * 60)), 1.0 + k * 0.011) == [Wake(b)]
        core.parties[b].queue.pop()


def test_a_slow_receiver_loses_audio_first_then_is_closed():
    core, _ = make_core(send_queue_messages=8)
    a, b = call(core)
    for k in range(20):
        core.receive(a, encode(Audio(k, k * 0.02, b"x" * 40)), 1.0)
        if k % 5 == 0:
            core.receive(a, encode(Fu(k, 0, "AA", k * 0.02)), 1.0)
    got = drain(core, b)
    fus = [m.seq for m in got if isinstance(m, Fu)]
    audio = [m.seq for m in got if isinstance(m, Audio)]
    assert fus == [0, 5, 10, 15] and len(got) == 8
    assert audio == [16, 17, 18, 19]  # the newest audio survives
    assert core.metrics.drops[("audio", "queue_full")] == 16
    for k in range(9):  # the queue holds 8
        actions = core.receive(a, encode(Expr(k, "smile", ((1.0, 0.5),))), 1.0)
    assert closes(actions) == [Close(b, close_codes.SLOW_RECEIVER, closes(actions)[0].reason)]
    assert any(isinstance(m, PeerLeft) and "4009" in m.reason for m in drain(core, a))


def test_shutdown_closes_everyone_with_the_reason():
    core, _ = make_core()
    a, b = call(core)
    lone, _ = core.connect(0.0)
    actions = core.shutdown("maintenance")
    assert sorted(actions, key=lambda c: c.conn_id) == [
        Close(c, close_codes.GOING_AWAY, "maintenance") for c in sorted((a, b, lone))
    ]
    assert core.rooms == {}


def test_send_queue_bounds_bytes_too():
    queue = SendQueue(max_messages=100, max_bytes=100)
    assert queue.put(QueuedFrame("audio", b"a" * 60, 0.0)).dropped == []
    result = queue.put(QueuedFrame("audio", b"b" * 60, 0.0))
    assert [f.data[:1] for f in result.dropped] == [b"a"] and queue.bytes == 60
    result = queue.put(QueuedFrame("fu", b"f" * 60, 0.0))
    assert [f.data[:1] for f in result.dropped] == [b"b"] and not result.overflow
    assert queue.put(QueuedFrame("audio", b"c" * 50, 0.0)).dropped[0].data[:1] == b"c"
    assert queue.put(QueuedFrame("expr", b"e" * 60, 0.0)).overflow
    assert queue.put(QueuedFrame("fu", b"x" * 101, 0.0)).dropped[0].data[:1] == b"x"


def test_token_bucket_refills_at_its_rate():
    bucket = TokenBucket(rate=10.0, burst=5.0, now=0.0)
    assert [bucket.take(1, 0.0) for _ in range(5)] == [Verdict.ALLOW] * 5
    assert bucket.take(1, 0.0) is Verdict.DROP
    assert bucket.take(1, 0.25) is Verdict.ALLOW  # 2.5 tokens back, minus the debt of 1
    verdicts = [bucket.take(1, 0.25) for _ in range(8)]
    assert Verdict.CLOSE in verdicts


def test_rate_limiter_counts_frames_and_bytes():
    by_count = RateLimiter(rate=10.0, burst=3.0, byte_rate=1e9, byte_burst=1e9, now=0.0)
    assert [by_count.take(10, 0.0) for _ in range(4)][-2:] == [Verdict.ALLOW, Verdict.DROP]
    by_size = RateLimiter(rate=1e9, burst=1e9, byte_rate=1000.0, byte_burst=1000.0, now=0.0)
    assert by_size.take(600, 0.0) is Verdict.ALLOW
    assert by_size.take(600, 0.0) is Verdict.DROP  # 400 bytes of credit left
    assert by_size.take(600, 1.0) is Verdict.ALLOW  # refilled to the burst, less the debt
    assert by_size.take(5000, 1.0) is Verdict.CLOSE  # more than a whole burst in debt


def test_a_byte_flood_is_limited_like_a_message_flood():
    core, _ = make_core(rate_bytes=10_000.0, rate_burst_bytes=4_000.0)
    a, b = call(core)
    frame = encode(Audio(0, 0.0, bytes(1000)))
    verdicts = [core.receive(a, frame, 1.0) for _ in range(12)]
    assert sum(1 for v in verdicts if v == [Wake(b)]) == 3
    (close,) = [c for v in verdicts for c in closes(v)]
    assert close.code == close_codes.RATE_LIMITED


def test_metrics_render_prometheus_text():
    core, _ = make_core()
    a, b = call(core)
    core.receive(a, encode(Audio(0, 0.0, b"x")), 1.0)
    core.metrics.relay_latency.observe(0.0003)
    core.metrics.relay_latency.observe(0.02)
    text = core.metrics.render()
    assert 'lipsynch_messages_received_total{type="audio"} 1' in text
    assert "lipsynch_rooms_open 1" in text
    assert 'lipsynch_relay_latency_seconds_bucket{le="0.0005"} 1' in text
    assert 'lipsynch_relay_latency_seconds_bucket{le="+Inf"} 2' in text
    assert core.metrics.relay_latency.quantile(0.5) == 0.0005
    for line in text.splitlines():
        assert line.startswith("#") or line.startswith("lipsynch_"), line
