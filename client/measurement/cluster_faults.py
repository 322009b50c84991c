"""Faults of a cluster in a cross-relay call, made for real, and what each cost the receiver.

A redis-server of its own (127.0.0.1, a free port, no persistence: a
restart comes back empty, as a Redis without persistence does) and two
`lipsynch server --redis` processes, relay 1 and relay 2. Party A, a
`lipsynch call` process, sends the audio file through relay 1; party B, in
this process, joins through relay 2 and records what it shows and plays,
as in `fault_call`, whose call, figures and plan's clock this reuses (B's
link goes through a fault proxy that adds no fault). `run_cluster_call`
makes the faults it is given, each some seconds into A's speech:

- **redis-restart**: Redis stopped (SIGTERM, as a service manager restarts
  it) and started again at once, empty;
- **redis-gone**: Redis stopped, and started again `gone_s` (10 s) later;
- **relay-kill**: relay 1 killed (SIGKILL); A, given both relays' URLs,
  comes back through relay 2.

`back` (where the figures count "after" from) is when Redis answers again,
or, for the kill, when B is told that A has joined again. `run_row` runs
one of the benchmark's `ROWS` (`none`, `redis-restart`, `redis-gone-10s`,
`relay-kill`; the fault `FAULT_AT` s in) and returns
`fault_call.fault_figures` (whose `reached_another_room` is what reached
two bystanders here, each alone in a room of its own on one relay: must be
0) with, besides: the refusals with 1013 and 4003
that the relays logged (A's, while it reconnected); when the fault's cause
was gone; `fu_late_p50_*_ms`, the media time heard when each FU arrived
minus its start, before the fault and from 1 s after `back` (an FU stream
out of step after a lost batch makes every later FU late by what was lost).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lipsynch.client.call.participant import Participant
from lipsynch.common.errors import CallError
from lipsynch.common.events import FuEvent

from .bystander import Bystander
from .fault_call import ExternalRelays, FaultCall, FaultCallOptions, Progress, fault_figures, run_fault_call
from .fault_proxy import FaultProxy

FAULT_AT = 6.0
REDIS_GONE_S = 10.0
FAULT_KINDS = ("redis-restart", "redis-gone", "relay-kill")
#: The benchmark's rows: name -> the faults made (kind, seconds into A's speech).
ROWS: dict[str, tuple[tuple[str, float], ...]] = {
    "none": (),
    "redis-restart": (("redis-restart", FAULT_AT),),
    "redis-gone-10s": (("redis-gone", FAULT_AT),),
    "relay-kill": (("relay-kill", FAULT_AT),),
}
SECRET = "cluster-faults-secret-0123456789abcdef"
#: How long a relay or Redis may take to start on a loaded machine.
START_TIMEOUT = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def redis_answers(port: int, timeout: float = 0.5) -> bool:
    """True when a Redis on 127.0.0.1:port answers PING."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
            s.sendall(b"PING\r\n")
            return s.recv(16).startswith(b"+PONG")
    except OSError:
        return False


