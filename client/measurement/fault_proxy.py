"""A fault proxy for tests and benchmarks: a TCP link between a party and its relay that misbehaves on cue.

Two parts, as everywhere in the project (docs/design.md section 6):

- **The schedule, pure.** A `FaultPlan` lists faults on the plan's clock
  (seconds from its origin): `Delay` (a constant extra delay), `Jitter`
  (each segment delayed by a seeded draw, uniform in [0, amount]), `Stall`
  (the link frozen: nothing passes until the stall ends, then everything
  held goes at once, as after a lost TCP segment), `Cap` (a bandwidth cap:
  segments are serialised at that many bits a second) and `Drop` (the
  connection is closed on both sides; new connections are refused for
  `refuse_for` seconds, then pass). `LinkSchedule` answers, for one
  direction of one connection, when each segment of bytes that arrived at a
  given time is released. Bytes stay in order, as on TCP: a segment is never
  released before the one ahead of it. No sockets, no sleeps: the tests
  drive it with numbers.
- **The proxy, thin.** `FaultProxy` listens on 127.0.0.1 and opens one
  upstream connection per client connection; it moves bytes both ways
  untouched (websocket frames pass as they are), holding each segment
  until its release time, and closes both sockets of a connection at a drop.
  Like a real bottleneck it reads no further from a side while
  `buffer_bytes` are waiting to be delivered, so a sender behind a capped
  or stalled link feels back-pressure.

The plan's clock starts when the proxy starts, or again at `begin()` (a
benchmark starts it when the call's audio starts flowing); with
`wait_for_begin` the plan does nothing before `begin()`, so a fault is not
made on a start-up that took longer than its time. Faults are
written as text too (`parse_faults`): ``stall@6+0.5``, ``jitter@6+6=0.06``,
``cap@6+6=32000``, ``delay@0+inf=0.05``, ``drop@6``, ``drop@6+1`` (refused
for a second), each optionally ending in ``/up`` or ``/down`` for one
direction only (up: party to relay).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import re
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

from lipsynch.common.errors import InvalidSpec

Direction = Literal["up", "down"]
Applies = Literal["both", "up", "down"]
#: The payload of one TCP segment on an Ethernet path: what the schedule times one by one.
SEGMENT_BYTES = 1448


def _check_window(kind: str, at: float, duration: float) -> None:
    if not (math.isfinite(at) and at >= 0):
        raise InvalidSpec(f"a {kind} must start at a time >= 0, got {at}")
    if not duration > 0:
        raise InvalidSpec(f"a {kind} must last a positive time, got {duration}")


@dataclass(frozen=True)
class _Window:
    at: float
    duration: float

    @property
    def end(self) -> float:
        return self.at + self.duration

    def active(self, t: float) -> bool:
        return self.at <= t < self.end


@dataclass(frozen=True)
class Stall(_Window):
    """The link frozen from `at` for `duration` seconds: what would pass meanwhile waits for its end."""

    direction: Applies = "both"

    def __post_init__(self) -> None:
        _check_window("stall", self.at, self.duration)


@dataclass(frozen=True)
class Delay(_Window):
    """`seconds` more delay for every segment that arrives within the window."""

    seconds: float = 0.0
    direction: Applies = "both"

    def __post_init__(self) -> None:
        _check_window("delay", self.at, self.duration)
        if not (math.isfinite(self.seconds) and self.seconds >= 0):
            raise InvalidSpec(f"a delay must be >= 0 seconds, got {self.seconds}")


@dataclass(frozen=True)
class Jitter(_Window):
    """Each segment that arrives within the window delayed by a seeded draw, uniform in [0, `amount`]."""

    amount: float = 0.0
    direction: Applies = "both"

    def __post_init__(self) -> None:
        _check_window("jitter", self.at, self.duration)
        if not (math.isfinite(self.amount) and self.amount > 0):
            raise InvalidSpec(f"jitter must be a positive number of seconds, got {self.amount}")


@dataclass(frozen=True)
class Cap(_Window):
    """A bandwidth cap of `bps` bits a second on segments sent within the window."""

    bps: float = 0.0
    direction: Applies = "both"

    def __post_init__(self) -> None:
        _check_window("cap", self.at, self.duration)
        if not (math.isfinite(self.bps) and self.bps > 0):
            raise InvalidSpec(f"a bandwidth cap must be a positive number of bits a second, got {self.bps}")


@dataclass(frozen=True)
class Drop:
    """Every connection open at `at` is closed, both sides; new ones are refused for `refuse_for` s."""

    at: float
    refuse_for: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.at) and self.at >= 0):
            raise InvalidSpec(f"a drop must come at a time >= 0, got {self.at}")
        if not (math.isfinite(self.refuse_for) and self.refuse_for >= 0):
            raise InvalidSpec(f"refuse_for must be >= 0 seconds, got {self.refuse_for}")

    @property
    def end(self) -> float:
        return self.at + self.refuse_for


Fault: TypeAlias = Stall | Delay | Jitter | Cap | Drop


def _applies(fault: Fault, direction: Direction) -> bool:
    return not isinstance(fault, Drop) and fault.direction in ("both", direction)


@dataclass(frozen=True)
class FaultPlan:
    """The faults of one run, on the plan's clock, and the seed of its random draws."""

    faults: tuple[Fault, ...] = ()
    seed: int = 0
    segment: int = SEGMENT_BYTES

    def __post_init__(self) -> None:
        if self.segment < 1:
            raise InvalidSpec(f"the segment size must be at least 1 byte, got {self.segment}")

    def schedule(self, direction: Direction, connection: int = 0) -> LinkSchedule:
        """The schedule of one direction of the `connection`-th connection (its own seeded draws)."""
        rng = random.Random(f"{self.seed}/{direction}/{connection}")
        return LinkSchedule([f for f in self.faults if _applies(f, direction)], rng, self.segment)

    @property
    def drops(self) -> list[Drop]:
        return sorted((f for f in self.faults if isinstance(f, Drop)), key=lambda d: d.at)

    def next_drop(self, after: float) -> float | None:
        """The first drop strictly after `after` (a connection accepted then is closed at it)."""
        return next((d.at for d in self.drops if d.at > after), None)

    def refuses(self, t: float) -> bool:
        """Whether a connection attempted at `t` is refused (within a drop's `refuse_for`)."""
        return any(d.at <= t < d.end for d in self.drops)

    @property
    def start(self) -> float | None:
        """When the first fault begins (None: no faults)."""
        return min((f.at for f in self.faults), default=None)

    @property
    def end(self) -> float | None:
        """When the last fault is over (a drop: when connections are accepted again)."""
        return max((f.end for f in self.faults), default=None)


