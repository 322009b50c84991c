"""The in-process call: real Opus, the simulated link, jitter buffer, scheduler, virtual clock."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.cli import main
from lipsynch.client.measurement import simulate as sim
from lipsynch.common.errors import InvalidInput

CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"


def run(**config: float) -> sim.SimulationResult:
    samples = sim.read_audio(CLIP)
    source = sim.ReferenceFuSource(sim.load_reference_spans(sim.reference_for(CLIP)))
    return sim.simulate(samples, source, sim.SimulationConfig(**config), audio_name=str(CLIP))  # type: ignore[arg-type]


def test_jittery_drifting_link_meets_the_lip_sync_and_delay_targets() -> None:
    result = run(jitter=0.06, drift_ppm=1000.0)
    assert result.mouth_to_ear_p95_ms <= 250.0
    assert abs(result.visual_lag_ms) <= 33.0
    assert result.underruns == 0
    assert result.pose_rmse_deg < 1.5
    assert 60.0 <= result.playout_delay_ms <= 230.0
    assert 14.0 < result.audio_kbps < 24.0
    assert result.sim_seconds < result.duration_s  # faster than real time


def test_a_quiet_link_needs_less_delay_than_a_jittery_one() -> None:
    quiet = run(jitter=0.0)
    jittery = run(jitter=0.06, drift_ppm=1000.0)
    assert quiet.underruns == 0 and quiet.concealed == 0 and quiet.late_audio_drops == 0
    assert quiet.mouth_to_ear_p95_ms < jittery.mouth_to_ear_p95_ms
    assert abs(quiet.visual_lag_ms) <= 33.0


def test_lost_packets_are_concealed_and_lost_fus_bridged() -> None:
    result = run(jitter=0.03, loss=0.05, seed=1)
    assert result.concealed > 0
    assert result.underruns == 0
    assert abs(result.visual_lag_ms) <= 33.0


def test_played_audio_is_the_recording_delayed_by_the_playout() -> None:
    samples = sim.read_audio(CLIP)
    source = sim.ReferenceFuSource(sim.load_reference_spans(sim.reference_for(CLIP)))
    blocks: list[np.ndarray] = []

    def keep(item: sim.PlayedFrame, pcm: np.ndarray) -> None:
        if item.frame is not None and item.frame.advances:
            blocks.append(pcm)

    result = sim.simulate(samples, source, sim.SimulationConfig(jitter=0.0), on_audio=keep)
    out = np.concatenate(blocks)
    assert abs(len(out) - len(samples)) <= 4 * 320
    envelope = lambda x: np.sqrt(np.convolve(x.astype(float) ** 2, np.ones(800) / 800, "valid"))  # noqa: E731
    n = min(len(out), len(samples)) - 2000
    assert np.corrcoef(envelope(samples[:n]), envelope(out[111 : 111 + n]))[0, 1] > 0.97
    assert result.skipped == 0


def test_cli_prints_one_json_object(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        [
            "simulate",
            "--audio",
            str(CLIP),
            "--fu-source",
            "reference",
            "--jitter-ms",
            "60",
            "--drift-ppm",
            "1000",
            "--json",
        ]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "playout_delay_ms",
        "mouth_to_ear_p95_ms",
        "visual_lag_ms",
        "pose_rmse_deg",
        "late_fu_share",
        "underruns",
    ):
        assert key in data
    assert data["drift_ppm"] == 1000.0 and data["jitter_ms"] == 60.0


def test_cli_reports_bad_input_in_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["simulate", "--audio", str(tmp_path / "nothing.wav"), "--fu-source", "reference"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("lipsynch: error:") and "nothing.wav" in err and len(err.strip().splitlines()) == 1
    assert main(["simulate", "--audio", str(CLIP), "--loss", "1.5"]) == 1
    assert "--loss" in capsys.readouterr().err


def test_receiver_keeps_the_audio_buffer_above_both_the_look_ahead_and_its_own_floor() -> None:
    from lipsynch.client.media.clock import ManualClock
    from lipsynch.client.media.jitter import JitterBuffer
    from lipsynch.client.receiver.playout import ReceiverPlayout
    from lipsynch.client.receiver.scheduler import LookAheadScheduler

    clock = ManualClock()
    looked = ReceiverPlayout(clock, scheduler=LookAheadScheduler(initial_delay=0.15))
    assert looked.jitter_buffer.min_delay == pytest.approx(0.13)
    floored = ReceiverPlayout(
        clock,
        scheduler=LookAheadScheduler(initial_delay=0.15),
        jitter_buffer=JitterBuffer(0.02, min_delay=0.3),
    )
    assert floored.jitter_buffer.min_delay == pytest.approx(0.3)


@pytest.mark.slow
def test_the_real_streaming_analysis_drives_the_call() -> None:
    if not sim.AnalyzerFuSource.available():
        pytest.skip("the streaming analysis is not installed")
    samples = sim.read_audio(CLIP)
    config = sim.SimulationConfig(jitter=0.06, drift_ppm=1000.0)
    result = sim.simulate(samples, sim.AnalyzerFuSource(), config)
    assert result.fu_source == "analysis" and result.fu_events > 20
    assert result.mouth_to_ear_p95_ms <= 250.0
    assert abs(result.visual_lag_ms) <= 33.0
    assert result.underruns == 0


@pytest.mark.slow
def test_it_analyses_as_a_call_does_unless_asked_for_the_settling_pass() -> None:
    if not sim.AnalyzerFuSource.available():
        pytest.skip("the streaming analysis is not installed")
    samples = sim.read_audio(CLIP)
    call = sim.simulate(samples, sim.AnalyzerFuSource(), sim.SimulationConfig())
    words = sim.simulate(samples, sim.AnalyzerFuSource(search="words"), sim.SimulationConfig())
    # the settling pass revises FUs a second or more behind the voice: more events, none of them in
    # time to be seen, so the face shown is far from what that analysis ends on (measured 0.33 and 1.58)
    assert words.fu_events > call.fu_events
    assert words.pose_rmse_deg > call.pose_rmse_deg + 0.5
    with pytest.raises(InvalidInput, match="call or words"):
        sim.AnalyzerFuSource(search="wordz").emissions(samples, 16000)


def test_link_model_jitter_loss_and_order() -> None:
    free = sim.SimulatedLink(sim.LinkModel(base_delay=0.02, jitter=0.06, loss=0.1), seed=5)
    sends = np.arange(5000) * 0.02
    arrivals = [free.send(float(t)) for t in sends]
    delivered = [(t, a) for t, a in zip(sends, arrivals, strict=True) if a is not None]
    assert 0.08 < 1 - len(delivered) / len(sends) < 0.12
    extra = np.array([a - t - 0.02 for t, a in delivered])
    assert extra.min() >= 0 and abs(np.percentile(extra, 95) - 0.06) < 0.006
    assert any(b < a for (_, a), (_, b) in zip(delivered, delivered[1:], strict=False))  # reordering happens
    ordered = sim.SimulatedLink(sim.LinkModel(jitter=0.06, ordered=True), seed=5)
    times = [ordered.send(float(t)) for t in sends]
    assert all(b >= a for a, b in zip(times, times[1:], strict=False))  # type: ignore[operator]


def test_one_ordered_stream_like_a_websocket_keeps_lip_sync() -> None:
    result = run(jitter=0.06, drift_ppm=1000.0, ordered=True)
    assert abs(result.visual_lag_ms) <= 33.0
    assert result.underruns == 0 and result.late_audio_drops == 0
    assert result.mouth_to_ear_p95_ms <= 250.0
