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
    assert m2e["count"] >= 1150  # every packet of 24.7 s probed and played
    # The targets (p95 250 ms, growth 30 ms, AV sync 33 ms, 28 fps) are `scripts/bench.sh`'s; here what
    # would be a bug at any speed: a delay past the jitter buffer's cap, or one that keeps growing.
    assert m2e["p99"] <= 400
    assert abs(report["latency_growth_ms"]) <= 100  # the last third as the first, give or take a busy spell
    frame_ms = 1000.0 / max(report["display_fps"], 1.0)
    assert report["av_sync_ms"]["p95"] <= max(33.0, 2 * frame_ms)
    assert report["display_fps"] >= 3  # drawing went on (the rate is the README's: 28.8 fps idle, 18 busy)
    assert report["playout"]["underruns"] <= 60  # of 1235 packets: a stall now and then, not a stream
