"""Faults made to a call's processes for real, in the fault call (`fault_call.py`).

A call's party runs in three processes (docs/design.md section 1); each can
die or stall on a user's machine, and the call must go on:

- **kill-analysis**: party A's analysis process (its one multiprocessing
  child: A is headless and records nothing) killed with SIGKILL. It is
  started again (`client.analysis.restarts`); the sound never waits for it.
- **kill-render**: party B's render process killed with SIGKILL; it is
  started again from the next frame (`ProcessSink`), its recording in a new
  file (``call.1.mp4``), which the face figures then read.
- **starve**: party B given no CPU for `seconds`: its call process and its
  render process stopped (SIGSTOP) and continued (SIGCONT) together, by a
  helper process (B is this process). That is what a user meets when the
  machine is frozen by something else (a swap storm, a suspended VM, a
  debugger): every process of the party stops at once, the network does
  not. B's relay runs in this process too, so it is stopped with B: what A
  sends meanwhile waits in the kernel's socket buffers, as it would in the
  network before a frozen machine.
- **kill-party**: party A killed with SIGKILL; B must be told (peer left)
  within 5 s, and its call ends by itself.

Each fault is logged on the plan's clock: when it was made and when it was
over (the stopped processes continued; a kill is over at once, so that the
figures after it count the restart).
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from lipsynch.client.call.participant import Participant
from lipsynch.client.call.render_process import ProcessSink
from lipsynch.common.errors import InvalidInput

from .fault_proxy import FaultProxy

Kind = Literal["kill-analysis", "kill-render", "starve", "kill-party"]
KINDS: tuple[Kind, ...] = ("kill-analysis", "kill-render", "starve", "kill-party")
#: How long after A is killed B may take to be told (the issue's bound is 5 s); watched this long.
TOLD_WATCH = 15.0


@dataclass(frozen=True)
class ProcessFault:
    kind: Kind
    at: float  # on the plan's clock
    seconds: float = 0.0  # starve: for how long


@dataclass
class ProcessFaultLog:
    """What was done, on the plan's clock."""

    #: (kind, made at, over at), in the order they were made
    done: list[tuple[str, float, float]] = field(default_factory=list)
    a_killed: bool = False
    #: kill-party: seconds from the kill until B was told the peer left (None: not within TOLD_WATCH)
    peer_told_after: float | None = None
    peer_left_reason: str | None = None
    #: kill-analysis: seconds from the kill until A had a new analysis process (None: never)
    analysis_back_after: float | None = None
    #: kill-render: seconds from the kill until B's new render process was ready (None: never)
    render_back_after: float | None = None
    #: B's recordings: each file and the pacing time of its first frame (more than one: a restart)
    segments: list[tuple[Path, float | None]] = field(default_factory=list)


#: The parties this module killed: their exit is the fault, not a failure.
_KILLED: weakref.WeakSet[asyncio.subprocess.Process] = weakref.WeakSet()


def killed_on_purpose(process: asyncio.subprocess.Process) -> bool:
    return process in _KILLED


