"""A two-party call through a real relay started for the purpose: A sends a file, B records.

Everything runs in this process on 127.0.0.1: the relay on a free port,
party A (the file, paced in real time, analysed as it is captured) and
party B (jitter buffer, scheduler, audio clock, headless face written to
`call.mp4` with the audio B heard). One latency log gathers the stamps of
both parties and of the relay's probes, so every stage is measured on one
clock. Afterwards `call.mp4` is checked on its own (`sync_check`), and the
reports are written beside it:

    DIR/call.mp4       B's view of A: the face and A's audio, in sync
    DIR/latency.json   mouth-to-ear, AV sync, per stage, FU timing, the MP4 check
    DIR/latency.png    the distributions
    DIR/bitrate.json   FU + expression and audio bits per second, the paper's bound
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from lipsynch.client.analysis.measures import final_spans
from lipsynch.common.events import ExpressionEvent

from .bitrate import bitrate_report
from .latency import LatencyLog
from .latency_plot import write_latency_png
from .participant import Participant, ParticipantOptions
from .sinks import RecordingSink


@dataclass
class LoopbackOptions:
    audio: Path
    out: Path
    fps: float = 30.0
    width: int = 640
    height: int = 480
    room: str = "loopback"
    auto_expressions: bool = True
    script: Sequence[ExpressionEvent] = ()
    check_mp4: bool = True


@dataclass
class LoopbackResult:
    latency: dict[str, object]
    bitrate: dict[str, object]
    files: dict[str, Path]
    media_seconds: float
    wall_seconds: float
    extra: dict[str, object] = field(default_factory=dict)


Progress = Callable[[str], None]


async def run_loopback(options: LoopbackOptions, progress: Progress | None = None) -> LoopbackResult:
    from lipsynch.client.analysis import AnalysisWorker, StreamingAnalyzer
    from lipsynch.client.audio import FileAudioSource, read_audio_file
    from lipsynch.server.config import ServerConfig
    from lipsynch.server.relay import RelayServer

    say = progress or (lambda line: None)
    duration = len(read_audio_file(options.audio)) / 16000  # fails early, naming the file
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    files = {name: out / name for name in ("call.mp4", "latency.json", "latency.png", "bitrate.json")}
    latency = LatencyLog()
    began = time.monotonic()
    async with RelayServer(ServerConfig(host="127.0.0.1", port=0)) as server:
        token = server.token_for(options.room)

        def opts(party: str) -> ParticipantOptions:
            return ParticipantOptions(server.url, options.room, token, party=party, fps=options.fps,
                                      auto_expressions=options.auto_expressions, script=options.script)

        sink = RecordingSink(files["call.mp4"], width=options.width, height=options.height, fps=options.fps)
        receiver = Participant(opts("B"), source=None, sink=sink, latency=latency)
        sender = Participant(opts("A"), source=FileAudioSource(options.audio, realtime=True),
                             analysis=lambda: AnalysisWorker(StreamingAnalyzer()), latency=latency,
                             receive=False)
        ticker = asyncio.create_task(_report_progress(say, sender, receiver, duration))
        try:
            await asyncio.gather(receiver.run(), sender.run())
        finally:
            ticker.cancel()
    wall = time.monotonic() - began
    assert sender.sender is not None
    spans = final_spans(sender.sender.latest.values())
    bitrate = bitrate_report(sender.link.bytes_sent, sender.link.messages_sent,
                             sender.result.media_seconds_sent, spans)
    report = latency.report()
    stats = receiver.receiver
    report["playout"] = {
        "playout_delay_ms": round(stats.scheduler.playout_delay * 1000, 1),
        "jitter_buffer_target_ms": round(stats.jitter.target_delay * 1000, 1),
        "underruns": stats.jitter.stats.underruns,
        "concealed": stats.jitter.stats.concealed,
        "frames_shown": stats.stats.frames_shown,
        "frames_late": stats.stats.frames_late,
        "frames_repeated": stats.stats.frames_repeated,
        "late_fu_share": round(stats.scheduler.stats.late_share, 4),
    }
    write_latency_png(files["latency.png"], latency)
    if options.check_mp4:
        say("checking call.mp4 from its pixels and samples")
        from .sync_check import check_recording

        report["mp4_check"] = check_recording(files["call.mp4"]).as_dict()
    files["latency.json"].write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    files["bitrate.json"].write_text(json.dumps(bitrate, indent=2, allow_nan=False) + "\n")
    return LoopbackResult(report, bitrate, files, sender.result.media_seconds_sent, wall)


async def _report_progress(say: Progress, sender: Participant, receiver: Participant, total: float) -> None:
    while True:
        await asyncio.sleep(1.0)
        sent = sender.result.media_seconds_sent
        heard = receiver.playout.samples_heard / 16000 if receiver.playout else 0.0
        m2e = receiver.latency.mouth_to_ear()
        tail = f", mouth-to-ear now {1000 * m2e[-1]:.0f} ms" if m2e else ""
        say(f"sent {sent:4.1f} / {total:.1f} s of audio, played {heard:4.1f} s{tail}")