class LinkSchedule:
    """When each segment of one direction of one connection is released (module docstring)."""

    def __init__(self, faults: Iterable[Fault], rng: random.Random, segment: int = SEGMENT_BYTES) -> None:
        faults = list(faults)
        self._stalls = sorted((f for f in faults if isinstance(f, Stall)), key=lambda s: s.at)
        self._delays = [f for f in faults if isinstance(f, Delay)]
        self._jitters = [f for f in faults if isinstance(f, Jitter)]
        self._caps = [f for f in faults if isinstance(f, Cap)]
        self._rng = rng
        self.segment = segment
        self._last_release = -math.inf
        self._link_free = -math.inf

    def shift(self, seconds: float) -> None:
        """The plan's clock restarted `seconds` later: move what this schedule remembers with it."""
        self._last_release -= seconds
        self._link_free -= seconds

    def _after_stalls(self, t: float) -> float:
        moved = True
        while moved:
            moved = False
            for stall in self._stalls:
                if stall.active(t):
                    t, moved = stall.end, True
        return t

    def _cap(self, t: float) -> float | None:
        caps = [c.bps for c in self._caps if c.active(t)]
        return min(caps) if caps else None

    def release(self, arrival: float, size: int) -> float:
        """When one segment of `size` bytes that arrived at `arrival` is delivered."""
        t = arrival + sum(d.seconds for d in self._delays if d.active(arrival))
        for jitter in self._jitters:
            if jitter.active(arrival):
                t += self._rng.uniform(0.0, jitter.amount)
        t = self._after_stalls(max(t, self._last_release))
        bps = self._cap(t)
        if bps is not None:
            start = self._after_stalls(max(t, self._link_free))
            t = start + size * 8 / bps
            self._link_free = t
        self._last_release = t
        return t

    def segments(self, arrival: float, size: int) -> list[tuple[float, int]]:
        """(release time, bytes) of each segment of `size` bytes that arrived at `arrival`, in order."""
        out: list[tuple[float, int]] = []
        for offset in range(0, size, self.segment):
            n = min(self.segment, size - offset)
            out.append((self.release(arrival, n), n))
        return out


_SPEC = re.compile(
    r"^(?P<kind>stall|delay|jitter|cap|drop)@(?P<at>[0-9.]+)(?:\+(?P<dur>[0-9.]+|inf))?"
    r"(?:=(?P<value>[0-9.]+))?(?:/(?P<dir>up|down|both))?$"
)


