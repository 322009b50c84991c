"""The trained recogniser as a call runs it: real recordings, a fixed lag, noise and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.analysis.net_analyzer import NetAnalyzer
from lipsynch.client.analysis.streaming import LIVE_CALL, AnalyzerConfig
from lipsynch.client.audio.blocks import RATE, blocks_of
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.measurement.evaluation import evaluate, find_clips, stream_events, total
from lipsynch.client.measurement.noise import clipped, dc_offset, noise_signal, peak_dbfs, to_int16
from lipsynch.client.measurement.scores import final_spans, trajectory
from lipsynch.client.measurement.shown import shown_trajectory
from lipsynch.common.errors import AudioFormatError, InvalidInput
from lipsynch.common.fu import CLOSED_FUS, REST

from .conftest import LIBRIVOX

MODEL = AnalyzerConfig(search="model")


def run(samples: np.ndarray, block: int = 320) -> list:
    events, _ = stream_events(samples, MODEL, block_samples=block)
    return events


@pytest.fixture(scope="module")
def speech() -> np.ndarray:
    return read_audio_file(sorted(LIBRIVOX.glob("*.wav"))[0])


def test_every_fu_is_emitted_at_the_same_fixed_lag_and_never_revised(speech: np.ndarray) -> None:
    analyzer = NetAnalyzer()
    lag = (analyzer.latency_frames + 1) * 0.01
    # fed a frame at a time, every FU goes out exactly `lag` after it starts
    events = run(speech, block=160)
    assert len(events) > 20
    latencies = [e.emitted_at - e.start for e in events if e.revision == 0]
    assert max(latencies) - min(latencies) < 1e-6 and abs(latencies[0] - lag) < 1e-6
    # in a call's 20 ms blocks, a decision that falls inside a block goes out at its end: 10 ms later,
    # and never past 100 ms
    events = run(speech, block=320)
    latencies = [e.emitted_at - e.start for e in events if e.revision == 0]
    assert min(latencies) > lag - 1e-6 and max(latencies) < lag + 0.01 + 1e-6 and max(latencies) <= 0.1 + 1e-6
    revised = [e for e in events if e.revision > 0]
    assert len(revised) == 1 and revised[0].seq == events[-1].seq and revised[0].end is not None
    assert [e.seq for e in events if e.revision == 0] == list(range(len(events) - 1))


def test_the_events_do_not_depend_on_the_block_size(speech: np.ndarray) -> None:
    def key(events: list) -> list:
        return [(e.fu, e.start, e.seq, e.revision) for e in events]

    base = key(run(speech[: RATE * 3], 320))
    for block in (160, 441, 1600):
        assert key(run(speech[: RATE * 3], block)) == base


def test_the_recogniser_finds_the_closures_and_follows_the_jaw_on_the_real_clips() -> None:
    """A bound on what would be a broken model (the shipped one's figures are in the README)."""
    scores = evaluate(find_clips([LIBRIVOX]), MODEL, offline=False)
    pooled = total([s for s in scores if s.name != "total"])
    # shipped: shown 1.37, settled 1.19, 23/29 at precision 0.89; PocketSphinx's allphone search, which a
    # call used before, showed 1.59; a jaw that never moves scores about 2.1
    assert pooled.closures_found >= 20, f"{pooled.closures_found}/{pooled.closures} closures"
    assert pooled.shown_jaw_rmse < 1.5 and pooled.jaw_rmse < 1.35
    assert pooled.closure_precision > 0.75 and pooled.vowels_closed_share < 0.02


def quiet_mouth(samples: np.ndarray) -> float:
    """Seconds the shown mouth is open more than a degree."""
    events = run(samples)
    shown = shown_trajectory(events, len(samples) / RATE)
    return float(np.sum(shown[:, 0] - 90.0 > 1.0)) / 100.0


@pytest.mark.parametrize("kind", ["silence", "white", "pink", "fan", "keyboard"])
def test_silence_hiss_and_keyboard_noise_alone_keep_the_mouth_closed(kind: str) -> None:
    n = RATE * 5
    if kind == "silence":
        samples = np.zeros(n, dtype=np.int16)
    else:
        samples = to_int16(noise_signal(kind, n, seed=4) * 32767 * 10 ** (-35 / 20))
    assert quiet_mouth(samples) <= 0.3  # of 5 s


def test_bad_recordings_analyse_without_error(speech: np.ndarray, tmp_path: Path) -> None:
    import wave

    eight = tmp_path / "8k.wav"
    with wave.open(str(eight), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(8000)
        w.writeframes(speech[::2].tobytes())
    for samples in (
        read_audio_file(eight),
        clipped(speech, 18.0),
        dc_offset(speech, 4000),
        peak_dbfs(speech, -45.0),
        speech[:100],
        np.zeros(0, dtype=np.int16),
    ):
        events = run(samples)
        spans = final_spans(events)
        duration = len(samples) / RATE
        if duration > 0.05:
            assert abs(spans[-1].end - duration) < 0.011
            assert np.all(np.isfinite(trajectory(spans, duration)))


def test_speech_opens_the_mouth_and_the_analysis_is_mostly_speech(speech: np.ndarray) -> None:
    spans = final_spans(run(speech))
    talking = sum(s.end - s.start for s in spans if s.fu != REST)
    assert talking > 0.5 * len(speech) / RATE
    assert any(s.fu in CLOSED_FUS for s in spans)


def test_the_analysis_refuses_what_it_cannot_analyse(speech: np.ndarray) -> None:
    with pytest.raises(AudioFormatError):
        NetAnalyzer(rate=8000)
    analyzer = NetAnalyzer()
    blocks = list(blocks_of(speech[:3200], 320))
    analyzer.feed(blocks[1])
    with pytest.raises(InvalidInput):
        analyzer.feed(blocks[0])
    analyzer.finish()
    with pytest.raises(InvalidInput):
        analyzer.feed(blocks[2])


def test_a_live_call_analyses_with_the_recogniser() -> None:
    assert LIVE_CALL.search == "model"
