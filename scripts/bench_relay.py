#!/usr/bin/env python3
"""Load benchmark of the call relay beside a bare websockets relay, on 127.0.0.1.

    .venv/bin/python scripts/bench_relay.py --calls 200 --duration 10 --json out/bench_relay.json

N two-party calls; each party sends 50 audio packets/s (realistic Opus size)
plus about 15 FU/expression events/s, paced from an absolute schedule, for a
bounded time. Two phases per relay, each relay in its own process:

- **paced**: the realistic load above. Reports the relay latency as docs/design.md section 5.4
  defines it, server receive -> peer receive (from probes the relay stamps
  on receipt, one per party a second), beside client send -> peer receive
  (which adds the time a frame waits in front of a busy relay), the server's
  own receive -> written histogram, delivered messages/s, server CPU, drops.
- **saturated**: every sender keeps a window of messages in flight and sends
  as fast as the relay lets it: the relay's message throughput. The lipsynch
  relay runs with its per-connection rate limits lifted for this phase only
  (they exist to stop floods, not to cap capacity).

With ``--relays lipsynch,cluster`` the same calls also run on N relay
processes (``--nodes``, default 2) sharing one redis-server (started here on
127.0.0.1, no persistence), the two parties of every call on different
nodes, so every frame crosses Redis: the "cluster" rows stand beside the
one-node "lipsynch" rows of the same run, with the added relay latency and
the throughput of both in the summary (server CPU is all nodes together;
Redis's own CPU is its column).

The bare relay pairs connections by path and forwards every frame with
`await peer.send(frame)`: no rooms, no tokens, no validation, no queues.

The load generator speaks websockets through a minimal hand-written client
(RFC 6455 frames over an asyncio protocol) so that on two cores most of one
core is left to the relay under test.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import math
import multiprocessing as mp
import os
import random
import struct
import sys
import time
from array import array
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

SECRET = b"bench-relay-secret-0123456789abcdef"
AUDIO_RATE = 50.0  # packets per second per party (20 ms Opus frames)
EVENT_RATE = 15.0  # FU + expression messages per second per party
OPUS_BYTES = 40  # 16 kbit/s Opus at 16 kHz, 20 ms frames (what the client sends)
TICK = 0.002  # the pacing loop's period; parties are spread over the 20 ms packet interval


# --------------------------------------------------------------------------- servers (child processes)


#: Paced senders add a probe after every PROBE_EVERY-th frame (about one a second); the lipsynch
#: relay stamps its receive time into probes, which gives the relay latency of docs/design.md section 5.4:
#: server receive to peer receive.
PROBE_EVERY = 65
PROBE_MARK = b"\xa4ping"

#: Which event loop the spawned processes run (set from --loop).
LOOP_ENV = "LIPSYNCH_BENCH_LOOP"


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def _serve_lipsynch(conn, unlimited: bool, redis_url: str | None = None) -> None:
    from lipsynch.server import RelayServer, ServerConfig

    overrides: dict[str, object] = {"redis_url": redis_url}
    if unlimited:
        overrides.update(rate_messages=1e9, rate_burst_messages=1e9, rate_bytes=1e12, rate_burst_bytes=1e12)
    config = ServerConfig(port=0, secret=SECRET, hello_timeout=30.0, idle_timeout=60.0, **overrides)

    async def main() -> None:
        server = RelayServer(config)
        await server.start()
        await _serve_control(conn, server.port, lambda: server.metrics.render())
        await server.stop("benchmark over")

    profile_to = os.environ.get("BENCH_RELAY_PROFILE")
    if profile_to:
        import cProfile

        cProfile.runctx("run_loop(main())", globals(), {"main": main, "run_loop": run_loop}, profile_to)
    else:
        run_loop(main())


def _serve_bare(conn, unlimited: bool, redis_url: str | None = None) -> None:
    from websockets.asyncio.server import serve
    from websockets.exceptions import ConnectionClosed

    pairs: dict[str, list] = {}

    async def handler(ws) -> None:
        members = pairs.setdefault(ws.request.path, [])
        members.append(ws)
        try:
            async for frame in ws:
                for other in members:
                    if other is not ws:
                        await other.send(frame)
        except ConnectionClosed:
            pass
        finally:
            members.remove(ws)

    async def main() -> None:
        async with serve(handler, "127.0.0.1", 0, compression=None, max_size=64 * 1024) as server:
            port = server.sockets[0].getsockname()[1]
            await _serve_control(conn, port, lambda: "")

    run_loop(main())


async def _serve_control(conn, port: int, metrics: Callable[[], str]) -> None:
    """Answer the parent over a pipe: port, CPU seconds and metrics on request, stop."""
    loop = asyncio.get_running_loop()
    conn.send(("port", port))
    while True:
        request = await loop.run_in_executor(None, conn.recv)
        if request == "cpu":
            conn.send(("cpu", _cpu_seconds()))
        elif request == "metrics":
            conn.send(("metrics", metrics()))
        else:
            conn.send(("bye", None))
            return


class ServerProcess:
    def __init__(self, kind: str, unlimited: bool, redis_url: str | None = None) -> None:
        ctx = mp.get_context("spawn")
        self.parent, child = ctx.Pipe()
        target = _serve_bare if kind == "bare" else _serve_lipsynch
        self.proc = ctx.Process(target=target, args=(child, unlimited, redis_url), daemon=True)
        self.proc.start()
        tag, self.port = self.parent.recv()
        assert tag == "port"

    def ask(self, what: str):
        self.parent.send(what)
        return self.parent.recv()[1]

    def stop(self) -> None:
        self.ask("stop")
        self.proc.join(10)


# --------------------------------------------------------------------------- a minimal websocket client


class RawClient(asyncio.Protocol):
    """An RFC 6455 client just big enough for the benchmark: binary frames, zero masking key."""

    def __init__(self, path: str, host: str, on_message: Callable[[bytes], None]) -> None:
        self.path, self.host, self.on_message = path, host, on_message
        self.buffer = bytearray()
        self.upgraded = asyncio.get_running_loop().create_future()
        self.closed = asyncio.get_running_loop().create_future()
        self.transport: asyncio.Transport | None = None
        self.writable = asyncio.Event()
        self.writable.set()

    def connection_made(self, transport) -> None:
        self.transport = transport
        key = base64.b64encode(os.urandom(16)).decode()
        transport.write(
            f"GET {self.path} HTTP/1.1\r\nHost: {self.host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )

    def pause_writing(self) -> None:
        self.writable.clear()

    def resume_writing(self) -> None:
        self.writable.set()

    def send(self, data: bytes) -> None:
        n = len(data)
        if n < 126:
            header = bytes((0x82, 0x80 | n)) + b"\0\0\0\0"
        else:
            header = bytes((0x82, 0x80 | 126)) + struct.pack("!H", n) + b"\0\0\0\0"
        assert self.transport is not None
        if not self.transport.is_closing():  # (a relay that closed this party: counted as "closed")
            self.transport.write(header + data)

    def close(self) -> None:
        """A close frame (1000); the transport closes when the server answers."""
        if self.transport is not None and not self.transport.is_closing():
            self.transport.write(b"\x88\x82\0\0\0\0\x03\xe8")

    def data_received(self, data: bytes) -> None:
        buf = self.buffer
        buf += data
        if not self.upgraded.done():
            end = buf.find(b"\r\n\r\n")
            if end < 0:
                return
            status = bytes(buf[:end]).split(b"\r\n", 1)[0]
            del buf[: end + 4]
            if b" 101 " not in status + b" ":
                self.upgraded.set_exception(ConnectionError(status.decode()))
                return
            self.upgraded.set_result(None)
        pos, size = 0, len(buf)
        while size - pos >= 2:
            b0, b1 = buf[pos], buf[pos + 1]
            length, start = b1 & 0x7F, pos + 2
            if length == 126:
                if size - pos < 4:
                    break
                length, start = (buf[pos + 2] << 8) | buf[pos + 3], pos + 4
            elif length == 127:
                if size - pos < 10:
                    break
                length, start = struct.unpack_from("!Q", buf, pos + 2)[0], pos + 10
            if size < start + length:
                break
            opcode = b0 & 0x0F
            payload = bytes(buf[start : start + length])
            pos = start + length
            if opcode == 2:
                self.on_message(payload)
            elif opcode == 9:  # ping -> pong
                assert self.transport is not None
                self.transport.write(bytes((0x8A, 0x80 | len(payload))) + b"\0\0\0\0" + payload)
            elif opcode == 8:
                if not self.closed.done():
                    self.closed.set_result(payload[:2])
                assert self.transport is not None
                self.transport.close()
        del buf[:pos]

    def connection_lost(self, exc) -> None:
        if not self.closed.done():
            self.closed.set_result(b"")
        if not self.upgraded.done():
            self.upgraded.set_exception(ConnectionError("connection lost during the handshake"))


# --------------------------------------------------------------------------- load generation (child process)


def _seq_offset(data: bytes) -> int:
    """Where the uint32 seq sits in our frames: third in a compact array, after "i" in a map."""
    if data[0] & 0xF0 == 0x90:  # [version/code, seq, ...]
        return 3
    return 10 + (data[6] & 0x1F)  # {"v": 1, "t": TYPE, "i": seq, ...}: the type's length varies


def _templates() -> tuple[bytes, bytes, bytes]:
    """Audio, FU-batch and expression frames as a lipsynch sender makes them, seq as a uint32.

    Audio and FU batches take the compact array form, expressions the map form.
    """
    from lipsynch.common.wire import Audio, Expr, FuBatch, encode

    marker = 0x00012345  # >= 2**16, so msgpack writes it as a uint32 that can be patched in place
    frames = (
        encode(Audio(marker, marker * 320 / 16000, bytes(OPUS_BYTES))),
        encode(FuBatch((marker, 1, -3, 97, 0, 25))),
        encode(Expr(marker, "smile", ((12.0, 0.0), (12.2, 0.8), (13.0, 0.0)))),
    )
    for data in frames:
        at = _seq_offset(data)
        assert data[at - 1 : at + 4] == b"\xce" + struct.pack("!I", marker), "unexpected frame layout"
    return frames


@dataclass
class Party:
    client: RawClient
    sent_at: list[float] = field(default_factory=list)
    received: int = 0
    in_flight: int = 0


async def _run_load(
    kind: str, ports: list[int], calls: int, duration: float, warmup: float, saturate: bool, window: int,
    mark: Callable[[str], None], go: Callable[[], object], prefix: str,
) -> dict:  # fmt: skip
    import msgpack

    from lipsynch.common.wire import SERVER_RX_PING, Hello, Ping, encode
    from lipsynch.server.auth.tokens import mint_token

    loop = asyncio.get_running_loop()
    audio_t, fu_t, expr_t = _templates()
    latencies: list[float] = []
    relay_latencies: list[float] = []  # server receive -> peer receive, from the relay's probe stamps
    measuring = False
    clock = time.perf_counter
    unpack_seq = struct.Struct("!I").unpack_from
    parties: list[Party] = []

    def make_receiver(me: int) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            if len(parties) <= (me | 1):
                return  # a welcome before the call is seated
            if PROBE_MARK in data[:24]:  # a probe: the relay stamped when it received it
                if measuring:
                    stamps = msgpack.unpackb(data)["st"]
                    if SERVER_RX_PING in stamps:
                        relay_latencies.append(time.time() - stamps[SERVER_RX_PING])
                return
            peer = parties[me ^ 1]
            mine = parties[me]
            at = _seq_offset(data) if len(data) >= 8 else 0  # (welcome and peer-joined are not ours)
            if at and len(data) >= at + 4 and data[at - 1] == 0xCE:
                seq = unpack_seq(data, at)[0]
                if seq < len(peer.sent_at):
                    peer.in_flight -= 1
                    if measuring:
                        latencies.append(clock() - peer.sent_at[seq])
                        mine.received += 1

        return on_message

    async def open_party(index: int, room: str) -> Party:
        # The parties of call c sit on nodes c and c + 1 (of one: the same; of several: different).
        port = ports[(index // 2 + index % 2) % len(ports)]
        path = f"/bare/{room}" if kind == "bare" else "/ws"
        _, client = await loop.create_connection(
            lambda: RawClient(path, f"127.0.0.1:{port}", make_receiver(index)), "127.0.0.1", port
        )
        await client.upgraded
        if kind != "bare":
            client.send(encode(Hello(room, mint_token(SECRET, room), f"p{index}")))
        return Party(client)

    for call in range(calls):
        room = f"bench{prefix}-{call}"
        parties.append(await open_party(2 * call, room))
        parties.append(await open_party(2 * call + 1, room))
    await asyncio.sleep(0.5 if len(ports) == 1 else 1.5)  # let the relays seat everyone before timing
    mark("ready")
    await loop.run_in_executor(None, go)  # every load process starts its clock together

    def frame_for(party: Party, k: int) -> bytes:
        seq = len(party.sent_at)
        # 50 audio : 10 FU batches : 5 expressions
        template = audio_t if k % 13 < 10 else (fu_t if k % 13 < 12 else expr_t)
        data = bytearray(template)
        struct.pack_into("!I", data, _seq_offset(template), seq)
        return bytes(data)

    events_per_tick = EVENT_RATE / AUDIO_RATE
    sent = 0
    start = clock()
    end = start + warmup + duration
    cpu0 = 0.0
    t_measure = start + warmup
    if saturate:
        counters = [0] * len(parties)
        while (now := clock()) < end:
            if not measuring and now >= t_measure:
                measuring, cpu0 = True, _cpu_seconds()
                mark("start")
            for i, party in enumerate(parties):
                while party.in_flight < window and party.client.writable.is_set():
                    party.client.send(frame_for(party, counters[i]))
                    party.sent_at.append(clock())
                    party.in_flight += 1
                    counters[i] += 1
                    sent += 1
            await asyncio.sleep(0)
    else:
        # Parties of real calls are not in step: each starts its event credit and its probe count at its
        # own (seeded) phase, so their FU/expression frames and probes do not all leave in the same
        # tick of every second (in step, every probe measured the relay in the middle of a burst).
        phases = random.Random(len(parties))
        credit = [phases.random() for _ in parties]
        probe_phase = [phases.randrange(PROBE_EVERY) for _ in parties]
        slots = max(1, round(1.0 / AUDIO_RATE / TICK))
        tick = 0
        while True:
            due = start + tick * TICK
            now = clock()
            await asyncio.sleep(max(0.0, due - now))  # yields to incoming frames even when behind
            if due >= end:
                break
            if not measuring and due >= t_measure:
                measuring, cpu0 = True, _cpu_seconds()
                mark("start")
            for i in range(tick % slots, len(parties), slots):
                party = parties[i]
                party.client.send(frame_for(party, 0))
                party.sent_at.append(clock())
                if (len(party.sent_at) + probe_phase[i]) % PROBE_EVERY == 0:  # not load: one a second
                    party.client.send(encode(Ping(len(party.sent_at), {"tx": time.time()})))
                credit[i] += events_per_tick
                while credit[i] >= 1.0:
                    credit[i] -= 1.0
                    party.client.send(frame_for(party, 10 + len(party.sent_at) % 3))  # 2 FU : 1 expr
                    party.sent_at.append(clock())
                sent += 1
            tick += 1
    measuring = False
    cpu = _cpu_seconds() - cpu0
    mark("end")
    await asyncio.sleep(0.3)  # let in-flight frames land (they are not counted)
    received = sum(p.received for p in parties)
    closed = [p.client.closed.result() for p in parties if p.client.closed.done()]
    if closed:
        codes = sorted({int.from_bytes(c[:2], "big") if len(c) >= 2 else 0 for c in closed})
        print(f"bench_relay: the relay closed {len(closed)} parties during the run (codes {codes})",
              file=sys.stderr, flush=True)  # fmt: skip
    for party in parties:
        party.client.close()
    await asyncio.gather(*(p.client.closed for p in parties))
    return {
        "received": received,
        "latencies": array("d", latencies).tobytes(),
        "load_cpu_s": cpu,
        "relay_latencies": array("d", relay_latencies).tobytes(),
    }


def _quantiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}

    def q(p: float) -> float:
        return values[min(len(values) - 1, int(p * len(values)))] * 1000.0

    return {"p50": q(0.50), "p99": q(0.99), "max": values[-1] * 1000.0}


def run_loop(coro):
    """Run `coro` on the event loop every process of this benchmark uses (--loop)."""
    if os.environ.get(LOOP_ENV, "uvloop") == "uvloop":
        try:
            import uvloop
        except ImportError:
            pass
        else:
            return uvloop.run(coro)
    return asyncio.run(coro)


def _load_process(conn, index, kind, ports, calls, duration, warmup, saturate, window) -> None:
    result = run_loop(_run_load(kind, ports, calls, duration, warmup, saturate, window,
                                   lambda tag: conn.send((tag, None)), conn.recv, str(index)))  # fmt: skip
    conn.send(("result", result))


# --------------------------------------------------------------------------- orchestration


@dataclass
class PhaseResult:
    relay: str
    phase: str
    calls: int
    messages_per_s: float
    latency_p50_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    server_cpu_pct: float
    load_cpu_pct: float
    drops: int
    server_p50_ms: float | None = None
    server_p99_ms: float | None = None
    relay_p50_ms: float | None = None  # server receive -> peer receive (probes; lipsynch relay only)
    relay_p99_ms: float | None = None
    redis_cpu_pct: float | None = None  # the cluster's redis-server
    nodes: int = 1
    #: Cluster: frames (and joins, leaves) per PUBLISH, over the whole phase.
    records_per_publish: float | None = None
    #: Cluster: sender's node receiving a frame -> receiver's node reading it from Redis (bucket bounds).
    transit_p50_ms: float | None = None
    transit_p99_ms: float | None = None
    #: Cluster: a PUBLISH written -> Redis's reply read (bucket bounds).
    publish_p50_ms: float | None = None
    publish_p99_ms: float | None = None

    @property
    def per_cpu_second(self) -> float:
        """Messages relayed per second of server CPU: capacity, robust to other load on the machine."""
        return self.messages_per_s / max(self.server_cpu_pct / 100.0, 1e-9)


def _metric_sum(text: str, name: str) -> float:
    total = 0.0
    for line in text.splitlines():
        if line.startswith(name) and not line.startswith("#"):
            total += float(line.rsplit(" ", 1)[1])
    return total


def _histogram_quantiles(text: str, name: str = "relay_latency_seconds") -> tuple[float | None, float | None]:
    """p50 and p99 (ms, bucket bounds) of histogram `name` (the texts of several nodes are summed)."""
    by_bound: dict[float, float] = {}
    for line in text.splitlines():
        if line.startswith(f"lipsynch_{name}_bucket"):
            le = line.split('le="', 1)[1].split('"', 1)[0]
            bound = math.inf if le == "+Inf" else float(le)
            by_bound[bound] = by_bound.get(bound, 0.0) + float(line.rsplit(" ", 1)[1])
    buckets = sorted(by_bound.items())
    if not buckets or buckets[-1][1] == 0:
        return None, None
    total = buckets[-1][1]

    def q(p: float) -> float:
        for bound, cumulative in buckets:
            if cumulative >= p * total:
                return bound * 1000.0
        return math.inf

    return q(0.5), q(0.99)


class RedisServer:
    """A redis-server of the benchmark's own on 127.0.0.1 at a free port, no persistence."""

    def __init__(self) -> None:
        import shutil
        import socket
        import subprocess

        if shutil.which("redis-server") is None:
            raise SystemExit("bench_relay: error: the cluster relay needs redis-server "
                             "(scripts/bootstrap.sh installs it)")  # fmt: skip
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.proc = subprocess.Popen(["redis-server", "--port", str(self.port), "--bind", "127.0.0.1",
                                      "--save", "", "--appendonly", "no", "--loglevel", "warning"],
                                     stdout=subprocess.DEVNULL)  # fmt: skip
        deadline = time.monotonic() + 10
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(16).startswith(b"+PONG"):
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise SystemExit("bench_relay: error: redis-server did not start")
            time.sleep(0.05)
        self.url = f"redis://127.0.0.1:{self.port}/0"

    def cpu(self) -> float:
        """CPU seconds redis-server has used (from /proc)."""
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(10)


