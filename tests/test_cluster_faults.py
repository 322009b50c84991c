"""Faults of a relay cluster in a call: Redis restarted, a relay killed; the call and the face go on.

The cores first, without sockets: FU batches lost between nodes are held
back until the sender resynchronises, which the peer's introduction again
asks for; a party that takes its own seat over through another relay is
paired there without being told its peer left. Then the Lua claim against a
real redis-server. Then, on one real cluster for the module (a
redis-server and two `lipsynch server --redis` processes on 127.0.0.1,
`cluster_faults`): an FU stream sent by hand across a Redis restart, and one
whole call, party A a `lipsynch call` process on relay 1 sending two
LibriVox clips joined (12.4 s), party B in the test on relay 2 recording
its view, a bystander alone in a room of its own on each relay; Redis is
restarted 3 s into A's speech and relay 1 killed 7.5 s in (A has both
URLs). The bounds are what would be a bug on any machine, however busy: an
FU decoded away from where it was sent, a face that no longer follows the
voice, FUs later after the restart than before it by more than 0.15 s (a
lost batch made every later one late by what was lost, 0.25 s in a restart
measured before the fix), a call that ended by itself, anything reaching
another room.
"""

from __future__ import annotations

import asyncio
import statistics
from collections.abc import Iterator
from typing import Any

import pytest

from lipsynch.client.measurement.cluster_faults import (
    Cluster,
    ClusterFaultCall,
    cluster,
    cluster_figures,
    run_cluster_call,
)
from lipsynch.client.measurement.fault_call import FaultCall
from lipsynch.common.events import FuEvent
from lipsynch.common.fu_stream import FuStreamEncoder
from lipsynch.common.wire import FuBatch, PeerJoined, encode, parse
from lipsynch.server.cluster.protocol import FRAME, Claim, Forward, RedisLink
from lipsynch.server.core import RelayCore

from .call_bounds import drawn_enough_to_follow
from .processes import RedisProcess
from .test_call_fault_recovery import joined
from .test_cluster_core import carry, drain, join, node

FAULT_AT = 3.0
#: the mouth's correlation with the sound's envelope below which the face does not follow the voice
FOLLOWS = 0.2


def fu_batches(count: int) -> list[bytes]:
    """`count` FU batches of one stream, one FU each (the first opens with a SYNC)."""
    encoder = FuStreamEncoder()
    return [
        encode(FuBatch(tuple(encoder.encode([FuEvent("AA", 0.1 * i, seq=i, emitted_at=0.1 * i + 0.09)]))))
        for i in range(count)
    ]


# -- the cores ------------------------------------------------------------------------------------


@pytest.fixture
def across() -> tuple[dict[str, RelayCore], int, int, Claim, Claim]:
    """alice on n1, then bob on n2 in room r1, introduced to each other across the nodes."""
    nodes = {"n1": node("n1"), "n2": node("n2")}
    a, claim_a, _ = join(nodes["n1"], "r1", "alice", None)
    b, claim_b, actions = join(nodes["n2"], "r1", "bob", claim_a.member)
    carry(actions, nodes, "n2")
    drain(nodes["n1"], a)
    drain(nodes["n2"], b)
    return nodes, a, b, claim_a, claim_b


def test_lost_fu_batches_are_held_back_until_the_sender_syncs_again(across):
    nodes, a, b, claim_a, claim_b = across
    n1 = nodes["n1"]
    batches = fu_batches(4)
    carry(n1.receive(a, batches[0], 1.0), nodes, "n1")
    assert [type(m) for m in drain(nodes["n2"], b)] == [FuBatch]
    n1.fu_lost(claim_a.member.party_id)  # batch 1 never reached n2
    assert n1.receive(a, batches[2], 1.1) == []  # it would decode wrongly there: held back
    assert n1.metrics.drops[("fus", "fu_resync")] == 1
    again = n1.reachable_again("n2")  # n2 is reached again: alice is introduced to bob anew
    assert drain(n1, a) == [PeerJoined("bob", claim_b.member.party_id)]
    assert n1.reachable_again("n2") == [] and drain(n1, a) == []  # once
    assert again and not of_kind(again, Forward)
    assert n1.receive(a, batches[3], 1.2) == []  # still not a SYNC
    encoder = FuStreamEncoder()  # alice's sender restarted its stream for the "new" peer
    encoder.encode([FuEvent("AA", 0.0, seq=0)])
    encoder.reset()
    sync = encode(FuBatch(tuple(encoder.encode([FuEvent("IY", 0.5, seq=5, emitted_at=0.59)]))))
    (forward,) = n1.receive(a, sync, 1.3)
    assert forward.record[0] == FRAME and forward.record[4] == ("fus", sync)
    (forward,) = n1.receive(a, batches[3], 1.4)  # and what follows it goes as before
    assert forward.record[4] == ("fus", batches[3])