def spawned_children(pid: int) -> list[int]:
    """The multiprocessing children (started with spawn) of process `pid`, from /proc."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and b"spawn_main" in cmdline:
            out.append(int(entry))
    return out


async def run_process_faults(
    faults: Sequence[ProcessFault],
    *,
    sender: asyncio.subprocess.Process,
    b: Participant,
    elapsed: Callable[[], float],
    log: ProcessFaultLog,
) -> None:
    """Make `faults` at their times (the plan's clock `elapsed`), each on its own, logging each in `log`."""

    async def make(fault: ProcessFault) -> None:
        await asyncio.sleep(max(0.0, fault.at - elapsed()))
        made = elapsed()
        if fault.kind == "kill-analysis":
            log.done.append((fault.kind, made, made))
            await _kill_analysis(sender.pid, elapsed, log)
        elif fault.kind == "kill-render":
            log.done.append((fault.kind, made, made))
            await _kill_render(_sink(b), elapsed, log)
        elif fault.kind == "starve":
            await _starve([os.getpid(), *_render_pid(b)], fault.seconds)
            log.done.append((fault.kind, made, elapsed()))
        else:
            log.a_killed = True
            _KILLED.add(sender)
            sender.send_signal(signal.SIGKILL)
            log.done.append((fault.kind, made, made))
            await _watch_told(b, made, elapsed, log)

    await asyncio.gather(*(make(fault) for fault in faults))


async def during_call(
    faults: Sequence[ProcessFault],
    log: ProcessFaultLog,
    *,
    sender: asyncio.subprocess.Process,
    b: Participant,
    proxy: FaultProxy,
) -> None:
    """`run_process_faults` from when the plan's clock starts (the proxy's `begin`, at A's first audio)."""
    if not faults:
        return
    unset = proxy.origin_monotonic
    while proxy.origin_monotonic == unset:
        await asyncio.sleep(0.005)
    await run_process_faults(faults, sender=sender, b=b, elapsed=proxy.elapsed, log=log)


async def stop_task(task: asyncio.Task[None]) -> None:
    """Cancel `task` and wait for it; what it raised, other than the cancellation, is raised here."""
    if not task.done():
        task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    exc = None if task.cancelled() else task.exception()
    if exc is not None:
        raise exc


def _sink(b: Participant) -> ProcessSink:
    sink = b.sink
    assert isinstance(sink, ProcessSink), "the fault call's B records through a render process"
    return sink


def _render_pid(b: Participant) -> list[int]:
    return _sink(b).pids  # the one drawing and its standby: a frozen machine stops both


async def _kill_analysis(a_pid: int, elapsed: Callable[[], float], log: ProcessFaultLog) -> None:
    victims = spawned_children(a_pid)
    assert victims, "party A has no analysis process to kill"
    made = elapsed()
    for pid in victims:
        os.kill(pid, signal.SIGKILL)
    deadline = made + 20.0
    while elapsed() < deadline:  # a new one: A started its analysis again
        if any(pid not in victims for pid in spawned_children(a_pid)):
            log.analysis_back_after = round(elapsed() - made, 2)
            return
        await asyncio.sleep(0.05)


async def _kill_render(sink: ProcessSink, elapsed: Callable[[], float], log: ProcessFaultLog) -> None:
    pid = sink.pid
    assert pid is not None
    restarts = len(sink.restarted)
    made = elapsed()
    os.kill(pid, signal.SIGKILL)
    deadline = made + 30.0
    while elapsed() < deadline and len(sink.restarted) == restarts:
        await asyncio.sleep(0.05)
    if len(sink.restarted) > restarts:
        log.render_back_after = round(sink.restarted[-1][1] - time.monotonic() + elapsed() - made, 2)


async def _starve(pids: list[int], seconds: float) -> None:
    """Stop `pids` (this process among them) for `seconds`, from a helper that continues them."""
    listed = " ".join(str(p) for p in pids)
    helper = await asyncio.create_subprocess_exec(
        "/bin/sh", "-c", f"kill -STOP {listed}; sleep {seconds}; kill -CONT {listed}"
    )
    await helper.wait()


async def _watch_told(
    b: Participant, made: float, elapsed: Callable[[], float], log: ProcessFaultLog
) -> None:
    while elapsed() < made + TOLD_WATCH:
        reason = b.receiver.stats.peer_left
        if reason is not None:
            log.peer_told_after = round(elapsed() - made, 2)
            log.peer_left_reason = reason
            return
        await asyncio.sleep(0.01)


def process_figures(log: ProcessFaultLog) -> dict[str, Any]:
    """The figures of the faults made to processes (none when there were none)."""
    if not log.done:
        return {}
    return {
        "process_faults": [(kind, round(a, 2), round(z, 2)) for kind, a, z in log.done],
        "peer_told_after_s": log.peer_told_after,
        "peer_left_reason": log.peer_left_reason,
        "analysis_back_after_s": log.analysis_back_after,
        "render_back_after_s": log.render_back_after,
    }


def parse_process_faults(text: str) -> tuple[ProcessFault, ...]:
    """``KIND@AT[+SECONDS]``, comma-separated: ``kill-analysis@6``, ``starve@6+2``."""
    out = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        kind, _, when = item.partition("@")
        at, _, seconds = when.partition("+")
        known = next((k for k in KINDS if k == kind), None)
        if known is None or not at:
            choices = ", ".join(KINDS)
            raise InvalidInput(f"a process fault is KIND@AT[+SECONDS], KIND one of {choices}: {item!r}")
        out.append(ProcessFault(known, float(at), float(seconds or 0.0)))
    return tuple(out)
