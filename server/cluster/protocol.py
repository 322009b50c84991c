"""What relay nodes sharing one Redis say to each other, and when a node counts as gone; no I/O.

Several relay processes (nodes) share their rooms through Redis
(`redis_adapter.RedisCluster` is the asyncio adapter). This module is the
part that needs no socket:

- **Keys.** ``PREFIX:node:ID`` exists while node ID beats (it is set with a
  time to live every heartbeat); ``PREFIX:room:NAME`` is a hash, party id ->
  `Member` value (the party's node and the `PeerJoined` that introduces it);
  ``PREFIX:who:NAME`` beside it, party id -> who holds the seat (a hash of
  the token's id and the party's name); ``PREFIX:to:ID`` is node ID's
  pub/sub channel.
- **Channels per node, not per room.** Each node subscribes to one channel,
  its own, once: joining or leaving a room costs no SUBSCRIBE, a node
  never receives its own frames back, and a publish reaches exactly the one
  node that has the receiver. Records name the room and both parties, and
  the receiving core checks them against its own state (see
  `RelayCore.remote_record`), so a frame can only reach the party that is
  the sender's peer in the sender's room.
- **Batches.** What a node sends another within one event-loop turn (at
  most 0.5 ms of a long one) travels as one PUBLISH:
  ``[from_node, sent_wall, [record, ...]]`` in msgpack. A record is
  ``[code, room, to_party, from_party, payload]``: a relayed frame (payload:
  the frame's bytes as the sender's node validated them, and its message
  type), a join (the joiner's `PeerJoined`), or a leave (the reason).
- **Liveness** (`RedisLink`): whether Redis answers, since when, and the
  outages counted; a node may only declare another node dead once its own
  link has been up for a whole node time-to-live (after Redis restarts, the
  other nodes need a heartbeat to set their keys again). A restart between
  two beats drops no connection the heartbeat sees (redis-py reconnects
  quietly): the node finds it by its own key being gone (`restarted`).
- **Lost frames.** Cross-node frames are fire-and-forget: dropped while
  Redis is away, and lost when a PUBLISH reaches no subscriber (the other
  node has not subscribed again yet). Audio lost is concealed, but the FU
  stream is delta-coded, so after a lost FU batch every later one decodes
  wrongly (late, misplaced FUs: a face that no longer follows the voice).
  The sender's node therefore holds back that party's FU batches until one
  opens with a SYNC, and once the other node is reached again introduces
  the peer to the party anew (`peer_joined`), which makes its sender
  resynchronise (see `RelayCore.fu_lost`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final, Literal

import msgpack

from lipsynch.common.errors import MalformedMessage

DEFAULT_PREFIX = "lipsynch"
#: Record codes.
FRAME: Final = 1
JOINED: Final = 2
LEFT: Final = 3
_CODES = frozenset({FRAME, JOINED, LEFT})
#: The longest room name or party id a record may carry (the wire limits are far below).
_MAX_NAME = 256
MAX_BATCH_RECORDS = 100_000

#: [code, room, to_party, from_party, payload]; the payload by code: a relayed frame's message type
#: and bytes, the joiner's encoded `PeerJoined`, the reason a party left. `record[0] == FRAME` tells
#: the type checker which one a record is.
FrameRecord = tuple[Literal[1], str, str, str, tuple[str, bytes]]
JoinRecord = tuple[Literal[2], str, str, str, bytes]
LeaveRecord = tuple[Literal[3], str, str, str, str]
Record = FrameRecord | JoinRecord | LeaveRecord


@dataclass(frozen=True)
class Keys:
    """Redis key and channel names under one prefix (several clusters can share a Redis)."""

    prefix: str = DEFAULT_PREFIX

    def node(self, node: str) -> str:
        return f"{self.prefix}:node:{node}"

    def room(self, room: str) -> str:
        return f"{self.prefix}:room:{room}"

    def holders(self, room: str) -> str:
        """The room's hash party id -> `Member.identity`."""
        return f"{self.prefix}:who:{room}"

    def channel(self, node: str) -> str:
        return f"{self.prefix}:to:{node}"


@dataclass(frozen=True)
class Member:
    """A party of a room as Redis holds it: its node, its id, and how to introduce it to a peer."""

    node: str
    party_id: str
    #: The encoded `PeerJoined` a peer on another node is sent.
    introduction: bytes
    #: Who holds the seat (`core.seat_identity`: the token's id and party name, hashed; "" for none),
    #: kept beside the room in ``PREFIX:who:NAME``: the same party may take its own seat over.
    identity: str = ""

    def value(self) -> bytes:
        """The room hash's value: node id, a space, the introduction (the Lua claim splits on it)."""
        return self.node.encode("utf-8") + b" " + self.introduction

    @classmethod
    def from_value(cls, party_id: str, value: bytes) -> Member:
        node, sep, introduction = value.partition(b" ")
        if not sep:
            raise MalformedMessage(f"room member {party_id!r} has no node")
        return cls(node.decode("utf-8", "replace"), party_id, introduction)


@dataclass(frozen=True)
class RemotePeer:
    """The other party of a room when it is connected to another node."""

    node: str
    party_id: str
    #: Its encoded `PeerJoined`: sent again to the party here when its FU stream must resynchronise.
    introduction: bytes = b""


# ------------------------------------------------------------------------------ the core's requests


@dataclass(frozen=True)
class Claim:
    """Take a seat in `room` across the cluster for `member` (then call `RelayCore.claimed`)."""

    conn_id: int
    room: str
    member: Member