def of_kind(actions: list, kind: type) -> list:
    return [x for x in actions if isinstance(x, kind)]


def test_a_party_back_through_its_peers_relay_is_paired_there_and_the_dead_relay_tells_nothing(
    across,
):
    nodes, a, b, claim_a, claim_b = across
    n2 = nodes["n2"]
    # alice's relay n1 dies; alice comes back through n2, which took her old seat over in Redis
    a2, claim, _ = join(n2, "r1", "alice", claim_b.member)
    assert parse(claim.member.introduction) == PeerJoined("alice", claim.member.party_id)
    assert drain(n2, b) == [PeerJoined("alice", claim.member.party_id)]
    assert n2.remote_nodes() == set()  # bob's peer is here now: n1 is nobody's concern
    assert n2.node_lost("n1") == [] and drain(n2, b) == []  # so its end tells bob nothing


def test_a_seat_identity_is_the_token_and_the_name():
    from lipsynch.server.core import seat_identity

    assert seat_identity("jti-1", "alice") == seat_identity("jti-1", "alice")
    assert seat_identity("jti-1", "alice") != seat_identity("jti-1", "bob")  # one token, two parties
    assert seat_identity("jti-1", "alice") != seat_identity("jti-2", "alice")
    assert seat_identity(None, "alice") == ""


def test_a_redis_restart_between_two_beats_counts_as_an_outage_and_restarts_the_wait():
    link = RedisLink(grace=3.0, node_ttl=2.0)
    link.mark_up(0.0)
    assert link.may_judge_nodes(5.0)
    link.restarted(5.0)  # its key was gone: the other nodes' keys are too, until they beat
    assert link.up and link.outages == 1 and link.outage_seconds == 0.0
    assert not link.may_judge_nodes(6.5) and link.may_judge_nodes(7.0)


# -- the Lua claim, on a real Redis --------------------------------------------------------------


async def test_the_claim_takes_over_its_own_seat_on_a_late_node_and_nothing_else():
    import redis.asyncio as redis

    from lipsynch.server.cluster.protocol import Keys, Member
    from lipsynch.server.cluster.redis_adapter import CLAIM_LUA

    server = RedisProcess()
    client = redis.Redis(host="127.0.0.1", port=server.port)
    keys = Keys("t")
    try:
        claim = client.register_script(CLAIM_LUA)

        async def take(room: str, member: Member, suspect_below: int = 1250) -> list[Any]:
            args = [keys.node(""), member.party_id, member.value(), suspect_below, member.identity]
            return list(await claim(keys=[keys.room(room), keys.holders(room)], args=args))

        await client.set(keys.node("n1"), b"1", px=2000)
        await client.set(keys.node("n2"), b"1", px=2000)
        alice = Member("n1", "a1", b"intro-a", "id-alice")
        bob = Member("n2", "b1", b"intro-b", "id-bob")
        assert await take("r", alice) == [b"ok"]
        assert await take("r", bob) == [b"ok", b"a1", alice.value()]
        alice_again = Member("n2", "a2", b"intro-a2", "id-alice")
        assert await take("r", alice_again) == [b"full"]  # n1 beats: it may still be her
        await client.pexpire(keys.node("n1"), 1000)  # n1 has missed a beat
        eve = Member("n2", "e1", b"intro-e", "id-eve")
        assert await take("r", eve) == [b"busy"]  # not hers: try again once n1 is judged
        got = await take("r", alice_again)
        assert got == [b"ok", b"b1", bob.value(), b"taken", b"a1"]
        assert set(await client.hkeys(keys.room("r"))) == {b"b1", b"a2"}
        assert await client.hget(keys.holders("r"), "a1") is None
        nobody = Member("n3", "x1", b"intro-x", "")  # no identity never takes anything over
        await client.set(keys.node("n3"), b"1", px=2000)
        await client.pexpire(keys.node("n2"), 1000)
        assert await take("r", nobody) == [b"busy"]
    finally:
        await client.aclose()
        server.stop()


