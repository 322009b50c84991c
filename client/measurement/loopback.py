"""A two-party call through a real relay started for the purpose: A sends a file, B records.

With a peer recording (`LoopbackOptions.peer_audio`) it is duplex, as a
real conversation: B sends that file too, A records B, and each side's
figures are written for each direction.

Everything runs on 127.0.0.1: the relay on a free port and party B
(jitter buffer, scheduler, audio clock, headless face written to
`call.mp4` with the audio B heard) in this process, party A (the file,
paced in real time, analysed as it is captured) as a `lipsynch call`
process of its own, as it would be on another machine. A probes every
audio packet, so B's latency log has every stage of every packet, on the
one wall clock the machine has. Bit rates are what B received.
Afterwards `call.mp4` is checked on its own (`sync_check`), and the
reports are written beside it:

    DIR/call.mp4       B's view of A: the face and A's audio, in sync
    DIR/latency.json   mouth-to-ear, AV sync, per stage, FU timing, the MP4 check
    DIR/latency.png    the distributions
    DIR/bitrate.json   FU + expression and audio bits per second, the paper's bound
    DIR/peer/call.mp4, DIR/peer/latency.json   (duplex) A's view of B, A's figures
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from lipsynch.client.call.participant import Participant, ParticipantOptions
from lipsynch.client.call.render_process import ProcessSink, SinkSpec
from lipsynch.client.call.report import call_report
from lipsynch.client.receiver.latency import LatencyLog
from lipsynch.common.errors import CallError

from .bitrate import bitrate_report
from .latency_plot import write_latency_png
from .scores import final_spans


@dataclass
class LoopbackOptions:
    audio: Path
    out: Path
    fps: float = 30.0
    width: int = 640
    height: int = 480
    room: str = "loopback"
    auto_expressions: bool = True
    script_path: Path | None = None
    #: key head poses party A sends (`HeadScript`)
    head_script_path: Path | None = None
    check_mp4: bool = True
    peer_audio: Path | None = None  # B's recording: both parties send and both render
    #: party A's own face (a `.face` file), sent to B when A joins
    model_path: Path | None = None
    #: how much longer B's playout may wait at the start for A's face (None: the participant's default)
    face_wait: float | None = None
    #: party A's camera: a recording whose face gives A's expressions and head pose
    video: Path | None = None
    #: or a camera device ("" for the default one)
    camera: str | None = None


@dataclass
class LoopbackResult:
    latency: dict[str, object]
    bitrate: dict[str, object]
    files: dict[str, Path]
    media_seconds: float
    wall_seconds: float
    extra: dict[str, object] = field(default_factory=dict)


Progress = Callable[[str], None]
#: How long B may take to play out and leave once A has finished.
DRAIN_TIMEOUT = 15.0
#: A whole call may take this much longer than its audio (start-up, waiting, play-out).
CALL_MARGIN = 60.0


async def run_loopback(options: LoopbackOptions, progress: Progress | None = None) -> LoopbackResult:
    from lipsynch.client.audio.files import read_audio_file
    from lipsynch.server.config import ServerConfig
    from lipsynch.server.relay import RelayServer

    say = progress or (lambda line: None)
    duration = len(read_audio_file(options.audio)) / 16000  # fails early, naming the file
    if options.peer_audio is not None:
        duration = max(duration, len(read_audio_file(options.peer_audio)) / 16000)
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    files = {name: out / name for name in ("call.mp4", "latency.json", "latency.png", "bitrate.json")}
    if options.peer_audio is not None:
        (out / "peer").mkdir(exist_ok=True)
        files["peer/call.mp4"] = out / "peer" / "call.mp4"
        files["peer/latency.json"] = out / "peer" / "latency.json"
    latency = LatencyLog()
    began = time.monotonic()
    async with RelayServer(ServerConfig(host="127.0.0.1", port=0)) as server:
        token = server.token_for(options.room)
        sink = ProcessSink(
            SinkSpec("recording", options.width, options.height, options.fps, path=str(files["call.mp4"]))
        )
        source, analysis = None, None
        if options.peer_audio is not None:
            from lipsynch.client.analysis.process import start_analysis
            from lipsynch.client.audio.sources import FileAudioSource

            source, analysis = FileAudioSource(options.peer_audio, realtime=True), start_analysis
        b_options = ParticipantOptions(
            server.url,
            options.room,
            token,
            party="B",
            fps=options.fps,
            probe_every=1,
            auto_expressions=options.auto_expressions,
        )
        if options.face_wait is not None:
            b_options.face_wait = options.face_wait
        receiver = Participant(
            b_options,
            source=source,
            analysis=analysis,
            sink=sink,
            latency=latency,
        )
        receiving = asyncio.create_task(receiver.run())
        sender = await _start_sender(options, server.url, token)
        ticker = asyncio.create_task(_report_progress(say, receiver, duration))
        try:
            a_log = await asyncio.wait_for(
                _wait_sender(sender, receiving, out / "party_a.log"), duration + CALL_MARGIN
            )
        except TimeoutError:
            raise CallError(f"the loopback call did not end within {duration + CALL_MARGIN:.0f} s") from None
        finally:
            ticker.cancel()
            if sender.returncode is None:
                sender.kill()
                await sender.wait()
    wall = time.monotonic() - began
    for line in party_a_notes(a_log):
        say(f"party A: {line}")
    core = receiver.receiver
    seconds = (core.last_media or 0.0) - (core.first_media or 0.0)
    bitrate = bitrate_report(
        receiver.link.bytes_received,
        receiver.link.messages_received,
        seconds,
        final_spans(core.fu_latest.values()),
    )
    got = receiver.result
    bitrate["model_arrived_s"] = got.peer_face_arrived_after  # when B had all of A's .face (from B's start)
    bitrate["model_ready_s"] = got.peer_face_ready_after  # when B could show A's own face
    bitrate["model_build_s"] = got.peer_face_build_s  # what building it took, in B's render process
    bitrate["first_audio_s"] = got.first_audio_after  # when B played A's first audio (and drew a frame)
    bitrate["model_from_start"] = got.peer_face_from_start  # A's face ready before that
    bitrate["start_held_s"] = got.start_held_s  # how long B's playout waited for A's face past its time
    report = call_report(receiver)
    write_latency_png(files["latency.png"], latency)
    if options.check_mp4:
        say("checking call.mp4 from its pixels and samples")
        report["mp4_check"] = _check_recordings(files["call.mp4"], say)
        if options.peer_audio is not None:
            say("checking peer/call.mp4 from its pixels and samples")
            peer = json.loads(files["peer/latency.json"].read_text())
            peer["mp4_check"] = _check_recordings(files["peer/call.mp4"], say)
            files["peer/latency.json"].write_text(json.dumps(peer, indent=2, allow_nan=False) + "\n")
    files["latency.json"].write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    files["bitrate.json"].write_text(json.dumps(bitrate, indent=2, allow_nan=False) + "\n")
    return LoopbackResult(report, bitrate, files, seconds, wall)


#: Party A's lines a loopback's user is told (the rest stay in party_a.log): its warnings (a camera or
#: recording it could not use, and the call going on without it) and its camera's summary.
PARTY_A_NOTES = ("warning:", "the call goes on", "camera:", "face tracker ready")


def party_a_notes(log: str) -> list[str]:
    """The lines of party A's log that say something went wrong, or what its camera did."""
    return [line.strip() for line in log.splitlines() if any(n in line for n in PARTY_A_NOTES)]


