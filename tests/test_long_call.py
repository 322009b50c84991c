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
    assert m2e["p50"] <= 200 and m2e["p95"] <= 250
    assert abs(report["latency_growth_ms"]) <= 30  # the last third as the first
    assert report["av_sync_ms"]["p95"] <= 33
    assert report["display_fps"] >= 5  # drawing went on (the rate is the README's: 28.8 fps idle, 18 busy)
    assert report["playout"]["underruns"] <= 5