# -- on a real cluster ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """A redis-server and two relays for the module's tests (the last one kills relay 1)."""
    with cluster(tmp_path_factory.mktemp("cluster")) as c:
        yield c


#: FU n is NAMES[n % 7] and starts at `true_start(n)`: a batch lost shifts what follows in both.
NAMES = ("AA", "IY", "p", "UW", "f", "EH", "rest")


def true_start(n: int) -> float:
    return round(0.04 * n + 0.01 * (n % 2), 2)


async def test_an_fu_stream_across_a_redis_restart_decodes_at_its_true_times_again(shared):
    """A sends audio and one FU every 40 ms from relay 1 to B on relay 2, and Redis restarts: every
    FU B decodes is the one A sent, where A put it, and they flow again after the restart."""
    from websockets.asyncio.client import connect

    from lipsynch.common.fu_stream import FuStreamDecoder
    from lipsynch.common.wire import Audio, Hello, Ping, Welcome

    async def enter(url: str, room: str, name: str) -> Any:
        ws = await connect(url)
        await ws.send(encode(Hello(room, shared.token(room), name)))
        assert isinstance(parse(await ws.recv()), Welcome)
        return ws

    await asyncio.to_thread(shared.revive)  # (when the call below ran first)
    first, second = shared.relays
    a = await enter(first.url, "fus", "A")
    b = await enter(second.url, "fus", "B")
    elsewhere = await enter(second.url, "fus-elsewhere", "C")
    assert isinstance(parse(await a.recv()), PeerJoined)
    encoder, decoder = FuStreamEncoder(), FuStreamDecoder()
    decoded: list[FuEvent] = []
    reintroduced, stray = 0, []
    sent = 0

    async def send() -> None:
        nonlocal sent
        for i in range(10_000):
            await a.send(encode(Audio(i, i * 0.02, bytes(20))))
            if i % 2 == 0:
                event = FuEvent(NAMES[sent % len(NAMES)], true_start(sent), seq=sent)
                await a.send(encode(FuBatch(tuple(encoder.encode([event])))))
                sent += 1
            await asyncio.sleep(0.02)

    async def a_hears() -> None:
        nonlocal reintroduced
        async for data in a:
            if isinstance(parse(data), PeerJoined):  # its sender starts its stream again
                reintroduced += 1
                encoder.reset()

    async def b_hears() -> None:
        async for data in b:
            msg = parse(data)
            if isinstance(msg, FuBatch):
                decoded.extend(decoder.decode(msg.records))

    async def c_hears() -> None:
        async for data in elsewhere:
            stray.append(parse(data).TYPE)

    tasks = [asyncio.create_task(t()) for t in (send, a_hears, b_hears, c_hears)]
    try:
        while len(decoded) < 20:
            await asyncio.sleep(0.02)
        await asyncio.to_thread(shared.redis.stop)
        await asyncio.to_thread(shared.redis.start)
        at_restart = sent
        deadline = asyncio.get_running_loop().time() + 20
        while not any(e.seq >= at_restart + 25 for e in decoded):
            assert asyncio.get_running_loop().time() < deadline, f"no FUs after the restart: {decoded[-3:]}"
            await asyncio.sleep(0.05)
        await elsewhere.send(encode(Ping(1, {"tx": 1.0})))
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for ws in (a, b, elsewhere):
            await ws.close()
    wrong = [(e.seq, e.fu, e.start) for e in decoded
             if e.fu != NAMES[e.seq % len(NAMES)] or abs(e.start - true_start(e.seq)) > 1e-6]  # fmt: skip
    assert not wrong, f"FUs decoded away from their times: {wrong[:5]}"
    assert reintroduced >= 1  # a batch was lost (Redis was away): A was asked to start again
    assert stray == []


# -- a whole call: Redis restarted 3 s into A's speech, relay 1 killed 7.5 s in ----------------------

RESTART_AT, KILL_AT = 3.0, 7.5