def _check_recordings(path: Path, say: Callable[[str], None]) -> dict[str, object]:
    """The pixel check of a recording, and of the segments a restarted render process went on in
    (`call.1.mp4`, ...). A recording that cannot be checked (cut short by a render process that
    died early) is said and reported, and the call's own reports are still written."""
    from lipsynch.common.errors import LipsynchError

    from .sync_check import check_recording

    def one(p: Path) -> dict[str, object]:
        try:
            return dict(check_recording(p).as_dict())
        except LipsynchError as exc:
            say(f"warning: {exc}")
            return {"error": str(exc)}

    result = one(path)
    later = sorted(path.parent.glob(f"{path.stem}.[0-9]*{path.suffix}"), key=lambda p: int(p.suffixes[0][1:]))
    if later:
        result["segments"] = {p.name: one(p) for p in later}
    return result


def sender_command(options: LoopbackOptions, url: str, token: str) -> list[str]:
    """Party A's command line. The token goes as ``--token=VALUE``: one beginning with '-'
    would otherwise be read as an option."""
    args = [
        sys.executable,
        "-m",
        "lipsynch.client.cli",
        "call",
        "--server",
        url,
        f"--room={options.room}",
        f"--token={token}",
        "--party",
        "A",
        "--audio",
        str(options.audio),
        "--headless",
        "--probe-every",
        "1",
        "--wait-peer",
        "20",
    ]
    if not options.auto_expressions:
        args.append("--no-auto-expressions")
    if options.script_path is not None:
        args += ["--expressions", str(options.script_path)]
    if options.head_script_path is not None:
        args += ["--head-script", str(options.head_script_path)]
    if options.peer_audio is not None:
        peer = options.out / "peer"
        args += [
            "--record",
            str(peer / "call.mp4"),
            f"--stats={peer / 'latency.json'}",
            "--fps",
            str(options.fps),
            "--size",
            f"{options.width}x{options.height}",
        ]
    if options.model_path is not None:
        args += ["--model", str(options.model_path)]
    if options.video is not None:
        args += ["--video", str(options.video)]
    elif options.camera is not None:
        args += ["--camera", options.camera] if options.camera else ["--camera"]
    return args


