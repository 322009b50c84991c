"""Relay nodes of a cluster without sockets: claims, records between two cores, liveness, batches.

Two `RelayCore`s stand for two nodes; the test carries each `Forward` from
one to the other's `remote_record` and hands each `Claim` the outcome Redis
would give (the Lua claim itself runs against a real Redis in test_cluster.py).
"""

from __future__ import annotations

import msgpack
import pytest

from lipsynch.common.errors import MalformedMessage
from lipsynch.common.wire import (
    SERVER_RX_PING,
    Audio,
    Bye,
    Hello,
    PeerJoined,
    PeerLeft,
    Ping,
    Welcome,
    encode,
    parse,
)
from lipsynch.server import close_codes
from lipsynch.server.auth.tokens import mint_token
from lipsynch.server.cluster.protocol import (
    FRAME,
    JOINED,
    LEFT,
    Claim,
    Forward,
    Granted,
    Member,
    RedisLink,
    Release,
    RoomBusy,
    RoomFull,
    Unavailable,
    decode_batch,
    encode_batch,
)
from lipsynch.server.config import ServerConfig
from lipsynch.server.core import Close, RelayCore

SECRET = b"0123456789abcdef0123456789abcdef"


def node(name: str) -> RelayCore:
    return RelayCore(ServerConfig(secret=SECRET), wall_clock=lambda: 1_800_000_000.0, node=name)


def hello(room: str, party: str) -> bytes:
    return encode(Hello(room, mint_token(SECRET, room), party))


def drain(core: RelayCore, conn: int) -> list:
    queue = core.parties[conn].queue
    out = []
    while (frame := queue.pop()) is not None:
        out.append(parse(frame.data))
    return out


def of(actions: list, kind: type) -> list:
    return [a for a in actions if isinstance(a, kind)]


def carry(actions: list, nodes: dict[str, RelayCore], sender: str) -> list:
    """Deliver every Forward to its node, as the subscribe task would; returns what that caused."""
    caused = []
    for action in of(actions, Forward):
        caused += nodes[action.node].remote_record(sender, action.record, 1.0)
    return caused


def join(core: RelayCore, room: str, party: str, peer: Member | None) -> tuple[int, Claim, list]:
    conn, _ = core.connect(0.0)
    (claim,) = core.receive(conn, hello(room, party), 0.0)
    assert isinstance(claim, Claim) and claim.room == room and claim.member.node == core.node
    return conn, claim, core.claimed(claim, Granted(peer))


@pytest.fixture
def call() -> tuple[dict[str, RelayCore], int, int, Claim, Claim]:
    """alice on n1, then bob on n2 in room r1, introduced to each other across the nodes."""
    nodes = {"n1": node("n1"), "n2": node("n2")}
    a, claim_a, _ = join(nodes["n1"], "r1", "alice", None)
    assert drain(nodes["n1"], a) == [Welcome(claim_a.member.party_id, "r1", False)]
    b, claim_b, actions = join(nodes["n2"], "r1", "bob", claim_a.member)
    welcome, joined = drain(nodes["n2"], b)
    assert welcome == Welcome(claim_b.member.party_id, "r1", True)
    assert joined == PeerJoined("alice", claim_a.member.party_id)
    carry(actions, nodes, "n2")
    assert drain(nodes["n1"], a) == [PeerJoined("bob", claim_b.member.party_id)]
    return nodes, a, b, claim_a, claim_b


def test_a_hello_claims_a_seat_and_frames_before_the_answer_are_dropped():
    core = node("n1")
    conn, _ = core.connect(0.0)
    (claim,) = core.receive(conn, hello("r1", "alice"), 0.0)
    assert isinstance(claim, Claim)
    assert parse(claim.member.introduction) == PeerJoined("alice", claim.member.party_id)
    assert core.receive(conn, encode(Audio(0, 0.0, b"x")), 0.1) == []
    assert core.metrics.drops[("audio", "joining")] == 1
    core.claimed(claim, Granted(None))
    assert drain(core, conn) == [Welcome(claim.member.party_id, "r1", False)]