def parse_fault(text: str) -> Fault:
    """One fault from its text (module docstring): ``KIND@AT[+DURATION][=VALUE][/DIRECTION]``."""
    m = _SPEC.match(text.strip())
    if m is None:
        raise InvalidSpec(f"fault {text!r} is not KIND@AT[+DURATION][=VALUE][/up|down], e.g. stall@6+0.5")
    kind, direction = m["kind"], m["dir"] or "both"
    try:
        at = float(m["at"])
        duration = float(m["dur"]) if m["dur"] else None
        value = float(m["value"]) if m["value"] else None
    except ValueError:
        raise InvalidSpec(f"fault {text!r}: not a number") from None
    if direction not in ("both", "up", "down"):  # pragma: no cover - the pattern allows no other
        raise InvalidSpec(f"fault {text!r}: unknown direction")
    applies: Applies = "both" if direction == "both" else "up" if direction == "up" else "down"
    if kind == "drop":
        if value is not None or m["dir"]:
            raise InvalidSpec(f"fault {text!r}: a drop takes a time and a refusal time only")
        return Drop(at, duration or 0.0)
    if duration is None:
        raise InvalidSpec(f"fault {text!r}: a {kind} needs a duration (+SECONDS)")
    if kind == "stall":
        if value is not None:
            raise InvalidSpec(f"fault {text!r}: a stall takes no value")
        return Stall(at, duration, applies)
    if value is None:
        raise InvalidSpec(f"fault {text!r}: a {kind} needs a value (=...)")
    if kind == "delay":
        return Delay(at, duration, value, applies)
    if kind == "jitter":
        return Jitter(at, duration, value, applies)
    return Cap(at, duration, value, applies)


def parse_faults(texts: Iterable[str], seed: int = 0) -> FaultPlan:
    """A plan from fault texts (each may hold several, comma-separated)."""
    faults = [parse_fault(part) for text in texts for part in text.split(",") if part.strip()]
    return FaultPlan(tuple(faults), seed)


# -- the asyncio proxy -------------------------------------------------------------------------------


@dataclass
class ProxyStats:
    """What the proxy did, times on the plan's clock."""

    connections: int = 0
    refused: int = 0
    accepted_at: list[float] = field(default_factory=list)
    dropped_at: list[float] = field(default_factory=list)
    bytes: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    #: the most bytes held back at once, per direction
    max_backlog: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})

    def accepted_after(self, t: float) -> float | None:
        """The first connection accepted after `t` (a reconnect after a drop)."""
        return next((a for a in self.accepted_at if a > t), None)


class _Pump:
    """One direction of one connection: read, time each segment, write at its release."""

    def __init__(
        self,
        proxy: FaultProxy,
        direction: Direction,
        schedule: LinkSchedule,
        src: asyncio.StreamReader,
        dst: asyncio.StreamWriter,
    ) -> None:
        self.proxy = proxy
        self.direction = direction
        self.schedule = schedule
        self.src = src
        self.dst = dst
        self.queue: deque[tuple[float, bytes]] = deque()  # (release on the loop's clock, bytes)
        self.backlog = 0
        self.eof = False
        self._more = asyncio.Event()
        self._room = asyncio.Event()

    async def read(self) -> None:
        proxy = self.proxy
        while True:
            while self.backlog >= proxy.buffer_bytes:
                self._room.clear()
                await self._room.wait()
            data = await self.src.read(65536)
            if not data:
                self.eof = True
                self._more.set()
                return
            origin = proxy.origin
            offset = 0
            if not proxy.begun:  # the plan waits for `begin()`: passed on as it comes
                self.queue.append((proxy.loop_time(), data))
            else:
                for release, n in self.schedule.segments(proxy.loop_time() - origin, len(data)):
                    self.queue.append((origin + release, data[offset : offset + n]))
                    offset += n
            self.backlog += len(data)
            stats = proxy.stats.max_backlog
            stats[self.direction] = max(stats[self.direction], self.backlog)
            self._more.set()

    async def write(self) -> None:
        while True:
            while not self.queue:
                if self.eof:
                    if self.dst.can_write_eof():
                        with contextlib.suppress(OSError):
                            self.dst.write_eof()
                    return
                self._more.clear()
                await self._more.wait()
            release, piece = self.queue.popleft()
            wait = release - self.proxy.loop_time()
            if wait > 0:
                await asyncio.sleep(wait)
            self.dst.write(piece)
            await self.dst.drain()
            self.backlog -= len(piece)
            self.proxy.stats.bytes[self.direction] += len(piece)
            self._room.set()

    async def run(self) -> None:
        reading = asyncio.create_task(self.read())
        try:
            await self.write()
            await reading
        finally:
            reading.cancel()
            await asyncio.gather(reading, return_exceptions=True)