async def _start_sender(options: LoopbackOptions, url: str, token: str) -> asyncio.subprocess.Process:
    """Party A in its own process, as `lipsynch call` (its analysis gets a core of its own)."""
    return await asyncio.create_subprocess_exec(
        *sender_command(options, url, token),
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.PIPE,
    )


async def _wait_sender(
    sender: asyncio.subprocess.Process, receiving: asyncio.Task[object], log_path: Path
) -> str:
    """Wait for party A to finish; if B fails first, stop A and raise B's error.

    A's whole log goes to `log_path`. A that fails ends the call at once (B
    would wait for a peer that never speaks; the error names the log); A that
    finishes leaves B `DRAIN_TIMEOUT` seconds to play out.
    """
    assert sender.stderr is not None
    reading = asyncio.create_task(sender.stderr.read())
    done, _ = await asyncio.wait([reading, receiving], return_when=asyncio.FIRST_COMPLETED)
    failed = receiving.exception() if receiving in done else None
    if failed is not None:
        sender.kill()
        await sender.wait()
        reading.cancel()
        raise failed
    data = (await reading).decode("utf-8", "replace")
    await sender.wait()
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_path.write_text(data)
    if sender.returncode != 0:
        receiving.cancel()
        await asyncio.gather(receiving, return_exceptions=True)
        lines = [line for line in data.strip().splitlines() if line.strip()]
        why = lines[-1] if lines else f"exit {sender.returncode}"
        raise CallError(f"party A failed: {why} (its log: {log_path})")
    try:
        await asyncio.wait_for(asyncio.shield(receiving), DRAIN_TIMEOUT)
    except TimeoutError:
        receiving.cancel()
        await asyncio.gather(receiving, return_exceptions=True)
        raise CallError(f"party B did not finish within {DRAIN_TIMEOUT:.0f} s of party A") from None
    return data


async def _report_progress(say: Progress, receiver: Participant, total: float) -> None:
    while True:
        await asyncio.sleep(1.0)
        core = receiver.receiver
        got = core.last_media or 0.0
        heard = receiver.playout.samples_heard / 16000 if receiver.playout else 0.0
        m2e = receiver.latency.mouth_to_ear()
        tail = f", mouth-to-ear now {1000 * m2e[-1]:.0f} ms" if m2e else ""
        say(f"received {got:4.1f} / {total:.1f} s of A's audio, played {heard:4.1f} s{tail}")