class Relays:
    """One relay process, or `nodes` of them sharing a Redis (relay "cluster"): asked together."""

    def __init__(self, relay: str, unlimited: bool, nodes: int) -> None:
        self.redis = RedisServer() if relay == "cluster" else None
        url = self.redis.url if self.redis is not None else None
        count = nodes if relay == "cluster" else 1
        self.servers = [ServerProcess(relay, unlimited, url) for _ in range(count)]
        self.ports = [s.port for s in self.servers]

    def ask(self, what: str):
        answers = [s.ask(what) for s in self.servers]
        return sum(answers) if what == "cpu" else "\n".join(answers)

    def redis_cpu(self) -> float:
        return self.redis.cpu() if self.redis is not None else 0.0

    def stop(self) -> None:
        for server in self.servers:
            server.stop()
        if self.redis is not None:
            self.redis.stop()


def run_phase(relay: str, phase: str, args: argparse.Namespace) -> PhaseResult:
    server = Relays(relay, unlimited=(phase == "saturated"), nodes=args.nodes)
    try:
        before = server.ask("metrics")
        ctx = mp.get_context("spawn")
        procs = max(1, min(args.load_procs, args.calls))
        shares = [args.calls // procs + (1 if i < args.calls % procs else 0) for i in range(procs)]
        loaders = []
        for index, share in enumerate(shares):
            parent, child = ctx.Pipe()
            load_args = (child, index, relay, server.ports, share, args.duration, args.warmup)
            loader = ctx.Process(target=_load_process, args=(*load_args, phase == "saturated", args.window))
            loader.start()
            loaders.append((loader, parent))

        def expect(tag: str) -> list:
            out = []
            for _, pipe in loaders:
                got, value = pipe.recv()
                assert got == tag, (got, tag)
                out.append(value)
            return out

        expect("ready")
        for _, pipe in loaders:
            pipe.send("go")
        expect("start")
        cpu_before, redis_before, t0 = server.ask("cpu"), server.redis_cpu(), time.perf_counter()
        expect("end")
        cpu_after, elapsed = server.ask("cpu"), time.perf_counter() - t0
        redis_cpu = server.redis_cpu() - redis_before
        results = expect("result")
        for loader, _ in loaders:
            loader.join(10)
        after = server.ask("metrics")
    finally:
        server.stop()
    drops = _metric_sum(after, "lipsynch_drops_total") - _metric_sum(before, "lipsynch_drops_total")
    if drops:
        reasons: dict[str, float] = {}
        for line in after.splitlines():
            if line.startswith("lipsynch_drops_total{"):
                reason = line.split('reason="', 1)[1].split('"', 1)[0]
                reasons[reason] = reasons.get(reason, 0.0) + float(line.rsplit(" ", 1)[1])
        why = ", ".join(f"{k} {int(v)}" for k, v in sorted(reasons.items()))
        print(f"bench_relay: {relay} dropped {int(drops)} frames (by reason, since start: {why})",
              file=sys.stderr)  # fmt: skip
    publishes = _metric_sum(after, "lipsynch_redis_publishes_total") - _metric_sum(
        before, "lipsynch_redis_publishes_total"
    )
    records = _metric_sum(after, 'lipsynch_cross_node_messages_total{direction="out"}') - _metric_sum(
        before, 'lipsynch_cross_node_messages_total{direction="out"}'
    )
    p50, p99 = _histogram_quantiles(after)
    # Where a cross-node frame's time goes (the nodes' own histograms, since start; bucket bounds):
    # the sender's node taking it to the receiver's node reading it, and a PUBLISH's reply.
    transit = _histogram_quantiles(after, "cross_node_transit_seconds")
    publish = _histogram_quantiles(after, "redis_publish_seconds")
    latencies: list[float] = []
    for result in results:
        latencies.extend(array("d", result["latencies"]))
    latencies.sort()
    lat = _quantiles(latencies)
    relayed: list[float] = sorted(v for r in results for v in array("d", r.get("relay_latencies", b"")))
    rel = _quantiles(relayed) if relayed else {"p50": None, "p99": None}
    return PhaseResult(
        relay=relay, phase=phase, calls=args.calls,
        messages_per_s=sum(r["received"] for r in results) / args.duration,
        latency_p50_ms=lat["p50"], latency_p99_ms=lat["p99"], latency_max_ms=lat["max"],
        server_cpu_pct=100.0 * (cpu_after - cpu_before) / max(elapsed, 1e-9),
        load_cpu_pct=100.0 * sum(r["load_cpu_s"] for r in results) / args.duration,
        drops=int(drops), server_p50_ms=p50 if relay != "bare" else None,
        server_p99_ms=p99 if relay != "bare" else None,
        relay_p50_ms=rel["p50"], relay_p99_ms=rel["p99"],
        redis_cpu_pct=100.0 * redis_cpu / max(elapsed, 1e-9) if relay == "cluster" else None,
        nodes=len(server.ports),
        records_per_publish=records / publishes if publishes else None,
        transit_p50_ms=transit[0], transit_p99_ms=transit[1],
        publish_p50_ms=publish[0], publish_p99_ms=publish[1],
    )  # fmt: skip


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def print_table(results: list[PhaseResult]) -> None:
    head = (f"{'relay':<9} {'phase':<10} {'calls':>5} {'msg/s':>9} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} "
            f"{'srv p50':>7} {'srv p99':>7} {'rly p50':>7} {'rly p99':>7} {'srv CPU':>7} {'msg/CPU-s':>9} "
            f"{'load CPU':>8} {'redis CPU':>9} "
            f"{'drops':>6}")  # fmt: skip
    print(head)
    print("-" * len(head))
    for r in results:
        name = f"{r.relay}x{r.nodes}" if r.relay == "cluster" else r.relay
        redis = f"{r.redis_cpu_pct:.0f}%" if r.redis_cpu_pct is not None else "-"
        print(
            f"{name:<9} {r.phase:<10} {r.calls:>5} {r.messages_per_s:>9.0f} {_fmt(r.latency_p50_ms):>7} "
            f"{_fmt(r.latency_p99_ms):>7} {_fmt(r.latency_max_ms, 1):>7} {_fmt(r.server_p50_ms):>7} "
            f"{_fmt(r.server_p99_ms):>7} {_fmt(r.relay_p50_ms):>7} {_fmt(r.relay_p99_ms):>7} "
            f"{r.server_cpu_pct:>6.0f}% {r.per_cpu_second:>9.0f} "
            f"{r.load_cpu_pct:>7.0f}% {redis:>9} {r.drops:>6}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--calls", type=int, default=200, help="concurrent two-party calls (default 200)")
    parser.add_argument(
        "--duration", type=float, default=10.0, help="measured seconds per phase (default 10)"
    )
    parser.add_argument("--warmup", type=float, default=2.0, help="unmeasured seconds first (default 2)")
    parser.add_argument(
        "--window", type=int, default=8, help="saturated phase: messages in flight per sender (default 8)"
    )
    parser.add_argument("--phases", default="paced,saturated", help="comma-separated: paced, saturated")
    parser.add_argument("--relays", default="lipsynch,bare",
                        help="comma-separated: lipsynch (one process), cluster (--nodes processes sharing "
                             "a Redis, each call's parties on different ones), bare")  # fmt: skip
    parser.add_argument("--nodes", type=int, default=2, help="relay processes of the cluster (default 2)")
    parser.add_argument(
        "--load-procs", type=int, default=2, help="load-generator processes sharing the calls (default 2)"
    )
    parser.add_argument("--repeat", type=int, default=1, help="rounds per relay, alternating (default 1)")
    parser.add_argument(
        "--loop",
        choices=("uvloop", "asyncio"),
        default="uvloop",
        help="event loop of the relays and the load processes (default uvloop, as "
        "'lipsynch server' runs when uvloop is installed)",
    )
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    unknown = {r for r in args.relays.split(",") if r} - {"lipsynch", "cluster", "bare"}
    if unknown or args.nodes < 1 or args.calls < 1:
        parser.error(f"unknown relay {sorted(unknown)[0]!r}" if unknown else "--nodes, --calls: at least 1")
    os.environ[LOOP_ENV] = args.loop  # the spawned relay and load processes read it
    results: list[PhaseResult] = []
    phases = [p for p in args.phases.split(",") if p]
    relays = [r for r in args.relays.split(",") if r]
    for phase in phases:
        for round_ in range(args.repeat):
            for relay in relays:
                print(f"bench_relay: {relay} relay, {phase}, {args.calls} calls, {args.duration:g} s "
                      f"(round {round_ + 1} of {args.repeat}) ...", file=sys.stderr, flush=True)  # fmt: skip
                results.append(run_phase(relay, phase, args))
    print_table(results)
    summary: dict[str, object] = {}
    # On a shared machine other work only ever slows a run down: the best round is the least disturbed.
    best: dict[tuple[str, str], PhaseResult] = {}
    for r in results:
        key = (r.relay, r.phase)
        better = (r.messages_per_s > best[key].messages_per_s if r.phase == "saturated"
                  else r.latency_p99_ms < best[key].latency_p99_ms) if key in best else True  # fmt: skip
        if better:
            best[key] = r
    if ("lipsynch", "saturated") in best and ("bare", "saturated") in best:
        ours, bare = best[("lipsynch", "saturated")], best[("bare", "saturated")]
        ratio = ours.messages_per_s / max(bare.messages_per_s, 1.0)
        summary["throughput_msgs"] = {"lipsynch": ours.messages_per_s, "bare": bare.messages_per_s}
        summary["throughput_vs_bare"] = ratio
        per_cpu = ours.per_cpu_second / max(bare.per_cpu_second, 1.0)
        summary["per_cpu_second_vs_bare"] = per_cpu
        print(
            f"\nsaturated (best of {args.repeat}): lipsynch {ours.messages_per_s:.0f} msg/s, bare "
            f"{bare.messages_per_s:.0f} msg/s: {100 * ratio:.0f} % of the bare relay's (target >= 70 %); "
            f"per server CPU-second: {ours.per_cpu_second:.0f} vs {bare.per_cpu_second:.0f} "
            f"= {100 * per_cpu:.0f} %"
        )
    if ("lipsynch", "paced") in best:
        paced = best[("lipsynch", "paced")]
        offered = args.calls * 2 * (AUDIO_RATE + EVENT_RATE)
        summary["paced"] = asdict(paced)
        print(
            f"paced (best of {args.repeat}): {args.calls} calls, lipsynch relay: relay latency (server "
            f"receive -> peer receive) p50 {_fmt(paced.relay_p50_ms)} ms p99 {_fmt(paced.relay_p99_ms)} ms "
            f"(target <= 10 ms); client send -> peer receive p50 {paced.latency_p50_ms:.2f} ms "
            f"p99 {paced.latency_p99_ms:.2f} ms; server CPU {paced.server_cpu_pct:.0f} %, "
            f"{paced.messages_per_s:.0f} of {offered:.0f} offered msg/s delivered, {paced.drops} drops"
        )
    if ("cluster", "paced") in best and ("lipsynch", "paced") in best:
        one, many = best[("lipsynch", "paced")], best[("cluster", "paced")]
        added = (many.relay_p99_ms or math.nan) - (one.relay_p99_ms or math.nan)
        summary["cluster_paced"] = {"nodes": many.nodes, "relay_p99_ms": many.relay_p99_ms,
                                    "one_node_relay_p99_ms": one.relay_p99_ms, "added_p99_ms": added,
                                    "drops": many.drops, "messages_per_s": many.messages_per_s,
                                    "one_node_messages_per_s": one.messages_per_s,
                                    "transit_p50_ms": many.transit_p50_ms,
                                    "transit_p99_ms": many.transit_p99_ms,
                                    "server_cpu_pct": many.server_cpu_pct,
                                    "one_node_server_cpu_pct": one.server_cpu_pct}  # fmt: skip
        print(
            f"cluster, paced: {args.calls} calls split across {many.nodes} relays: relay latency p50 "
            f"{_fmt(many.relay_p50_ms)} ms p99 {_fmt(many.relay_p99_ms)} ms vs one node p99 "
            f"{_fmt(one.relay_p99_ms)} ms: {_fmt(added)} ms added (target <= 5 ms), {many.drops} drops; "
            f"{many.messages_per_s:.0f} msg/s delivered (one node {one.messages_per_s:.0f}); Redis CPU "
            f"{_fmt(many.redis_cpu_pct, 0)} %, {_fmt(many.records_per_publish, 1)} frames per PUBLISH; "
            f"node to node through Redis p50 <= {_fmt(many.transit_p50_ms)} ms "
            f"p99 <= {_fmt(many.transit_p99_ms)} ms, "
            f"PUBLISH reply p50 <= {_fmt(many.publish_p50_ms)} ms p99 <= {_fmt(many.publish_p99_ms)} ms; "
            f"server CPU {many.server_cpu_pct:.0f} % (one node {one.server_cpu_pct:.0f} %)"
        )
    if ("cluster", "saturated") in best and ("lipsynch", "saturated") in best:
        one, many = best[("lipsynch", "saturated")], best[("cluster", "saturated")]
        summary["cluster_saturated"] = {"nodes": many.nodes, "messages_per_s": many.messages_per_s,
                                        "one_node_messages_per_s": one.messages_per_s}  # fmt: skip
        share = 100 * many.messages_per_s / max(one.messages_per_s, 1.0)
        print(
            f"cluster, saturated: {many.messages_per_s:.0f} msg/s across {many.nodes} relays through Redis, "
            f"one node {one.messages_per_s:.0f} msg/s ({share:.0f} %)"
        )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = [{**asdict(r), "per_cpu_second": r.per_cpu_second} for r in results]
        payload = {"config": vars(args), "cores": os.cpu_count(), "results": rows,
                   "summary": summary}  # fmt: skip
        path.write_text(json.dumps(payload, indent=2, default=str) + "\n")
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