@pytest.fixture(scope="module")
def faulted(shared: Cluster, tmp_path_factory: pytest.TempPathFactory) -> ClusterFaultCall:
    """The call, once for the tests that read it (it kills relay 1: the module's last)."""
    out = tmp_path_factory.mktemp("call")
    faults = [("redis-restart", RESTART_AT), ("relay-kill", KILL_AT)]

    async def run() -> ClusterFaultCall:
        row = await run_cluster_call(faults, joined(out / "s.wav"), out, size=(320, 240), running=shared)
        await asyncio.sleep(0.2)  # the subprocesses' pipes close before the loop does
        return row

    return asyncio.run(run())


@pytest.fixture(scope="module")
def figures(faulted: ClusterFaultCall) -> dict[str, Any]:
    """The call's figures around the restart (the MP4 scanned once)."""
    faulted.call.options.nominal = faulted.window(0)
    return cluster_figures(faulted)


def window_correlations(row: ClusterFaultCall, figures: dict[str, Any], a: float, b: float) -> list[float]:
    """The correlations of the mouth with the sound's envelope in the 1 s windows (each at its own
    best lag) that lie between a and b on the plan's clock, windows with speech only."""
    call = row.call
    assert call.t0 is not None
    shift = call.origin - call.t0  # the plan's clock to the MP4's
    return [c for t, c in figures["windows"] if c is not None and a + shift <= t and t + 1.0 <= b + shift]


def audio_between(call: FaultCall, a: float, b: float) -> float:
    """Seconds of A's audio B played between `a` and `b` (the plan's clock)."""
    return sum(0.02 for at, kind, _, _ in call.frames if kind == "audio" and a <= at - call.origin < b)


@pytest.mark.slow
def test_after_a_redis_restart_the_face_follows_the_voice_again_and_nothing_crosses_rooms(faulted, figures):
    call = faulted.call
    start, back = faulted.window(0)
    kill, _ = faulted.window(1)
    summary = {k: figures[k] for k in ("mouth_corr_before", "mouth_corr_after", "face_follows_after_s",
                                       "late_fu_share", "longest_gap_ms", "ended_by")}  # fmt: skip
    assert faulted.faults[0].back is not None, "Redis did not come back"
    assert audio_between(call, back, kill) > 0.5 * (kill - back), summary  # the sound went on
    assert figures["played_twice"] == 0
    # the mouth follows the sound again after the restart, until the kill (a frozen face scores about 0),
    # where B drew enough frames to follow a voice (call_bounds.py)
    following = window_correlations(faulted, figures, back, kill)
    assert len(following) >= 10, (summary, following)
    if drawn_enough_to_follow(call.report["display_fps"]):
        assert figures["face_follows_after_s"] is not None, summary
        assert statistics.median(following) > FOLLOWS, (summary, following)
    # FUs on time again: after a lost batch every later FU used to be decoded late by what was lost
    before, again = faulted.fu_lateness(0.0, start), faulted.fu_lateness(back + 1.0, kill)
    assert len(before) >= 10 and len(again) >= 10, (len(before), len(again))
    assert statistics.median(again) < statistics.median(before) + 0.15, (
        statistics.median(before), statistics.median(again))  # fmt: skip
    assert figures["bystanders_welcomed"] == 2
    assert figures["reached_another_room"] == 0, figures["reached_types"]


@pytest.mark.slow
def test_after_a_relay_is_killed_its_party_comes_back_through_the_other_and_the_call_goes_on(
    faulted, figures
):
    call = faulted.call
    kill = faulted.faults[1]
    assert kill.back is not None, f"A never joined B again: {call.sender_stderr[-600:]}"
    following = window_correlations(faulted, figures, kill.back, 1e9)
    assert len(following) >= 10, following
    if drawn_enough_to_follow(call.report["display_fps"]):  # the face too, where B drew enough to follow
        assert statistics.median(following) > FOLLOWS, following
    assert call.ended_by in ("peer left", "peer stream ended")  # after A's end (B never gave up)
    # A's speech through relay 2 (what A said while it reconnected is lost: it was not sent)
    assert audio_between(call, kill.back, 1e9) > 0.5
    assert call.reconnects == 0  # B's own link never dropped
    assert sum(len(b.received) for b in faulted.bystanders) == 0
