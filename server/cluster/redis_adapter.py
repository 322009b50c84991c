"""A relay node's asyncio adapter to its cluster's Redis (redis-py; the frames: `pubsub`).

Three tasks, each with one job:

- **heartbeat**: every `heartbeat` seconds sets this node's key with a time to
  live (`node_ttl`) and PINGs (the round trip is a metric); it notices Redis
  going away and coming back, and then seats this node's parties again
  (Redis may have restarted empty) and retries the releases that failed;
  once the link has been up for a TTL it checks that the nodes its parties'
  peers are on still beat, and tells those parties when one does not;
- **membership**: carries out `Claim`s (one Lua script: drop members whose
  node is gone, refuse a full room, take the seat) and `Release`s in order;
- **channels**: keeps two raw RESP connections (`pubsub`) open, one
  that publishes and one subscribed to this node's channel, and opens them
  again after any failure.

What the core forwards to other nodes within one event-loop turn (or 0.5 ms
of a long one) goes out at the end of that turn as one PUBLISH per node,
written at once without waiting for Redis (one connection keeps them in
order); while Redis is away, or while more than `BACKLOG_BYTES` wait in
front of it, frames are dropped and counted (``drops{reason="redis_down"}``,
``"cluster_backlog"``), never queued without bound. Each record pushed to
this node's channel goes to `RelayCore.remote_record` in the socket's
callback.

The core stays synchronous; this module only moves bytes and outcomes.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar

import redis.asyncio as redis
from redis.asyncio.retry import Retry
from redis.backoff import NoBackoff
from redis.exceptions import RedisError

from lipsynch.common.errors import ClusterUnavailable, MalformedMessage

from .protocol import (
    FRAME,
    Claim,
    ClaimOutcome,
    Forward,
    Granted,
    Keys,
    Member,
    Record,
    RedisLink,
    Release,
    RemotePeer,
    RoomBusy,
    RoomFull,
    Unavailable,
    decode_batch,
    encode_batch,
)
from .pubsub import RespConnection
from .pubsub import connect as resp_connect
from .resp import Reply, RespError, command

if TYPE_CHECKING:
    from redis.commands.core import AsyncScript

log = logging.getLogger("lipsynch.server.cluster")

#: Take a seat: KEYS[1] the room hash, KEYS[2] its holders' hash; ARGV: node-key prefix, party
#: id, member value, the TTL left (ms) below which a node has missed a heartbeat, who the claimant
#: is (`Member.identity`, "" for nobody in particular). Members whose node key is gone are dropped
#: first, and so is a seat the claimant itself holds on a node that has missed a heartbeat (the
#: party came back through another relay; waiting for that node's key to expire would refuse it
#: for up to a TTL). Returns {"ok"} or {"ok", peer id, peer value}, then "taken", its old id when
#: it took its own seat over; or {"full"} or {"busy"}.
CLAIM_LUA = """
local room, holders = KEYS[1], KEYS[2]
local prefix, me, value, identity = ARGV[1], ARGV[2], ARGV[3], ARGV[5]
local suspect_below = tonumber(ARGV[4])
local mynode = string.sub(value, 1, string.find(value, ' ', 1, true) - 1)
local fields = redis.call('HGETALL', room)
local others, busy, taken = {}, false, nil
for i = 1, #fields, 2 do
  local pid, val = fields[i], fields[i + 1]
  local space = string.find(val, ' ', 1, true)
  local node = space and string.sub(val, 1, space - 1) or ''
  local left = redis.call('PTTL', prefix .. node)
  local suspect = node ~= mynode and left < suspect_below
  if left < 0 then
    redis.call('HDEL', room, pid)
    redis.call('HDEL', holders, pid)
  elseif pid ~= me and suspect and identity ~= '' and redis.call('HGET', holders, pid) == identity then
    redis.call('HDEL', room, pid)
    redis.call('HDEL', holders, pid)
    taken = pid
  elseif pid ~= me then
    if suspect then busy = true end
    others[#others + 1] = pid
    others[#others + 1] = val
  end
end
if #others >= 4 then
  if busy then return {'busy'} end
  return {'full'}
end
redis.call('HSET', room, me, value)
if identity ~= '' then redis.call('HSET', holders, me, identity) end
local reply = {'ok'}
if #others == 2 then reply = {'ok', others[1], others[2]} end
if taken then
  reply[#reply + 1] = 'taken'
  reply[#reply + 1] = taken
end
return reply
"""

#: The most bytes of publishes waiting in front of Redis (written, not yet taken by the socket)
#: before more frames are dropped: a few seconds of 100 calls.
BACKLOG_BYTES = 4 * 1024 * 1024
#: The longest a record waits for the end of its event-loop turn: a turn that is long (many
#: sockets ready at once after the process had no CPU for a while) flushes part-way through.
MAX_HOLD = 0.0005
#: How soon a lost publish or subscribe connection is opened again.
RECONNECT_INTERVAL = 0.1
_FAILURES = (RedisError, OSError, asyncio.TimeoutError)
#: The message type of an FU batch (delta-coded: one lost breaks the ones after it).
FU_BATCH = "fus"

#: What the core's events return; the adapter hands them to `apply` unread.
ActionT = TypeVar("ActionT")


class Drops(Protocol):
    def drop(self, kind: str, reason: str) -> None: ...


class NodeCore(Protocol[ActionT]):
    """What the adapter asks of the relay's core (`core.RelayCore`, which imports this folder)."""

    @property
    def metrics(self) -> Drops: ...

    def members(self) -> list[tuple[str, Member, RemotePeer | None]]: ...

    def remote_nodes(self) -> set[str]: ...

    def claimed(self, claim: Claim, outcome: ClaimOutcome) -> list[ActionT]: ...

    def remote_record(self, node: str, record: Record, now: float) -> list[ActionT]: ...

    def node_lost(self, node: str) -> list[ActionT]: ...

    def remote_gone(self, party_id: str, remote_party_id: str, reason: str) -> list[ActionT]: ...

    def fu_lost(self, party_id: str) -> None: ...

    def reachable_again(self, node: str) -> list[ActionT]: ...


class Observes(Protocol):
    def observe(self, value: float) -> None: ...


class NodeMetrics(Protocol):
    """What the adapter counts (`metrics.ClusterMetrics`)."""

    publishes: int
    nodes_lost: int

    @property
    def link(self) -> RedisLink: ...

    @property
    def messages(self) -> Counter[str]: ...

    @property
    def bytes(self) -> Counter[str]: ...

    @property
    def roundtrip(self) -> Observes: ...

    @property
    def publish(self) -> Observes: ...

    @property
    def transit(self) -> Observes: ...


class RedisCluster(Generic[ActionT]):
    """This node's membership, heartbeat and cross-node traffic through one Redis."""

    def __init__(
        self,
        url: str,
        node: str,
        core: NodeCore[ActionT],
        apply: Callable[[list[ActionT]], None],
        metrics: NodeMetrics,
        *,
        heartbeat: float = 0.5,
        node_ttl: float = 2.0,
        keys: Keys | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.url = url
        self.node = node
        self.core = core
        self.apply = apply
        self.metrics = metrics
        self.link = metrics.link
        self.link.node_ttl = node_ttl
        self.heartbeat = heartbeat
        self.node_ttl = node_ttl
        self.keys = keys or Keys()
        self.clock = clock
        self.wall = wall_clock
        self._client: redis.Redis | None = None
        self._claim_script: AsyncScript | None = None
        self._ops: asyncio.Queue[Claim | Release] = asyncio.Queue()
        self._out: dict[str, list[Record]] = {}
        self._out_count = 0
        self._out_wall = self._out_since = 0.0
        self._flush_due = False
        self._publisher: RespConnection | None = None
        self._subscriber: RespConnection | None = None
        self._failed_releases: set[tuple[str, str]] = set()
        self._reconcile_due = False
        #: Set when Redis went away (or lost this node's key): seat this node's parties again.
        self._reseat_due = False
        #: Per PUBLISH on the publishing connection, in order: (to node, parties whose FU batch is in it).
        self._inflight: deque[tuple[str, tuple[str, ...]]] = deque()
        #: Nodes some FU batch never reached, until a PUBLISH to them reaches a subscriber again.
        self._lost_to: set[str] = set()
        self._tasks: list[asyncio.Task[None]] = []
        self._subscribed = asyncio.Event()
        #: Set by `stop()`: every loop ends at its next turn (a cancellation alone may be lost:
        #: redis-py can turn one that lands mid-command into a connection error).
        self._stopping = False

    # ----------------------------------------------------------------- lifecycle

    async def start(self, connect_timeout: float = 2.0) -> None:
        """Reach Redis, beat once and subscribe; `ClusterUnavailable` if Redis does not answer."""
        try:
            # A command slower than the node TTL could not have kept this node's key alive anyway.
            self._client = redis.Redis.from_url(
                self.url, socket_connect_timeout=min(1.0, connect_timeout), socket_timeout=self.node_ttl,
                retry=Retry(NoBackoff(), 0), health_check_interval=0,
            )  # fmt: skip
        except ValueError as exc:
            raise ClusterUnavailable(f"bad Redis URL {self.url!r}: {exc}") from None
        try:
            async with asyncio.timeout(connect_timeout):
                await self._beat()
        except _FAILURES as exc:
            await self._client.aclose()
            why = str(exc) or type(exc).__name__
            raise ClusterUnavailable(f"cannot reach Redis at {self.url}: {why}") from None
        self.link.mark_up(self.clock())
        self._claim_script = self._client.register_script(CLAIM_LUA)
        for job in (self._heartbeat_loop, self._membership_loop, self._channels_loop):
            self._tasks.append(asyncio.create_task(job(), name=f"cluster-{job.__name__}"))
        try:
            async with asyncio.timeout(connect_timeout):
                await self._subscribed.wait()
        except TimeoutError:
            await self.stop()
            raise ClusterUnavailable(f"cannot subscribe to Redis at {self.url}") from None
        log.info("node %s joined the cluster at %s", self.node, self.url)

    async def stop(self, timeout: float = 1.0) -> None:
        """Carry out the last releases and leaves (bounded by `timeout`), drop the node's key, close."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout):
                while (not self._ops.empty() or self._out or self._unanswered()) and self.link.up:
                    await asyncio.sleep(0.01)
        self._stopping = True
        for conn in (self._publisher, self._subscriber):
            if conn is not None:
                conn.close()
        pending = set(self._tasks)
        for _ in range(5):
            for task in pending:
                task.cancel()
            _, pending = await asyncio.wait(pending, timeout=0.5)
            if not pending:
                break
        self._tasks.clear()
        if self._client is not None:
            with contextlib.suppress(*_FAILURES):
                await self._client.delete(self.keys.node(self.node))
            await self._client.aclose()
            self._client = None

    @property
    def _redis(self) -> redis.Redis:
        """The client, from `start()` until `stop()`: the tasks that use it run only in between."""
        if self._client is None:
            raise RuntimeError("the node has not joined its cluster")
        return self._client

    @property
    def _claim(self) -> AsyncScript:
        if self._claim_script is None:
            raise RuntimeError("the node has not joined its cluster")
        return self._claim_script

    @property
    def healthy(self) -> bool:
        """False once Redis has been unreachable for longer than the link's grace."""
        return self.link.healthy(self.clock())

    # ----------------------------------------------------------------- what the core asks for

    def forward(self, action: Forward) -> None:
        record = action.record
        publisher = self._publisher
        # (the publishing connection, not the heartbeat, says whether frames can go: it is open again
        # within RECONNECT_INTERVAL of Redis coming back, the heartbeat only at its next beat)
        up = publisher is not None and publisher.connected
        if publisher is None or not up or publisher.buffered() >= BACKLOG_BYTES:
            if record[0] == FRAME:
                kind = record[4][0]
                self.core.metrics.drop(kind, "redis_down" if not up else "cluster_backlog")
                if kind == FU_BATCH:
                    self._fu_lost(action.node, record[3])
            return
        batch = self._out.get(action.node)
        if batch is None:
            if not self._out:
                self._out_wall, self._out_since = self.wall(), self.clock()
            batch = self._out[action.node] = []
        batch.append(record)
        self._out_count += 1
        if self.clock() - self._out_since >= MAX_HOLD:
            self._flush()
        elif not self._flush_due:
            self._flush_due = True
            asyncio.get_running_loop().call_soon(self._flush)

    def _flush(self) -> None:
        """The records of this event-loop turn: one PUBLISH per node, written now, in order."""
        self._flush_due = False  # (a flush part-way through a turn leaves the scheduled one idle)
        out, self._out, count, self._out_count = self._out, {}, self._out_count, 0
        publisher = self._publisher
        if not out:
            return
        if publisher is None or not publisher.connected:
            for node, records in out.items():
                for record in records:
                    if record[0] == FRAME:
                        self.core.metrics.drop(record[4][0], "redis_down")
                        if record[4][0] == FU_BATCH:
                            self._fu_lost(node, record[3])
            return
        size = 0
        commands = []
        for node, records in out.items():
            data = encode_batch(self.node, self._out_wall, records)
            size += len(data)
            commands.append(command("PUBLISH", self.keys.channel(node), data))
            fu_senders = tuple({r[3] for r in records if r[0] == FRAME and r[4][0] == FU_BATCH})
            self._inflight.append((node, fu_senders))
        publisher.send_raw(b"".join(commands), len(commands))
        metrics = self.metrics
        metrics.publishes += len(out)
        metrics.messages["out"] += count
        metrics.bytes["out"] += size

    def _unanswered(self) -> int:
        publisher = self._publisher
        return len(publisher.pending) if publisher is not None and publisher.connected else 0

    def submit(self, op: Claim | Release) -> None:
        self._ops.put_nowait(op)

    def _fu_lost(self, node: str, party_id: str) -> None:
        """An FU batch of `party_id` for `node` is lost: the core holds its later ones back."""
        self._lost_to.add(node)
        self.core.fu_lost(party_id)

    # ----------------------------------------------------------------- tasks

    def _down(self, why: object) -> None:
        self._reseat_due = True
        if self.link.mark_down(self.clock()):
            log.warning("node %s lost Redis at %s: %s", self.node, self.url, why or type(why).__name__)

    def _up(self) -> None:
        if self.link.mark_up(self.clock()):
            log.warning("node %s has Redis again", self.node)

    async def _beat(self) -> tuple[float, bool]:
        """Set this node's key; (the round trip, whether Redis still had the key from the last beat).

        (SET with GET: Redis 6.2 or later, as the images the project runs with are.)
        """
        started = self.clock()
        pipe = self._redis.pipeline(transaction=False)
        pipe.set(self.keys.node(self.node), b"1", px=int(self.node_ttl * 1000), get=True)
        pipe.ping()
        had, _ = await pipe.execute()
        return self.clock() - started, had is not None

    async def _heartbeat_loop(self) -> None:
        while not self._stopping:
            started = self.clock()
            try:
                rtt, kept = await self._beat()
            except _FAILURES as exc:
                self._down(exc)
            else:
                self.metrics.roundtrip.observe(rtt)
                was_up = self.link.up
                self._up()
                if not kept and was_up and not self._reseat_due:  # Redis restarted between two beats
                    log.warning("node %s: Redis lost this node's key (restarted empty?)", self.node)
                    self.link.restarted(self.clock())
                    self._reseat_due = True
                if self._reseat_due:
                    await self._reseat()
                if self.link.may_judge_nodes(self.clock()):
                    await self._check_peers()
            await asyncio.sleep(max(0.0, self.heartbeat - (self.clock() - started)))

    async def _reseat(self) -> None:
        """After an outage: this node's parties back into their rooms, the failed releases done."""
        self._reseat_due = False
        try:
            pipe = self._redis.pipeline(transaction=False)
            for room, member, _ in self.core.members():
                pipe.hset(self.keys.room(room), member.party_id, member.value())
                if member.identity:
                    pipe.hset(self.keys.holders(room), member.party_id, member.identity)
            for room, party_id in self._failed_releases:
                pipe.hdel(self.keys.room(room), party_id)
                pipe.hdel(self.keys.holders(room), party_id)
            await pipe.execute()
        except _FAILURES as exc:
            self._down(exc)
            return
        self._failed_releases.clear()
        self._reconcile_due = True

    async def _check_peers(self) -> None:
        """Tell the parties whose peer's node stopped beating, or whose peer left during an outage."""
        nodes = sorted(self.core.remote_nodes())
        try:
            pipe = self._redis.pipeline(transaction=False)
            for node in nodes:
                pipe.exists(self.keys.node(node))
            alive = await pipe.execute() if nodes else []
            missing: list[tuple[str, str]] = []
            if self._reconcile_due:
                members = self.core.members()
                seated = [(room, m.party_id, r.party_id) for room, m, r in members if r is not None]
                pipe = self._redis.pipeline(transaction=False)
                for room, _, peer in seated:
                    pipe.hexists(self.keys.room(room), peer)
                present = await pipe.execute() if seated else []
                found = zip(seated, present, strict=True)
                missing = [(me, peer) for (_, me, peer), there in found if not there]
                self._reconcile_due = False
        except _FAILURES as exc:
            self._down(exc)
            return
        for node, there in zip(nodes, alive, strict=True):
            if not there:
                log.warning("node %s: node %s stopped beating; its parties are gone", self.node, node)
                self.metrics.nodes_lost += 1
                self.apply(self.core.node_lost(node))
        for me, peer in missing:
            self.apply(self.core.remote_gone(me, peer, "peer left while the relays could not reach Redis"))

    async def _membership_loop(self) -> None:
        while not self._stopping:
            op = await self._ops.get()
            if self._stopping:
                return
            room_key = self.keys.room(op.room)
            if isinstance(op, Release):
                try:
                    pipe = self._redis.pipeline(transaction=False)
                    pipe.hdel(room_key, op.party_id)
                    pipe.hdel(self.keys.holders(op.room), op.party_id)
                    await pipe.execute()
                except _FAILURES as exc:
                    self._down(exc)
                    self._failed_releases.add((op.room, op.party_id))
                continue
            if not self.link.up:
                self.apply(self.core.claimed(op, Unavailable("Redis is unreachable")))
                continue
            suspect_below = int(1000 * (self.node_ttl - 1.5 * self.heartbeat))
            try:
                args: list[str | bytes | int] = [
                    self.keys.node(""),
                    op.member.party_id,
                    op.member.value(),
                    suspect_below,
                    op.member.identity,
                ]
                reply = await self._claim(keys=[room_key, self.keys.holders(op.room)], args=args)
            except _FAILURES as exc:
                self._down(exc)
                self.apply(self.core.claimed(op, Unavailable("Redis did not answer")))
                continue
            verdict = reply[0]
            if verdict == b"ok":
                if len(reply) >= 3 and reply[-2] == b"taken":
                    log.info("node %s: party %s took over its own seat %s in room %s (its node is late)",
                             self.node, op.member.party_id, reply[-1].decode(), op.room)  # fmt: skip
                    reply = reply[:-2]
                peer = Member.from_value(reply[1].decode(), reply[2]) if len(reply) == 3 else None
                self.apply(self.core.claimed(op, Granted(peer)))
            elif verdict == b"busy":
                self.apply(self.core.claimed(op, RoomBusy()))
            else:
                self.apply(self.core.claimed(op, RoomFull()))

    async def _channels_loop(self) -> None:
        """Keep the publishing and the subscribed connection open, opening a lost one again."""
        channel = self.keys.channel(self.node)
        while not self._stopping:
            try:
                if self._subscriber is None or not self._subscriber.connected:
                    self._subscribed.clear()
                    self._subscriber = await resp_connect(self.url, self._subscription_reply, self._pushed)
                    self._subscriber.send("SUBSCRIBE", channel)
                if self._publisher is None or not self._publisher.connected:
                    self._inflight.clear()  # (the lost connection's publishes were counted lost)
                    self._publisher = await resp_connect(self.url, self._publish_reply)
                    self._up()  # Redis took a connection: frames may go again
            except (*_FAILURES, RespError) as exc:
                self._down(exc)
                await asyncio.sleep(RECONNECT_INTERVAL)
                continue
            lost = [c.lost for c in (self._subscriber, self._publisher)]
            await asyncio.wait(lost, return_when=asyncio.FIRST_COMPLETED)
            if self._stopping:
                break
            # Redis closed a connection: it may be restarting (empty), which the heartbeat alone
            # may not see (redis-py opens a new connection quietly); what was in flight is lost.
            self._down("a publish or subscribe connection was closed")
            if self._publisher is None or not self._publisher.connected:
                for node, fu_senders in self._inflight:
                    for party_id in fu_senders:
                        self._fu_lost(node, party_id)
                self._inflight.clear()
            await asyncio.sleep(RECONNECT_INTERVAL)

    def _publish_reply(self, reply: Reply, sent: float) -> None:
        node, fu_senders = self._inflight.popleft() if self._inflight else ("", ())
        if isinstance(reply, RespError) or reply == 0:  # refused, or no node listens on that channel
            if isinstance(reply, RespError):
                log.warning("node %s: Redis refused a PUBLISH: %s", self.node, reply)
            for party_id in fu_senders:
                self._fu_lost(node, party_id)
            return
        self.metrics.publish.observe(self.clock() - sent)
        if node in self._lost_to:  # that node is reached again: the held FU streams start again
            self._lost_to.discard(node)
            self.apply(self.core.reachable_again(node))

    def _subscription_reply(self, reply: Reply, sent: float) -> None:
        if type(reply) is list and reply[:1] == [b"subscribe"]:
            self._subscribed.set()
        elif isinstance(reply, RespError):
            log.warning("node %s: Redis refused the subscription: %s", self.node, reply)
            if self._subscriber is not None:
                self._subscriber.close()

    def _pushed(self, channel: bytes, data: bytes) -> None:
        """A batch on this node's channel: each record to the core, in this socket callback."""
        metrics = self.metrics
        try:
            sender, sent_wall, records = decode_batch(data)
        except MalformedMessage as exc:
            log.warning("node %s: ignored a bad batch on its channel: %s", self.node, exc)
            return
        now = self.clock()
        metrics.transit.observe(max(0.0, self.wall() - sent_wall))
        metrics.messages["in"] += len(records)
        metrics.bytes["in"] += len(data)
        for record in records:
            try:
                self.apply(self.core.remote_record(sender, record, now))
            except Exception:  # a bug here must cost one record, not the node's link
                log.exception("node %s: internal error on a record from node %s", self.node, sender)
