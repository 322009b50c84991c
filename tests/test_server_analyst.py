"""Analysts in the relay's core: pairing, audio copies, FUs delivered for the served party."""

from __future__ import annotations

from lipsynch.common.wire import Audio, FuBatch, Hello, PeerJoined, PeerLeft, Ping, Welcome, encode, parse
from lipsynch.server import close_codes
from lipsynch.server.auth.tokens import mint_token
from lipsynch.server.config import ServerConfig
from lipsynch.server.core import ANALYST, WANTS_ANALYST, Close, RelayCore

SECRET = b"0123456789abcdef0123456789abcdef"


def make_core() -> RelayCore:
    return RelayCore(ServerConfig(secret=SECRET))


def join(core: RelayCore, party: str, caps: tuple[str, ...] = (), room: str = "r1") -> int:
    conn, _ = core.connect(0.0)
    core.receive(conn, encode(Hello(room, mint_token(SECRET, room), party, capabilities=caps)), 0.0)
    return conn


def drain(core: RelayCore, conn: int) -> list:
    queue = core.parties[conn].queue
    out = []
    while (frame := queue.pop()) is not None:
        out.append(parse(frame.data))
    return out


def test_an_analyst_serves_the_party_that_wants_one_and_speaks_for_it() -> None:
    core = make_core()
    analyst = join(core, "analyst", (ANALYST,))
    assert [type(m) for m in drain(core, analyst)] == [Welcome]
    browser = join(core, "tab", (WANTS_ANALYST,))
    python = join(core, "py")
    paired = drain(core, analyst)
    assert [type(m) for m in paired] == [PeerJoined, PeerJoined]  # paired, then the party's peer joined
    assert paired[0].party == "tab" and paired[1].party == "py"
    drain(core, browser), drain(core, python)

    audio = encode(Audio(3, 0.06, b"\x01\x02"))
    core.receive(browser, audio, 1.0)
    assert [m.seq for m in drain(core, python)] == [3]
    assert [m.seq for m in drain(core, analyst)] == [3]  # a copy for the analysis

    fus = encode(FuBatch((96, 0, 0, 5, 3, 4)))
    core.receive(analyst, fus, 1.1)
    assert [m.records for m in drain(core, python)] == [(96, 0, 0, 5, 3, 4)]
    assert drain(core, browser) == []  # the served party does not get its own FUs back

    core.receive(python, encode(Audio(1, 0.02, b"\x03")), 1.2)
    assert [m.seq for m in drain(core, browser)] == [1]
    assert drain(core, analyst) == []  # the Python party analyses itself

    core.receive(analyst, encode(Ping(1, {"seq": 0.0})), 1.3)
    assert drain(core, python) == [] and drain(core, browser) == []


def test_analysts_do_not_take_the_rooms_two_places_but_are_limited() -> None:
    core = make_core()
    a1 = join(core, "analyst", (ANALYST,))
    a2 = join(core, "analyst", (ANALYST,))
    conn, _ = core.connect(0.0)
    third = Hello("r1", mint_token(SECRET, "r1"), "x", capabilities=(ANALYST,))
    actions = core.receive(conn, encode(third), 0.0)
    assert [c.code for c in actions if isinstance(c, Close)] == [close_codes.ROOM_FULL]
    join(core, "tab", (WANTS_ANALYST,))
    join(core, "tab2", (WANTS_ANALYST,))
    assert len(core.rooms["r1"].parties) == 2
    assert {core.parties[a1].serves is not None, core.parties[a2].serves is not None} == {True}


def test_when_the_party_leaves_its_analyst_is_told_and_serves_the_next() -> None:
    core = make_core()
    analyst = join(core, "analyst", (ANALYST,))
    tab = join(core, "tab", (WANTS_ANALYST,))
    drain(core, analyst)
    core.disconnect(tab, 1000, "bye")
    assert [type(m) for m in drain(core, analyst)] == [PeerLeft]
    assert "r1" in core.rooms  # the waiting analyst keeps the room
    join(core, "tab again", (WANTS_ANALYST,))
    assert [m.party for m in drain(core, analyst)] == ["tab again"]
    core.disconnect(analyst, 1000, "bye")
    tab2 = next(p for p in core.parties.values() if p.hello and p.hello.party == "tab again")
    assert tab2.analyst is None
    core.disconnect(tab2.conn_id, 1000, "bye")
    assert core.rooms == {}