def test_a_peers_join_that_overtakes_the_answer_to_the_own_claim_is_kept_until_seated():
    # alice's seat is taken in Redis first, but its answer reaches n1 after bob's node, told of
    # alice by its own answer, has introduced bob through Redis.
    nodes = {"n1": node("n1"), "n2": node("n2")}
    a, _ = nodes["n1"].connect(0.0)
    (claim_a,) = nodes["n1"].receive(a, hello("r1", "alice"), 0.0)
    b, claim_b, actions = join(nodes["n2"], "r1", "bob", claim_a.member)
    assert carry(actions, nodes, "n2") == []  # held: alice is still claiming
    assert nodes["n1"].metrics.cluster.misaddressed == 0
    nodes["n1"].claimed(claim_a, Granted(None))
    assert drain(nodes["n1"], a) == [Welcome(claim_a.member.party_id, "r1", False),
                                     PeerJoined("bob", claim_b.member.party_id)]  # fmt: skip
    audio = encode(Audio(1, 0.02, b"opus"))
    carry(nodes["n1"].receive(a, audio, 1.0), nodes, "n1")
    drain(nodes["n2"], b)  # (its welcome and alice's introduction)
    carry(nodes["n2"].receive(b, audio, 1.0), nodes, "n2")
    assert nodes["n1"].parties[a].queue.pop().data == audio


def test_frames_cross_nodes_byte_for_byte_and_probes_carry_the_senders_stamp(call):
    nodes, a, b, claim_a, claim_b = call
    audio = encode(Audio(7, 0.14, b"opus"))
    actions = nodes["n1"].receive(a, audio, 2.0)
    (forward,) = actions
    assert forward.node == "n2" and forward.record[0] == FRAME
    carry(actions, nodes, "n1")
    assert nodes["n2"].parties[b].queue.pop().data == audio
    ping = nodes["n1"].receive(a, encode(Ping(1, {"tx": 5.0})), 2.0)
    carry(ping, nodes, "n1")
    (probe,) = drain(nodes["n2"], b)
    assert probe.stamps == {"tx": 5.0, SERVER_RX_PING: 1_800_000_000.0}


def test_records_reach_only_the_senders_peer_in_the_senders_room(call):
    nodes, a, b, claim_a, claim_b = call
    n2 = nodes["n2"]
    # carol and dave share room r2 on the same two nodes
    c, claim_c, _ = join(nodes["n1"], "r2", "carol", None)
    d, _, actions = join(n2, "r2", "dave", claim_c.member)
    carry(actions, nodes, "n2")
    drain(n2, d)
    frame = (FRAME, "r1", claim_b.member.party_id, claim_a.member.party_id, ("audio", b"\x91"))
    wrong = [
        (FRAME, "r2", claim_b.member.party_id, claim_a.member.party_id, ("audio", b"\x91")),  # other room
        (FRAME, "r1", claim_b.member.party_id, claim_c.member.party_id, ("audio", b"\x91")),  # not the peer
        (FRAME, "r2", d, claim_a.member.party_id, ("audio", b"\x91")),  # a conn id is no address
        (LEFT, "r1", claim_b.member.party_id, claim_c.member.party_id, "bye"),
    ]
    for record in wrong:
        assert n2.remote_record("n1", record, 1.0) == []
    assert n2.remote_record("n3", frame, 1.0) == []  # right names, wrong node
    assert n2.metrics.cluster.misaddressed == len(wrong) + 1
    assert drain(n2, b) == [] and drain(n2, d) == []
    n2.remote_record("n1", frame, 1.0)
    assert n2.parties[b].queue.pop().data == b"\x91"


def test_a_leave_releases_the_seat_and_tells_the_peer_on_the_other_node(call):
    nodes, a, b, claim_a, claim_b = call
    actions = nodes["n2"].receive(b, encode(Bye("done")), 3.0)
    assert Release("r1", claim_b.member.party_id) in actions
    assert any(isinstance(x, Close) and x.code == close_codes.NORMAL for x in actions)
    carry(actions, nodes, "n2")
    assert drain(nodes["n1"], a) == [PeerLeft("peer said bye: done")]
    assert nodes["n1"].receive(a, encode(Audio(0, 0.0, b"x")), 3.0) == []  # nobody to send to now
    assert nodes["n1"].metrics.drops[("audio", "no_peer")] == 1