@dataclass(frozen=True)
class Release:
    """Give back `party_id`'s seat in `room` across the cluster."""

    room: str
    party_id: str


@dataclass(frozen=True)
class Forward:
    """Send `record` to the node `node` (a frame, a join or a leave for a party there)."""

    node: str
    record: Record


# ------------------------------------------------------------------------------ claim outcomes


@dataclass(frozen=True)
class Granted:
    """The party has its seat; `peer` is the other party of the room, wherever it is, if any."""

    peer: Member | None


@dataclass(frozen=True)
class RoomFull:
    """Two live parties already hold the room's seats."""


@dataclass(frozen=True)
class RoomBusy:
    """Full, but a seat is held by a party whose node has missed a heartbeat: try again shortly."""


@dataclass(frozen=True)
class Unavailable:
    """Redis did not answer: the cluster cannot seat anyone now."""

    reason: str


ClaimOutcome = Granted | RoomFull | RoomBusy | Unavailable


# ------------------------------------------------------------------------------ batches


def encode_batch(node: str, sent_wall: float, records: list[Record]) -> bytes:
    """One PUBLISH worth of records (FRAME payloads are (kind, data) pairs)."""
    out: list[tuple[int | str | bytes, ...]] = []
    for record in records:
        if record[0] == FRAME:
            code, room, to, sender, (kind, data) = record
            out.append((code, room, to, sender, kind, data))
        else:
            out.append(record)
    packed: bytes = msgpack.packb((node, sent_wall, out), use_bin_type=True)
    return packed


def decode_batch(data: bytes) -> tuple[str, float, list[Record]]:
    """The inverse of `encode_batch`; a batch of the wrong shape raises `MalformedMessage`."""
    try:
        value = msgpack.unpackb(data, raw=False, use_list=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types for bad bytes
        raise MalformedMessage(f"cluster batch is not msgpack: {exc}") from None
    if type(value) is not tuple or len(value) != 3:
        raise MalformedMessage("cluster batch is not [from_node, sent_wall, records]")
    node, sent_wall, raw = value
    if type(node) is not str or not 0 < len(node) <= _MAX_NAME:
        raise MalformedMessage("cluster batch names no sending node")
    if type(sent_wall) not in (float, int) or not math.isfinite(sent_wall):
        raise MalformedMessage("cluster batch has no send time")
    if type(raw) is not tuple or len(raw) > MAX_BATCH_RECORDS:
        raise MalformedMessage("cluster batch records are not a list")
    records: list[Record] = []
    for item in raw:
        if type(item) is not tuple or len(item) < 5 or item[0] not in _CODES:
            raise MalformedMessage("cluster record is not [code, room, to, from, payload]")
        code, room, to, sender = item[:4]
        for name in (room, to, sender):
            if type(name) is not str or not 0 < len(name) <= _MAX_NAME:
                raise MalformedMessage("cluster record names are not short strings")
        if code == FRAME:
            if len(item) != 6 or type(item[4]) is not str or type(item[5]) is not bytes:
                raise MalformedMessage("cluster frame is not [1, room, to, from, kind, data]")
            records.append((code, room, to, sender, (item[4], item[5])))
        elif code == JOINED:
            if len(item) != 5 or type(item[4]) is not bytes:
                raise MalformedMessage("cluster join is not [2, room, to, from, introduction]")
            records.append((code, room, to, sender, item[4]))
        else:
            if len(item) != 5 or type(item[4]) is not str:
                raise MalformedMessage("cluster leave is not [3, room, to, from, reason]")
            records.append((code, room, to, sender, item[4]))
    return node, float(sent_wall), records


# ------------------------------------------------------------------------------ liveness


@dataclass
class RedisLink:
    """Whether this node's link to Redis is up, since when, and the outages it has had.

    Times are the caller's monotonic clock. `healthy` is what /healthz says:
    false once Redis has been unreachable for longer than `grace`.
    """

    grace: float = 3.0
    node_ttl: float = 2.0
    up: bool = False
    changed_at: float = 0.0
    outages: int = 0
    outage_seconds: float = 0.0
    _down_since: float | None = field(default=None, repr=False)

    def mark_up(self, now: float) -> bool:
        """Redis answered. Returns True when this ends an outage (or is the first answer)."""
        if self.up:
            return False
        self.up = True
        self.changed_at = now
        if self._down_since is not None:
            self.outage_seconds += now - self._down_since
            self._down_since = None
        return True

    def mark_down(self, now: float) -> bool:
        """Redis failed to answer. Returns True when this starts an outage."""
        if not self.up and self._down_since is not None:
            return False
        self.up = False
        self.changed_at = now
        self._down_since = now
        self.outages += 1
        return True

    def healthy(self, now: float) -> bool:
        return self.up or (self._down_since is not None and now - self._down_since <= self.grace)

    def may_judge_nodes(self, now: float) -> bool:
        """Up for a whole node TTL: a node key missing now means that node stopped beating."""
        return self.up and now - self.changed_at >= self.node_ttl

    def restarted(self, now: float) -> None:
        """Redis answers but has lost this node's key: it restarted (or was flushed) between two beats.

        Counted as an outage of no length; the node waits a whole TTL again before it judges others
        (their keys are gone too until they beat).
        """
        self.outages += 1
        self.changed_at = now

    def outage_total(self, now: float) -> float:
        """Seconds without Redis, the current outage included."""
        current = now - self._down_since if self._down_since is not None else 0.0
        return self.outage_seconds + current
