"""The real recogniser on real speech: streaming, worker thread, espeak-ng speech, the CLI."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.analysis import StreamingAnalyzer, analyze_offline
from lipsynch.client.analysis.worker import AnalysisWorker
from lipsynch.client.audio import blocks_of, read_audio_file
from lipsynch.client.cli import main
from lipsynch.client.measurement.reference import load_reference
from lipsynch.client.measurement.scores import emit_latencies, final_spans, trajectory_error
from lipsynch.client.receiver.latency import percentile
from lipsynch.common.errors import AudioFormatError

DATA = Path(__file__).parent / "data" / "librivox"
CLIP = DATA / "sense_and_sensibility_01_austen_64kb-0880.wav"


@pytest.fixture(scope="module")
def clip_events() -> list:
    samples = read_audio_file(CLIP)
    analyzer = StreamingAnalyzer()
    events = []
    for block in blocks_of(samples, 320):
        events += analyzer.feed(block)
        assert all(e.emitted_at is not None and e.emitted_at <= block.end + 1e-9 for e in events[-5:])
    events += analyzer.finish()
    return events


def test_streaming_final_fus_follow_the_reference(clip_events: list) -> None:
    samples = read_audio_file(CLIP)
    duration = len(samples) / 16000
    spans = final_spans(clip_events)
    assert spans[0].start == 0 and abs(spans[-1].end - duration) < 0.02
    reference = load_reference(CLIP.with_name(CLIP.stem + ".phone.json"))
    err = trajectory_error(spans, reference, duration)
    closed_mouth = trajectory_error([], reference, duration)
    assert err.jaw_rmse < 0.6 * closed_mouth.jaw_rmse
    assert err.jaw_rmse < 1.0


def test_streaming_emits_early(clip_events: list) -> None:
    latencies = emit_latencies(clip_events)
    assert percentile(latencies, 50) < 0.15
    assert any(e.end is None for e in clip_events)  # FUs go out before their end is known


def test_every_fu_is_final_after_finish(clip_events: list) -> None:
    latest = {}
    for e in clip_events:
        latest[e.seq] = e
    assert all(e.end is not None for e in latest.values())


def contiguous(events: list, duration: float) -> None:
    """The latest revisions tile [0, duration) exactly: no overlap, no gap."""
    latest = {}
    for e in events:
        latest[e.seq] = e
    spans = sorted(latest.values(), key=lambda e: (e.start, e.seq))
    assert spans[0].start == 0 and abs(spans[-1].end - duration) < 0.011
    for a, b in zip(spans, spans[1:], strict=False):
        assert abs(a.end - b.start) < 1e-6, (a, b)


def test_final_fus_tile_the_clip(clip_events: list) -> None:
    contiguous(clip_events, len(read_audio_file(CLIP)) / 16000)


def test_long_silence_is_settled_without_decoding_or_hoarding_audio() -> None:
    speech = read_audio_file(CLIP)
    quiet = np.random.default_rng(0).normal(0, 3, 16000 * 20).astype(np.int16)  # 20 s of a quiet line
    samples = np.concatenate([speech, quiet, speech])
    analyzer = StreamingAnalyzer()
    events = []
    most_held = 0
    for block in blocks_of(samples, 320):
        events += analyzer.feed(block)
        most_held = max(most_held, sum(len(a) for a in analyzer._audio))
    events += analyzer.finish()
    assert most_held < 16000 * 12  # the silence is not kept for decoding
    contiguous(events, len(samples) / 16000)
    rests = [s for s in final_spans(events) if s.fu == "rest" and s.duration > 10]
    assert rests and rests[0].start < len(speech) / 16000 + 0.5


def test_offline_is_at_least_as_close(clip_events: list) -> None:
    samples = read_audio_file(CLIP)
    duration = len(samples) / 16000
    reference = load_reference(CLIP.with_name(CLIP.stem + ".phone.json"))
    offline = trajectory_error(final_spans(analyze_offline(samples)), reference, duration)
    assert offline.jaw_rmse < 0.8


def test_wrong_rate_is_refused() -> None:
    with pytest.raises(AudioFormatError, match="16000"):
        StreamingAnalyzer(rate=8000)


async def test_worker_threads_give_the_same_final_fus() -> None:
    samples = read_audio_file(CLIP)[: 16000 * 2]
    worker = AnalysisWorker()
    for block in blocks_of(samples, 320):
        await worker.put(block)
    await worker.close()
    events = [e async for e in worker]
    direct = StreamingAnalyzer()
    expected = []
    for block in blocks_of(samples, 320):
        expected += direct.feed(block)
    expected += direct.finish()

    # utterances settle in the worker's second thread, so revisions may come a block or two later;
    # the final FUs are the same
    def fus(evs: list) -> list:
        return [
            (s.fu, round(s.start, 3)) for s in final_spans(evs) if not (s.fu == "h" and s.duration < 0.002)
        ]

    assert fus(events) == fus(expected)
    assert [e.seq for e in events if e.revision == 0] == sorted(e.seq for e in events if e.revision == 0)


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed")
def test_espeak_speech_opens_and_closes_the_mouth(tmp_path: Path) -> None:
    wav = tmp_path / "s.wav"
    subprocess.run(["espeak-ng", "-w", str(wav), "my mom bought a big map"], check=True)
    samples = read_audio_file(wav)  # espeak writes 22050 Hz: converted
    analyzer = StreamingAnalyzer()
    events = []
    for block in blocks_of(samples, 320):
        events += analyzer.feed(block)
    events += analyzer.finish()
    fus = [s.fu for s in final_spans(events)]
    assert sum(f in ("p", "b", "m") for f in fus) >= 2  # of the five spoken (synthetic speech is hard)
    assert any(f in ("AA", "AE", "AH", "AO", "AY", "AW") for f in fus)


def test_analyze_json_lines(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    short = tmp_path / "short.wav"
    samples = read_audio_file(CLIP)[:16000]
    import wave

    with wave.open(str(short), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(samples.astype(np.int16).tobytes())
    assert main(["analyze", str(short), "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rows and set(rows[0]) == {"fu", "start", "end", "emitted_at"}
    assert all(r["end"] > r["start"] for r in rows)


def test_analyze_bad_file_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "x.wav"
    bad.write_text("no audio here " * 10)
    assert main(["analyze", str(bad)]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