def test_a_lost_node_frees_its_parties_seats_and_tells_their_peers(call):
    nodes, a, b, claim_a, claim_b = call
    assert nodes["n1"].remote_nodes() == {"n2"}
    actions = nodes["n1"].node_lost("n2")
    assert Release("r1", claim_b.member.party_id) in actions
    assert drain(nodes["n1"], a) == [PeerLeft("peer disconnected (its relay went away)")]
    assert nodes["n1"].remote_nodes() == set()
    # bob comes back through n1: a local call now
    b2, claim, _ = join(nodes["n1"], "r1", "bob", claim_a.member)
    assert drain(nodes["n1"], b2)[1] == PeerJoined("alice", claim_a.member.party_id)
    assert drain(nodes["n1"], a) == [PeerJoined("bob", claim.member.party_id)]


def test_refused_claims_close_with_the_reason_and_a_claim_outlived_is_released():
    core = node("n1")
    for outcome, code in ((RoomFull(), close_codes.ROOM_FULL), (RoomBusy(), close_codes.TRY_AGAIN_LATER),
                          (Unavailable("Redis is unreachable"), close_codes.TRY_AGAIN_LATER)):  # fmt: skip
        conn, _ = core.connect(0.0)
        (claim,) = core.receive(conn, hello("r1", "eve"), 0.0)
        (close,) = of(core.claimed(claim, outcome), Close)
        assert close.conn_id == conn and close.code == code
    conn, _ = core.connect(0.0)
    (claim,) = core.receive(conn, hello("r1", "gone"), 0.0)
    core.disconnect(conn, 1006, "")
    assert core.claimed(claim, Granted(None)) == [Release("r1", claim.member.party_id)]
    assert core.by_party_id == {} and core.rooms == {}


def test_shutdown_tells_remote_peers_and_releases_seats(call):
    nodes, a, b, claim_a, claim_b = call
    actions = nodes["n1"].shutdown("maintenance")
    assert Release("r1", claim_a.member.party_id) in actions
    carry(actions, nodes, "n1")
    assert drain(nodes["n2"], b) == [PeerLeft("peer's relay stopped: maintenance")]


def test_batches_round_trip_and_bad_ones_are_refused():
    records = [
        (FRAME, "r1", "to1", "from1", ("audio", b"\x93\x11\x00")),
        (JOINED, "r1", "to1", "from1", encode(PeerJoined("bob", "from1"))),
        (LEFT, "r1", "to1", "from1", "peer left"),
    ]
    assert decode_batch(encode_batch("n1", 12.5, records)) == ("n1", 12.5, records)
    bad = [b"\xc1", msgpack.packb([1, 2]), msgpack.packb(["n1", "x", []]),
           msgpack.packb(["n1", 1.0, [[9, "r", "a", "b", "c"]]]),
           msgpack.packb(["n1", 1.0, [[1, "r", "a", "b", "audio", "not bytes"]]]),
           msgpack.packb(["n1", 1.0, [[3, "", "a", "b", "reason"]]])]  # fmt: skip
    for data in bad:
        with pytest.raises(MalformedMessage):
            decode_batch(data)
    member = Member("n1", "p1", b"\x82 with a space")
    assert Member.from_value("p1", member.value()) == member


def test_the_redis_link_counts_outages_and_judges_nodes_only_after_a_ttl_up():
    link = RedisLink(grace=3.0, node_ttl=2.0)
    assert link.mark_up(0.0) and not link.mark_up(0.5)
    assert not link.may_judge_nodes(1.0) and link.may_judge_nodes(2.0)
    assert link.mark_down(10.0) and not link.mark_down(10.5)
    assert link.healthy(12.9) and not link.healthy(13.1)
    assert link.outage_total(11.0) == pytest.approx(1.0)
    assert link.mark_up(14.0) and link.outages == 1 and link.outage_seconds == pytest.approx(4.0)
    assert not link.may_judge_nodes(15.0) and link.may_judge_nodes(16.0)
