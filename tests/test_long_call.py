"""A call that lasts: 25 s of continuous speech through the loopback, as a user would run it.

The five corpus clips joined end to end (one reader, 24.7 s). The delay
must not grow over the call, and stays a conversation's.
"""

from __future__ import annotations

import json
import wave
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.cli import main

from .call_bounds import DRAWING_FPS, assert_delay_bounded, delivered_in_time

DATA = Path(__file__).parent / "data" / "librivox"


@pytest.mark.slow
def test_latency_holds_over_25_seconds_of_continuous_speech(tmp_path: Path) -> None:
    joined = np.concatenate([read_audio_file(p) for p in sorted(DATA.glob("*.wav"))])
    audio = tmp_path / "long.wav"
    with wave.open(str(audio), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(joined.astype("<i2").tobytes())
    out = tmp_path / "out"
    assert main(["loopback", "--audio", str(audio), "--headless", "--out", str(out), "--no-check"]) == 0
    report = json.loads((out / "latency.json").read_text())
    m2e = report["mouth_to_ear_ms"]
    # every packet of 24.7 s probed and played, but those skipped to catch up after a busy spell
    assert m2e["count"] >= 1150 - report["playout"]["skipped"]
    # The targets (p95 250 ms, growth 30 ms, AV sync 33 ms, 28 fps) are `scripts/bench.sh`'s; here what
    # would be a bug at any speed: where this machine delivered the packets in time (call_bounds.py), a
    # delay past the jitter buffer's cap, one that grows over the call (a clock drifting, a buffer
    # filling: one that falls is not, a loaded machine's call starting behind and catching up, -138 ms at
    # load 10-15), or a stream of stalls.
    assert_delay_bounded(report, 400)
    if delivered_in_time(report):
        assert report["latency_growth_ms"] <= 100  # the last third no later, give or take a busy spell
        assert report["playout"]["underruns"] <= 60  # of 1235 packets: a stall now and then, not a stream
    frame_ms = 1000.0 / max(report["display_fps"], 1.0)
    assert report["av_sync_ms"]["p95"] <= max(33.0, 2 * frame_ms)
    assert report["display_fps"] >= DRAWING_FPS  # drawing went on (the README's rate: 28.8 fps idle, 18 busy)