class RedisServer:
    """A redis-server on a port of its own; `stop()` (SIGTERM) and `start()` again on the same port, empty."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "no", "--loglevel", "warning"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + START_TIMEOUT
        while not redis_answers(self.port):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise CallError(f"redis-server did not start on port {self.port}")
            time.sleep(0.01)

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            self.proc.wait(10)
        self.proc = None


class RelayNode:
    """`lipsynch server --redis URL` on a free port; its log goes to a file (read for its URL)."""

    def __init__(self, redis_url: str, secret_file: Path, log: Path) -> None:
        self.log = log
        args = [sys.executable, "-m", "lipsynch.client.cli", "server", "--host", "127.0.0.1", "--port", "0",
                "--secret-file", str(secret_file), "--redis", redis_url]  # fmt: skip
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with log.open("wb") as out:
            self.proc = subprocess.Popen(
                args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=out, env=env
            )
        self.url = ""
        deadline = time.monotonic() + START_TIMEOUT
        while not self.url:
            text = log.read_text(errors="replace")
            for line in text.splitlines():
                if "lipsynch relay on " in line:
                    self.url = line.split("lipsynch relay on ", 1)[1].split()[0]
            if self.url:
                break
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise CallError(f"a relay did not start: {text[-400:]}")
            time.sleep(0.05)
        self.port = int(self.url.rsplit(":", 1)[1].split("/", 1)[0])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


@dataclass
class Cluster:
    """A Redis and two relays sharing rooms through it."""

    redis: RedisServer
    relays: list[RelayNode]
    secret: bytes
    secret_file: Path

    def token(self, room: str) -> str:
        from lipsynch.server.auth.tokens import mint_token

        return mint_token(self.secret, room)

    def revive(self) -> None:
        """Start again, on new ports, the relays that were killed (for a caller that needs both)."""
        for i, node in enumerate(self.relays):
            if node.proc.poll() is not None:
                again = node.log.with_suffix(".again.log")
                self.relays[i] = RelayNode(self.redis.url, self.secret_file, again)


@contextlib.contextmanager
def cluster(folder: Path, relays: int = 2) -> Iterator[Cluster]:
    """Start Redis and `relays` relays (their logs in `folder`); stop them all at the end."""
    folder.mkdir(parents=True, exist_ok=True)
    secret_file = folder / "cluster-secret"
    secret_file.write_text(SECRET + "\n")
    redis = RedisServer()
    nodes: list[RelayNode] = []
    try:
        redis.start()
        for i in range(relays):
            nodes.append(RelayNode(redis.url, secret_file, folder / f"relay{i + 1}.log"))
        yield Cluster(redis, nodes, SECRET.encode(), secret_file)
    finally:
        for node in nodes:
            node.stop()
        redis.stop(signal.SIGKILL)


@dataclass
class FaultTimes:
    """One fault made during the call: its kind, when it began and when its cause was gone (the
    plan's clock; `back` None: it never was)."""

    kind: str
    at: float
    start: float | None = None
    back: float | None = None


async def _make_fault(
    fault: FaultTimes, c: Cluster, b: Participant, proxy: FaultProxy, gone_s: float
) -> None:
    await asyncio.sleep(max(0.0, fault.at - proxy.elapsed()))
    fault.start = proxy.elapsed()
    if fault.kind in ("redis-restart", "redis-gone"):
        await asyncio.to_thread(c.redis.stop)
        if fault.kind == "redis-gone":
            await asyncio.sleep(max(0.0, fault.start + gone_s - proxy.elapsed()))
        await asyncio.to_thread(c.redis.start)
        fault.back = proxy.elapsed()
    elif fault.kind == "relay-kill":
        joined = b.receiver.stats.peer_joined
        await asyncio.to_thread(c.relays[0].kill)
        while b.receiver.stats.peer_joined == joined:  # B is told A is back (through relay 2)
            await asyncio.sleep(0.01)
        fault.back = proxy.elapsed()
    else:
        raise CallError(f"unknown fault {fault.kind!r}; faults: {', '.join(FAULT_KINDS)}")


@dataclass
class ClusterFaultCall:
    """One call, the faults made in it, and what the bystanders got."""

    name: str
    call: FaultCall
    faults: list[FaultTimes]
    bystanders: list[Bystander]
    #: the other parties' own accounts: the relays' logs
    logs: list[Path] = field(default_factory=list)
    #: per FU B received (its first revision): (arrival, its start, the media time heard then); the
    #: pacing clock and media seconds
    fu_arrivals: list[tuple[float, float, float]] = field(default_factory=list)

    def fu_lateness(self, a: float, b: float) -> list[float]:
        """For the FUs that arrived between a and b (the plan's clock): the media time heard when each
        arrived minus its start (positive: its start had been heard already). An FU stream decoded
        out of step after a lost batch puts every later FU that much earlier: late by what was lost."""
        origin = self.call.origin
        return [heard - start for at, start, heard in self.fu_arrivals if a <= at - origin < b]

    def window(self, index: int = 0) -> tuple[float, float]:
        """(start, back) of fault `index` on the plan's clock (back: its start when it never came)."""
        fault = self.faults[index]
        start = fault.start if fault.start is not None else fault.at
        return start, fault.back if fault.back is not None else start


async def run_cluster_call(
    faults: Sequence[tuple[str, float]],
    audio: Path,
    out: Path,
    progress: Progress | None = None,
    *,
    name: str = "",
    size: tuple[int, int] = (640, 480),
    gone_s: float = REDIS_GONE_S,
    running: Cluster | None = None,
) -> ClusterFaultCall:
    """A cross-relay call with `faults` ((kind, seconds into A's speech), kinds `FAULT_KINDS`) made in
    it; B's recording is `out / "call.mp4"`, the figures count from the first fault. The call has a
    cluster of its own, or uses `running` (a relay it kills stays dead)."""
    room = "cluster-faults"
    made = [FaultTimes(kind, at) for kind, at in faults]
    with contextlib.nullcontext(running) if running is not None else cluster(out) as c:
        first, second = c.relays
        kill = any(f.kind == "relay-kill" for f in made)
        a_servers = (first.url, second.url) if kill else (first.url,)
        # a bystander alone in a room of its own on each relay (`fault_call` runs them)
        elsewhere = tuple((r.url, f"elsewhere-{i + 1}", c.token(f"elsewhere-{i + 1}"))
                          for i, r in enumerate(c.relays))  # fmt: skip
        relays = ExternalRelays(("127.0.0.1", second.port), a_servers, c.token(room), elsewhere)

        receiver: list[Participant] = []
        arrivals: list[tuple[float, float, float]] = []

        async def make(b: Participant, proxy: FaultProxy) -> None:
            receiver.append(b)
            _tap_fus(b, arrivals)
            for fault in made:
                await _make_fault(fault, c, b, proxy, gone_s)

        options = FaultCallOptions(
            audio, out, nominal=(FAULT_AT, FAULT_AT), width=size[0], height=size[1], room=room,
            relays=relays, during=make,
        )  # fmt: skip
        try:
            call = await run_fault_call(options, progress)
        except CallError as exc:
            if not receiver:
                raise
            b = receiver[0]  # what B's call ended on says why
            raise CallError(f"{exc} (B: {b.result.ended_by or 'failed'}; its peer: "
                            f"{b.receiver.stats.peer_left or 'there'})") from None  # fmt: skip
    row = ClusterFaultCall(name, call, made, call.bystanders, [r.log for r in c.relays], arrivals)
    if made:  # the figures count "after" from when the fault's cause was gone
        call.options.nominal = row.window(0)
    return row


def _tap_fus(b: Participant, out: list[tuple[float, float, float]]) -> None:
    """Record (arrival, start, media time heard) of each FU B's receiver takes, first revisions only."""
    playout = b.receiver.playout
    take = playout.on_fu
    seen: set[int] = set()

    def on_fu(event: FuEvent, arrival: float) -> None:
        take(event, arrival)
        if event.seq not in seen:
            seen.add(event.seq)
            out.append((arrival, event.start, playout.media_time()))

    playout.on_fu = on_fu  # type: ignore[method-assign]  # a measuring tap on this one receiver


def _log(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def _p50_ms(values: list[float]) -> float | None:
    return round(statistics.median(values) * 1000, 1) if values else None


def cluster_figures(row: ClusterFaultCall, *, pixels: bool = True) -> dict[str, Any]:
    """`fault_call.fault_figures` around the first fault, and what reached another room, A's
    refusals, when the fault's cause was gone."""
    figures = fault_figures(row.call, pixels=pixels)
    err = row.call.sender_stderr
    start, back = row.window(0) if row.faults else (FAULT_AT, FAULT_AT)
    until = row.window(1)[0] if len(row.faults) > 1 else 1e9
    figures.update(
        {
            "fu_late_p50_before_ms": _p50_ms(row.fu_lateness(0.0, start)),
            "fu_late_p50_after_ms": _p50_ms(row.fu_lateness(back + 1.0, until)),
            "row": row.name,
            "back_after_s": round(back - start, 2) if row.faults and row.faults[0].back is not None else None,
            # (the relays log every refusal; a client retries a full room without a word)
            "a_refused_1013": sum(_log(path).count(" closed 1013 ") for path in row.logs),
            "a_refused_4003": sum(_log(path).count(" closed 4003 ") for path in row.logs),
            "a_stderr_tail": err.strip().splitlines()[-12:],
        }
    )
    return figures


def run_row(name: str, audio: Path, out: Path, progress: Progress | None = None,
            *, pixels: bool = True) -> dict[str, Any]:  # fmt: skip
    """Run row `name` in a call of its own; its figures (the shape of `fault_figures`', and more)."""
    if name not in ROWS:
        raise CallError(f"unknown row {name!r}; rows: {', '.join(ROWS)}")
    row = asyncio.run(run_cluster_call(ROWS[name], audio, out, progress, name=name))
    return cluster_figures(row, pixels=pixels)


def save_frames(mp4: Path, seconds: list[float], folder: Path, stem: str) -> list[Path]:
    """The MP4's frames nearest `seconds` (its own time) as PNGs `stem-12.3s.png` in `folder`."""
    import numpy as np

    from lipsynch.client.video.png import write_png

    from .sync_check import scan_mp4

    folder.mkdir(parents=True, exist_ok=True)
    wanted: dict[int, float] = {}
    count = [0]
    fps_guess = 30.0

    def keep(frame: np.ndarray) -> np.ndarray | None:
        i = count[0]
        count[0] += 1
        return frame.copy() if i in wanted else None

    for t in seconds:
        wanted[int(round(t * fps_guess))] = t
    frames, fps, _, _ = scan_mp4(mp4, keep)
    if abs(fps - fps_guess) > 0.01:  # scan again at the file's own rate
        wanted = {int(round(t * fps)): t for t in seconds}
        count[0] = 0
        frames, fps, _, _ = scan_mp4(mp4, keep)
    paths = []
    for i, t in sorted(wanted.items()):
        frame = frames[i] if i < len(frames) else None
        if frame is not None:
            path = folder / f"{stem}-{t:05.1f}s.png"
            write_png(path, frame)
            paths.append(path)
    return paths


def fault_frames(
    mp4: Path, start: float, back: float, folder: Path, stem: str, per_phase: int = 3
) -> list[tuple[Path, float]]:
    """The loudest frames of the 3 s before the fault and of 2 to 8 s after it (the MP4's own time),
    at least 0.3 s apart, as PNGs; with the mouth opening measured in each (pixels)."""
    import numpy as np

    from .mouth_pixels import mouth_opening_px
    from .sync_check import audio_envelope, scan_mp4

    openings, fps, audio, rate = scan_mp4(mp4, mouth_opening_px)
    envelope = audio_envelope(audio, rate, fps, len(openings))
    picks: list[int] = []
    for a, b in ((start - 3.0, start), (back + 2.0, back + 8.0)):
        i, j = max(0, int(a * fps)), min(len(envelope), int(b * fps))
        chosen: list[int] = []
        for k in np.argsort(envelope[i:j])[::-1]:
            if all(abs(int(k) - c) > 0.3 * fps for c in chosen):
                chosen.append(int(k))
            if len(chosen) == per_phase:
                break
        picks += [i + k for k in sorted(chosen)]
    paths = save_frames(mp4, [k / fps for k in picks], folder, stem)
    return [(path, float(openings[k])) for path, k in zip(paths, picks, strict=False)]
