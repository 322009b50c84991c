"""The analysis started again when its process dies: the stream goes on where the new one starts."""

from __future__ import annotations

import asyncio
import os
import signal

import numpy as np

from lipsynch.client.analysis.process import AnalysisProcess, start_analysis
from lipsynch.client.analysis.restarts import AnalysisRestarts
from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.client.audio.files import read_audio_file
from lipsynch.common.events import FuEvent

from .conftest import LIBRIVOX

CLIP = LIBRIVOX / "sense_and_sensibility_01_austen_64kb-0870.wav"


def block(start: int) -> AudioBlock:
    return AudioBlock(np.zeros(320, np.int16), start)


def test_a_restarted_analysis_is_fed_from_its_first_block_and_its_events_join_the_stream() -> None:
    r = AnalysisRestarts(max_restarts=2)
    assert r.block(block(640)).start_sample == 640  # the first analysis counts from the call's start
    assert r.event(FuEvent("AA", 0.5, None, 4, 0, 0.6), 16000) == FuEvent("AA", 0.5, None, 4, 0, 0.6)
    assert r.died()
    first = r.block(block(32000))  # the new analysis starts at 2 s of the call: its sample 0
    assert first.start_sample == 0 and r.block(block(32320)).start_sample == 320
    moved = r.event(FuEvent("OW", 0.1, 0.3, 0, 1, 0.2), 16000)
    assert moved == FuEvent("OW", 2.1, 2.3, 5, 1, 2.2)  # after every FU the first one made
    assert r.died() and r.block(block(64000)).start_sample == 0
    assert r.event(FuEvent("m", 0.0, None, 0, 0, 0.1), 16000).seq == 6
    assert not r.died() and r.restarts == 2  # bounded: the third death is given up


def analysis_pid(analysis: object) -> int:
    process = getattr(analysis, "analysis", None)
    assert isinstance(process, AnalysisProcess)
    pid = process.pid
    assert pid is not None
    return pid


async def test_a_killed_analysis_process_is_started_again_and_its_fus_go_on() -> None:
    samples = read_audio_file(CLIP)
    analysis = await asyncio.to_thread(start_analysis)
    events: list[FuEvent] = []

    async def read() -> None:
        async for event in analysis:
            events.append(event)

    reading = asyncio.create_task(read())
    killed_at = 2.0
    first_pid = 0
    n = len(samples) // 320
    for i in range(n):
        await analysis.put(AudioBlock(samples[i * 320 : (i + 1) * 320], i * 320))
        if i == int(killed_at / 0.02):
            first_pid = analysis_pid(analysis)
            os.kill(first_pid, signal.SIGKILL)
        # faster than the voice, but at its pace while the new process loads (those blocks are skipped)
        await asyncio.sleep(0.004 if analysis.analysis is not None or not first_pid else 0.02)
    await analysis.close()
    await asyncio.wait_for(reading, 30)
    assert analysis.restarts.restarts == 1 and analysis.restarts.blocks_skipped > 0
    assert analysis_pid(analysis) != first_pid
    seqs = [e.seq for e in events if e.revision == 0]
    assert len(seqs) == len(set(seqs)), "a restarted analysis reused the stream's sequence numbers"
    after = [e for e in events if e.start > killed_at]
    assert len(after) >= 5 and any(e.fu != "rest" for e in after), "no FUs after the restart"
    assert max(e.start for e in events) <= len(samples) / 16000  # in the call's media time
    assert events[-1].end is not None  # flushed: the last FU came with its end
