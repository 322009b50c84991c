"""A call with a fault on the receiver's link, and what the fault cost, from the receiver's own figures.

As the loopback (`loopback.py`): a relay on 127.0.0.1, party A a `lipsynch
call` process sending a file (probing every packet by default), party B in
this process recording what it shows and plays to `call.mp4`, and a
`Bystander` alone in another room on each relay. B's link goes
through a `FaultProxy`; the plan's clock starts when B receives A's first
audio packet, so a fault at 6 s comes 6 s into A's speech whatever the
start-up took. B ends the call as any participant does (A left, or A's
stream ended and played out): a stalled link does not end it.

What a fault cost (`fault_figures`), around `start` (the fault begins) and
`back` (the link is back: a stall's or a window's end, the first connection
accepted after a drop), on the plan's clock:

- the sound: the longest run of frames played without audio (stalls and
  concealment, between the first and the last audio frame), the media time
  never played (lost, skipped, jumped over), packets played twice,
  underruns;
- the face: the mouth opening measured from `call.mp4`'s pixels against the
  envelope of its audio, correlated in windows of 1 s every 0.1 s (the best
  lag within 150 ms), over windows with speech in them; the face follows
  the voice again at the first window starting after `back` whose
  correlation reaches half of the median before the fault (at least
  `FOLLOW_FLOOR`); and the FUs: the last FU heard late within 5 s of
  `back`;
- mouth-to-ear: the p50 of the packets captured in the 5 s before `start`,
  during the fault, and from 4 to 6 s after `back`; and how long after
  `back` its p50 over 1 s of captures is back within 20 ms of the level
  before and stays there for 2 s;
- another room: what reached the bystanders (anything but their welcome).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import statistics
import sys
import time
from collections.abc import AsyncIterator, Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lipsynch.client.call.participant import Participant, ParticipantOptions
from lipsynch.client.call.render_process import ProcessSink, SinkSpec
from lipsynch.client.call.report import call_report
from lipsynch.client.media.clock import PlayedFrame
from lipsynch.client.receiver.core import ReceiverCore
from lipsynch.client.receiver.latency import LatencyLog
from lipsynch.common.errors import CallError

from .bystander import Bystander, bystander_figures
from .fault_proxy import FaultPlan, FaultProxy, ProxyStats
from .process_faults import (
    ProcessFault,
    ProcessFaultLog,
    during_call,
    killed_on_purpose,
    process_figures,
    stop_task,
)

FRAME = 0.02
#: How long A's process may take to exit once B heard the end of its stream.
EXIT_WAIT_S = 30.0
#: The face follows the voice again once a window's correlation reaches this, or half the level before.
FOLLOW_FLOOR = 0.2
WINDOW_S = 1.0
STEP_S = 0.1
MAX_LAG_S = 0.15
#: How long a call may take beyond its audio (start-up, the faults, play-out).
CALL_MARGIN = 90.0

Progress = Callable[[str], None]


@dataclass
class FaultCallOptions:
    audio: Path
    out: Path
    plan: FaultPlan = field(default_factory=FaultPlan)
    #: where to measure around when the plan has no faults (the plan's clock): a baseline row
    nominal: tuple[float, float] = (6.0, 6.0)
    fps: float = 30.0
    width: int = 640
    height: int = 480
    probe_every: int = 1
    room: str = "faults"
    #: faults made to the processes for real (`process_faults`), on the plan's clock
    process_faults: tuple[ProcessFault, ...] = ()
    #: what was done to them, filled in by the call
    process_log: ProcessFaultLog = field(default_factory=ProcessFaultLog)
    #: Relays started elsewhere (a cluster): where B's proxy leads, A's URLs and the room's token;
    #: None starts one relay in this process.
    relays: ExternalRelays | None = None
    #: Started with B and the proxy when the plan's clock starts (its 0), cancelled when the call
    #: ends: a fault made for real (Redis restarted, a relay killed) rather than by the proxy.
    during: Callable[[Participant, FaultProxy], Coroutine[Any, Any, None]] | None = None


@dataclass(frozen=True)
class ExternalRelays:
    """Relays this module does not start: B's link goes to `b_upstream` (through the proxy)."""

    b_upstream: tuple[str, int]
    a_servers: tuple[str, ...]
    token: str
    #: a bystander's (relay URL, room, token) on each relay: another room, which must get nothing
    elsewhere: tuple[tuple[str, str, str], ...] = ()