class FaultProxy:
    """A TCP proxy on 127.0.0.1 in front of `upstream`, with the faults of `plan` (module docstring)."""

    def __init__(
        self,
        upstream: tuple[str, int],
        plan: FaultPlan | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        buffer_bytes: int = 64 * 1024,
        wait_for_begin: bool = False,
    ) -> None:
        self.upstream = upstream
        #: Whether the plan is running: from the start, or with `wait_for_begin` from `begin()`.
        self.begun = not wait_for_begin
        self.plan = plan or FaultPlan()
        self.host = host
        self._port = port
        self.buffer_bytes = buffer_bytes
        self.stats = ProxyStats()
        self.origin = 0.0  # the loop's time at which the plan's clock reads 0
        self.origin_monotonic = 0.0  # the same instant on `time.monotonic`
        self._server: asyncio.Server | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._moved = asyncio.Event()
        self._tasks: set[asyncio.Task[None]] = set()
        self._schedules: list[LinkSchedule] = []

    def loop_time(self) -> float:
        assert self._loop is not None
        return self._loop.time()

    def elapsed(self) -> float:
        """Now on the plan's clock."""
        return self.loop_time() - self.origin

    @property
    def port(self) -> int:
        assert self._server is not None, "the proxy has not started"
        return int(self._server.sockets[0].getsockname()[1])

    def url(self, path: str = "/ws") -> str:
        """The websocket URL of the upstream relay, through the proxy."""
        return f"ws://{self.host}:{self.port}{path}"

    def begin(self) -> None:
        """Start the plan's clock again, now."""
        now = self.loop_time()
        for schedule in self._schedules:
            schedule.shift(now - self.origin)
        self.origin = now
        self.begun = True
        self.origin_monotonic = time.monotonic()
        self._moved.set()
        self._moved = asyncio.Event()

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.origin = self._loop.time()
        self.origin_monotonic = time.monotonic()
        self._server = await asyncio.start_server(self._serve, self.host, self._port)

    async def stop(self) -> None:
        if self._server is not None:
            self._server.close()
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    async def __aenter__(self) -> FaultProxy:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        try:
            await self._connection(reader, writer)
        except asyncio.CancelledError:
            pass  # the proxy is stopping (asyncio's streams would log a cancelled handler as failed)
        finally:
            self._tasks.discard(task)

    async def _connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        accepted = self.loop_time()
        if self.begun and self.plan.refuses(accepted - self.origin):
            self.stats.refused += 1
            writer.transport.abort()
            return
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.upstream)
        except OSError:
            writer.transport.abort()
            return
        index = self.stats.connections
        self.stats.connections += 1
        self.stats.accepted_at.append(accepted - self.origin)
        schedules = (self.plan.schedule("up", index), self.plan.schedule("down", index))
        self._schedules.extend(schedules)
        pumps = [
            asyncio.create_task(_Pump(self, "up", schedules[0], reader, up_writer).run()),
            asyncio.create_task(_Pump(self, "down", schedules[1], up_reader, writer).run()),
        ]
        watch = asyncio.create_task(self._watch_drops(accepted))
        dropped = False
        try:
            waiting: set[asyncio.Task[None]] = {*pumps, watch}
            while any(p in waiting for p in pumps):
                done, waiting = await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
                if watch in done:
                    dropped = True
                    break
                if any(task.exception() is not None for task in done):
                    break  # a side reset or failed: the connection is over (a finished side half-closed)
        finally:
            # Both sockets are closed before anything is awaited: a proxy stopping cancels this task,
            # and a cancellation at an await below would otherwise leave them open.
            for task in [*pumps, watch]:
                task.cancel()
            for schedule in schedules:
                self._schedules.remove(schedule)
            if dropped:
                self.stats.dropped_at.append(self.elapsed())
                writer.transport.abort()
                up_writer.transport.abort()
            else:
                for w in (writer, up_writer):
                    w.close()
            await asyncio.gather(*pumps, watch, return_exceptions=True)
            for w in (writer, up_writer):
                with contextlib.suppress(Exception):
                    await w.wait_closed()

    async def _watch_drops(self, accepted: float) -> None:
        """Return at the plan's first drop after the connection was accepted (the plan's clock may move)."""
        while True:
            moved = self._moved
            drop = self.plan.next_drop(accepted - self.origin) if self.begun else None
            if drop is None:
                await moved.wait()
                continue
            wait = self.origin + drop - self.loop_time()
            if wait <= 0:
                return
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(moved.wait(), wait)
