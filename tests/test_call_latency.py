"""Latency bookkeeping and the pixel/sound cross-correlation, on constructed signals."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lipsynch.client.measurement.latency_plot import write_latency_png
from lipsynch.client.measurement.sync_check import audio_envelope, best_lag
from lipsynch.client.receiver.latency import LatencyLog, percentile


def test_percentiles() -> None:
    assert percentile([3, 1, 2], 50) == 2
    assert percentile([0, 10], 95) == pytest.approx(9.5)
    assert math.isnan(percentile([], 50))


def test_mouth_to_ear_and_stages_from_stamps() -> None:
    log = LatencyLog(device_latency=0.01)
    for seq in range(100):
        t = seq * 0.02
        log.stamp(seq, "capture", t)
        log.stamp(seq, "send", t + 0.001)
        if seq % 10 == 0:
            log.stamp(seq, "server", t + 0.002)
        log.stamp(seq, "receive", t + 0.003 + (0.02 if seq == 50 else 0.0))
        log.stamp(seq, "playout", t + 0.150)
    log.stamp(100, "capture", 5.0)  # never played: not counted
    for _ in range(10):
        log.add_av_sync(1.000, 1.004)
    report = log.report()
    m2e = report["mouth_to_ear_ms"]
    assert isinstance(m2e, dict) and m2e["count"] == 100 and m2e["p50"] == pytest.approx(160.0)
    stages = report["stages_ms"]
    assert isinstance(stages, dict)
    assert stages["uplink"]["count"] == 10 and stages["uplink"]["p50"] == pytest.approx(1.0)
    assert stages["network"]["max"] == pytest.approx(22.0)
    # the stages' means add up to mouth-to-ear's (their medians need not)
    parts = sum(stages[name]["mean"] for name in ("encode", "network", "jitter_buffer", "device"))
    assert parts == pytest.approx(m2e["mean"])
    assert report["av_sync_ms"] == {"p50": 4.0, "p95": 4.0, "count": 10, "max": 4.0}
    json.dumps(report, allow_nan=False)  # valid JSON, no NaN even for empty stages
    with pytest.raises(ValueError):
        log.stamp(1, "teleport", 0.0)


def test_latency_png_is_drawn(tmp_path: Path) -> None:
    log = LatencyLog()
    rng = np.random.default_rng(0)
    for seq in range(200):
        log.stamp(seq, "capture", seq * 0.02)
        log.stamp(seq, "send", seq * 0.02 + 0.002)
        log.stamp(seq, "receive", seq * 0.02 + 0.004)
        log.stamp(seq, "playout", seq * 0.02 + 0.1 + rng.uniform(0, 0.01))
        log.add_av_sync(0, rng.normal(0, 0.003))
    path = tmp_path / "latency.png"
    write_latency_png(path, log)
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape == (1040, 900, 3)
    blue = (image[..., 2] > 150) & (image[..., 0] < 100)
    assert blue[:260].sum() > 300  # the line of mouth-to-ear over time
    assert blue[260:520].sum() > 500 and blue[780:].sum() > 500  # both histograms have bars
    # The line sits at about 105 ms: in the lower half of the panel, whose top is 250 ms.
    rows = np.nonzero(blue[28:220].any(axis=1))[0] + 28
    assert rows.min() > 28 + (220 - 28) * 0.4


@pytest.mark.parametrize("true_lag", [-0.1, -0.033, 0.0, 0.02, 0.0667, 0.2])
def test_best_lag_recovers_a_known_shift(true_lag: float) -> None:
    rate = 100.0
    rng = np.random.default_rng(5)
    t = np.arange(0, 8, 1 / rate)
    sound = np.convolve(rng.normal(size=t.size), np.ones(9) / 9, mode="same")
    shift = true_lag * rate
    picture = np.interp(t - true_lag, t, sound)  # picture(t) = sound(t - lag)
    lag, corr = best_lag(picture, sound, rate)
    assert lag == pytest.approx(true_lag, abs=0.004 + 0.1 * abs(shift) / rate)
    assert corr > 0.9


def test_envelope_per_frame() -> None:
    rate, fps = 16000, 30
    x = np.zeros(rate, dtype=np.int16)
    x[rate // 2 :] = 1000
    env = audio_envelope(x, rate, fps, 30)
    assert env[:15].max() == 0 and env[15:].min() == pytest.approx(1000)


def test_a_stage_below_zero_is_drawn_from_an_axis_that_reaches_it(tmp_path: Path) -> None:
    """Under load a packet can be stamped played before it was received (a slot concealed before the
    late packet came): the per-stage panel then draws that stage's bar from 0 downwards, not an error."""
    log = LatencyLog()
    for seq in range(200):
        log.stamp(seq, "capture", seq * 0.02)
        log.stamp(seq, "send", seq * 0.02 + 0.002)
        log.stamp(seq, "playout", seq * 0.02 + 0.15)
        log.stamp(seq, "receive", seq * 0.02 + 0.16 + (seq % 7) * 0.001)  # after its playout
    path = tmp_path / "latency.png"
    write_latency_png(path, log)
    assert np.asarray(Image.open(path).convert("RGB")).shape == (1040, 900, 3)