@dataclass
class _TimedLatency(LatencyLog):
    """The latency log, with when (pacing clock) each FU's arrival margin was taken: when it was heard."""

    fu_heard: list[tuple[float, float]] = field(default_factory=list)

    def add_fu(self, emit_latency: float | None, margin: float | None) -> None:
        super().add_fu(emit_latency, margin)
        if margin is not None:
            self.fu_heard.append((time.monotonic(), margin))


class _PlayoutTap:
    """Every frame the receiver played: (pacing time, kind, seq, media time); then the playout loop's."""

    def __init__(self, core: ReceiverCore) -> None:
        self.frames: list[tuple[float, str, int, float]] = []
        self._next = core.on_heard
        core.on_heard = self

    def __call__(self, item: PlayedFrame, pcm: np.ndarray) -> None:
        frame = item.frame
        if frame is not None:
            self.frames.append((item.at, frame.kind, frame.seq, frame.media_time))
        if self._next is not None:
            self._next(item, pcm)


@dataclass
class FaultCall:
    """One call's raw material: what B played, its latency log and report, the proxy's account."""

    options: FaultCallOptions
    mp4: Path
    report: dict[str, Any]
    frames: list[tuple[float, str, int, float]]
    latency: _TimedLatency
    proxy: ProxyStats
    origin: float  # pacing time at which the plan's clock read 0
    wall_offset: float  # wall time minus pacing time
    t0: float | None  # pacing time of the first audio heard (the MP4's time 0)
    reconnects: int
    ended_by: str
    duplicates_received: int
    wall_seconds: float
    #: every 0.1 s: (the plan's clock, jitter buffer target, its jitter, the scheduler's delay), in s
    delays: list[tuple[float, float, float, float]] = field(default_factory=list)
    #: what party A wrote to its stderr (its warnings: reconnects, refusals)
    sender_stderr: str = ""
    #: the parties alone in other rooms on the call's relays, and what reached them
    bystanders: list[Bystander] = field(default_factory=list)
    #: per restart of B's render process, whether its standby took over (`ProcessSink.taken_over`)
    render_taken_over: list[bool] = field(default_factory=list)


def sender_argv(audio: Path, url: str | Sequence[str], room: str, token: str, probe_every: int) -> list[str]:
    urls = [url] if isinstance(url, str) else list(url)
    return [
        sys.executable,
        "-m",
        "lipsynch.client.cli",
        "call",
        "--server",
        ",".join(urls),
        f"--room={room}",
        f"--token={token}",
        "--party",
        "A",
        "--audio",
        str(audio),
        "--headless",
        "--probe-every",
        str(probe_every),
        "--wait-peer",
        "30",
    ]


@contextlib.asynccontextmanager
async def _relays(options: FaultCallOptions) -> AsyncIterator[ExternalRelays]:
    """The relays of the call: `options.relays`, or one started here for its length."""
    if options.relays is not None:
        yield options.relays
        return
    from lipsynch.server.config import ServerConfig
    from lipsynch.server.relay import RelayServer

    async with RelayServer(ServerConfig(host="127.0.0.1", port=0)) as server:
        other = f"{options.room}-elsewhere"
        yield ExternalRelays(
            ("127.0.0.1", server.port),
            (server.url,),
            server.token_for(options.room),
            ((server.url, other, server.token_for(other)),),
        )


async def run_fault_call(options: FaultCallOptions, progress: Progress | None = None) -> FaultCall:
    """The call of the module docstring; `call.mp4` and `latency.json` are written in `options.out`."""
    from lipsynch.client.audio.files import read_audio_file

    say = progress or (lambda line: None)
    duration = len(read_audio_file(options.audio)) / 16000
    options.out.mkdir(parents=True, exist_ok=True)
    mp4 = options.out / "call.mp4"
    began = time.monotonic()
    wall_offset = time.time() - time.monotonic()
    latency = _TimedLatency()
    delays: list[tuple[float, float, float, float]] = []
    async with _relays(options) as relays, _watching(relays) as bystanders:
        token = relays.token
        # the plan waits for A's first packet (`_drive`): a start-up slower than the fault's time made
        # it early, and B's next connection had it again (two drops of one)
        async with FaultProxy(relays.b_upstream, options.plan, wait_for_begin=True) as proxy:
            sink = ProcessSink(
                SinkSpec("recording", options.width, options.height, options.fps, path=str(mp4))
            )
            b = Participant(
                ParticipantOptions(
                    proxy.url(),
                    options.room,
                    token,
                    party="B",
                    fps=options.fps,
                ),
                source=None,
                sink=sink,
                latency=latency,
            )
            tap = _PlayoutTap(b.receiver)
            receiving = asyncio.create_task(b.run())
            sender = await asyncio.create_subprocess_exec(
                *sender_argv(options.audio, relays.a_servers, options.room, token, options.probe_every),
                stdin=asyncio.subprocess.DEVNULL,
                stdout=asyncio.subprocess.DEVNULL,
                stderr=asyncio.subprocess.PIPE,
            )
            faulting = asyncio.create_task(
                during_call(options.process_faults, options.process_log, sender=sender, b=b, proxy=proxy)
            )
            try:
                sender_stderr = await asyncio.wait_for(
                    _drive(b, proxy, sender, receiving, say, delays, options.during), duration + CALL_MARGIN
                )
            except TimeoutError:
                raise CallError(f"the call did not end within {duration + CALL_MARGIN:.0f} s") from None
            finally:
                await stop_task(faulting)
                if sender.returncode is None:
                    sender.kill()
                    await sender.wait()
                if not receiving.done():
                    receiving.cancel()
                    await asyncio.gather(receiving, return_exceptions=True)
            origin = proxy.origin_monotonic
            stats = proxy.stats
    options.process_log.segments = list(sink.segments)
    report = call_report(b)
    (options.out / "latency.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    playout = b.playout
    return FaultCall(
        options,
        mp4,
        report,
        tap.frames,
        latency,
        stats,
        origin,
        wall_offset,
        playout.t0 if playout is not None else None,
        b.link.reconnects,
        b.result.ended_by,
        b.receiver.jitter.stats.duplicates,
        time.monotonic() - began,
        delays,
        sender_stderr,
        bystanders,
        list(sink.taken_over),
    )


@contextlib.asynccontextmanager
async def _watching(relays: ExternalRelays) -> AsyncIterator[list[Bystander]]:
    """A bystander on each of `relays.elsewhere`, there from before the call until after it."""
    bystanders = [Bystander(url, room, token) for url, room, token in relays.elsewhere]
    tasks = [asyncio.create_task(b.run()) for b in bystanders]
    deadline = time.monotonic() + 10.0
    while not all(b.welcomed for b in bystanders) and time.monotonic() < deadline:
        if all(t.done() for t in tasks):
            break
        await asyncio.sleep(0.01)  # let in before the call starts: all of it is watched
    try:
        yield bystanders
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def _drive(
    b: Participant,
    proxy: FaultProxy,
    sender: asyncio.subprocess.Process,
    receiving: asyncio.Task[Any],
    say: Progress,
    delays: list[tuple[float, float, float, float]],
    during: Callable[[Participant, FaultProxy], Coroutine[Any, Any, None]] | None = None,
) -> str:
    """Start the plan's clock at A's first packet; wait for A to finish and B to play out.

    Returns what A wrote to its stderr."""
    assert sender.stderr is not None
    reading = asyncio.create_task(sender.stderr.read())
    while b.receiver.stats.audio == 0:
        if receiving.done() or reading.done():
            break
        await asyncio.sleep(0.01)
    proxy.begin()
    say("A's audio is flowing: the plan's clock starts")
    sampling = asyncio.create_task(_sample_delays(b, proxy, delays))
    fault = asyncio.create_task(during(b, proxy)) if during is not None else None
    try:
        done, _ = await asyncio.wait([reading, receiving], return_when=asyncio.FIRST_COMPLETED)
        if receiving in done:
            ended_by = receiving.result().ended_by  # B's error, if it failed
            if ended_by not in ("peer left", "peer stream ended"):
                reading.cancel()
                raise CallError(f"party B ended the call ({ended_by}) before party A finished")
            # B heard A's end (its stream's END, or its bye) before A's process had exited: A may
            # still be closing its analysis and link, longer after restarts; wait for it
            try:
                await asyncio.wait_for(asyncio.shield(reading), EXIT_WAIT_S)
            except TimeoutError:
                reading.cancel()
                raise CallError(
                    f"party A had not exited {EXIT_WAIT_S:.0f} s after B heard its end ({ended_by})"
                ) from None
        err = (await reading).decode("utf-8", "replace")
        await sender.wait()
        if sender.returncode != 0 and not killed_on_purpose(sender):
            lines = [line for line in err.strip().splitlines() if line.strip()]
            raise CallError(f"party A failed: {lines[-1] if lines else f'exit {sender.returncode}'}")
        say("A has finished; B plays out")
        await receiving
        return err
    finally:
        sampling.cancel()
        if fault is not None and not fault.done():
            fault.cancel()
        await asyncio.gather(sampling, *([fault] if fault is not None else []), return_exceptions=True)


async def _sample_delays(
    b: Participant, proxy: FaultProxy, out: list[tuple[float, float, float, float]]
) -> None:
    """Every 0.1 s: (the plan's clock, jitter buffer target, its jitter, the scheduler's delay), in s."""
    core = b.receiver
    while True:
        out.append(
            (proxy.elapsed(), core.jitter.target_delay, core.jitter.jitter, core.scheduler.playout_delay)
        )
        await asyncio.sleep(0.1)


# -- what it cost ------------------------------------------------------------------------------------


def fault_window(call: FaultCall) -> tuple[float, float]:
    """(start, back) on the plan's clock: when the fault began and when the link was back."""
    done = call.options.process_log.done
    if done:  # faults made to processes: from the first made to the last over
        return min(made for _, made, _ in done), max(over for _, _, over in done)
    plan = call.options.plan
    if plan.start is None or plan.end is None:
        return call.options.nominal
    back = plan.end
    for drop in plan.drops:
        again = call.proxy.accepted_after(drop.at)
        if again is not None:
            back = max(back, again)
    return plan.start, back


def sound_figures(frames: Sequence[tuple[float, str, int, float]]) -> dict[str, Any]:
    """The longest gap in the sound, media never played, packets played twice (module docstring)."""
    kinds = [kind for _, kind, _, _ in frames]
    audio = [i for i, kind in enumerate(kinds) if kind == "audio"]
    if not audio:
        return {"longest_gap_ms": None, "gap_at": None, "media_lost_ms": None, "played_twice": 0}
    longest, run, run_start, gap_at = 0, 0, 0, frames[audio[0]][0]
    for i in range(audio[0], audio[-1] + 1):
        if kinds[i] == "audio":
            run = 0
            continue
        if run == 0:
            run_start = i
        run += 1
        if run > longest:
            longest, gap_at = run, frames[run_start][0]
    played = [seq for _, kind, seq, _ in frames if kind == "audio"]
    span = max(played) - min(played) + 1
    return {
        "longest_gap_ms": round(longest * FRAME * 1000, 1),
        "gap_at": gap_at,
        "media_lost_ms": round((span - len(set(played))) * FRAME * 1000, 1),
        "played_twice": len(played) - len(set(played)),
    }


def windowed_correlation(
    opening: np.ndarray, envelope: np.ndarray, fps: float
) -> list[tuple[float, float | None]]:
    """(window start s, correlation or None: no speech) of the mouth with the envelope, every STEP_S."""
    from .sync_check import best_lag

    n = min(len(opening), len(envelope))
    width, step = int(round(WINDOW_S * fps)), max(1, int(round(STEP_S * fps)))
    margin = int(round(MAX_LAG_S * fps))
    speech_level = 0.2 * float(np.percentile(envelope[:n], 90)) if n else 0.0
    out: list[tuple[float, float | None]] = []
    for s in range(0, n - width + 1, step):
        env = envelope[s : s + width]
        if speech_level <= 0 or float(env.mean()) < speech_level:
            out.append((s / fps, None))
            continue
        lo, hi = max(0, s - margin), min(n, s + width + margin)
        _, corr = best_lag(opening[lo:hi], envelope[lo:hi], fps, MAX_LAG_S)
        out.append((s / fps, corr))
    return out


def face_figures(call: FaultCall, start: float, back: float) -> dict[str, Any]:
    """How the mouth in `call.mp4` follows the sound before and after the fault (module docstring)."""
    from .mouth_pixels import mouth_opening_px
    from .sync_check import audio_envelope, best_lag, scan_mp4

    if call.t0 is None:
        return {"face_follows_after_s": None}
    mp4, t0 = call.mp4, call.t0
    segments = call.options.process_log.segments
    if len(segments) > 1:  # the render process was started again: the first recording ends at its death
        mp4, first = segments[-1]
        if first is None or not mp4.exists():
            return {"face_follows_after_s": None}  # the new one showed nothing
        t0 = first
    openings, fps, audio, rate = scan_mp4(mp4, mouth_opening_px)
    opening = np.array(openings, dtype=np.float64)
    envelope = audio_envelope(audio, rate, fps, len(opening))
    # the plan's clock to the MP4's: both from the pacing clock
    start_v, back_v = call.origin + start - t0, call.origin + back - t0
    windows = windowed_correlation(opening, envelope, fps)
    before = [c for t, c in windows if c is not None and t + WINDOW_S <= start_v]
    level = statistics.median(before) if before else None
    bar = max(FOLLOW_FLOOR, 0.5 * level) if level is not None else FOLLOW_FLOOR
    follows = next((t - back_v for t, c in windows if t >= back_v and c is not None and c >= bar), None)

    def whole(a: float, b: float) -> float | None:
        i, j = max(0, int(a * fps)), min(len(opening), int(b * fps))
        if j - i < int(2 * fps):
            return None
        return round(best_lag(opening[i:j], envelope[i:j], fps, MAX_LAG_S)[1], 3)

    return {
        "mouth_corr_before": whole(0.0, start_v),
        "mouth_corr_after": whole(back_v + 1.0, len(opening) / fps),
        "window_corr_before_p50": round(level, 3) if level is not None else None,
        "face_follows_after_s": round(follows, 2) if follows is not None else None,
        "windows": [(round(t, 2), None if c is None else round(c, 3)) for t, c in windows],
        "mp4_start_s": round(start_v, 2),
        "mp4_back_s": round(back_v, 2),
    }


def _p50(values: list[float]) -> float | None:
    return round(statistics.median(values) * 1000, 1) if values else None


def m2e_figures(call: FaultCall, start: float, back: float) -> dict[str, Any]:
    """Mouth-to-ear p50 before, during and 5 s after the fault, and when it settled (module docstring)."""
    origin_wall = call.origin + call.wall_offset
    points = sorted(
        (s["capture"] - origin_wall, s["playout"] - s["capture"])
        for s in call.latency.audio.values()
        if "capture" in s and "playout" in s
    )

    def between(a: float, b: float) -> list[float]:
        return [m for t, m in points if a <= t < b]

    before = between(start - 5.0, start)
    figures: dict[str, Any] = {
        "m2e_p50_before_ms": _p50(before),
        "m2e_p50_during_ms": _p50(between(start, back)) if back > start else None,
        "m2e_max_during_after_ms": round(max(between(start, back + 5.0), default=0.0) * 1000, 1),
        "m2e_p50_after5_ms": _p50(between(back + 4.0, back + 6.0)),
        "m2e_settled_after_s": None,
    }
    level = _p50(before)
    if level is None:
        return figures
    steps = [back + 0.1 * k for k in range(0, 101)]
    near = []
    for t in steps:
        p = _p50(between(t, t + 1.0))
        near.append(p is not None and abs(p - level) <= 20.0)
    for k in range(len(steps)):
        if all(near[k : k + 21]) and k + 21 <= len(near):
            figures["m2e_settled_after_s"] = round(steps[k] - back, 1)
            break
    return figures


def fu_figures(call: FaultCall, start: float, back: float) -> dict[str, Any]:
    """FUs heard late: overall, and the last one heard late within 5 s after the link came back."""
    back_pacing = call.origin + back
    late_after = [t for t, m in call.latency.fu_heard if m < 0 and back_pacing <= t < back_pacing + 5.0]
    return {
        "late_fus_after": len(late_after),
        "fus_on_time_after_s": round(max(late_after) - back_pacing, 2) if late_after else 0.0,
    }


def fault_figures(call: FaultCall, *, pixels: bool = True) -> dict[str, Any]:
    """Every figure of one row (module docstring); `pixels=False` leaves out the MP4's."""
    start, back = fault_window(call)
    playout = call.report["playout"]
    sound = sound_figures(call.frames)
    gap_at = sound.pop("gap_at", None)
    figures: dict[str, Any] = {
        "fault_start_s": round(start, 2),
        "link_back_s": round(back, 2),
        **sound,
        "longest_gap_at_s": round(gap_at - call.origin, 2) if gap_at is not None else None,
        "underruns": playout["underruns"],
        "concealed": playout["concealed"],
        "late_fu_share": playout["late_fu_share"],
        "duplicates_received": call.duplicates_received,
        "reconnects": call.reconnects,
        "proxy_connections": call.proxy.connections,
        "proxy_drops": len(call.proxy.dropped_at),
        "bytes_down": call.proxy.bytes["down"],
        "max_backlog_down": call.proxy.max_backlog["down"],
        "ended_by": call.ended_by,
        "wall_s": round(call.wall_seconds, 1),
        **fu_figures(call, start, back),
        **m2e_figures(call, start, back),
    }
    figures.update(delay_figures(call, start, back))
    figures.update(process_figures(call.options.process_log))
    figures.update(bystander_figures(call.bystanders))
    if pixels:
        figures.update(face_figures(call, start, back))
    return figures


def delay_figures(call: FaultCall, start: float, back: float) -> dict[str, Any]:
    """The jitter buffer's target and the scheduler's delay just before the fault and 5 s after it (ms)."""

    def at(t: float) -> tuple[float, float, float, float] | None:
        return min(call.delays, key=lambda d: abs(d[0] - t), default=None)

    figures: dict[str, Any] = {}
    for name, t in (("before", start - 0.2), ("after5", back + 5.0)):
        got = at(t)
        figures[f"jb_target_{name}_ms"] = round(got[1] * 1000, 1) if got else None
        figures[f"jb_jitter_{name}_ms"] = round(got[2] * 1000, 1) if got else None
        figures[f"look_ahead_{name}_ms"] = round(got[3] * 1000, 1) if got else None
    figures["delays"] = [tuple(round(v, 3) for v in d) for d in call.delays]
    return figures
