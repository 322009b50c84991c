"""The measures of docs/design.md section 5.1 on spans whose answers are known, and lipsynch eval."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lipsynch.client.cli import main
from lipsynch.client.measurement.evaluation import find_clips
from lipsynch.client.measurement.reference import load_reference
from lipsynch.client.measurement.scores import closure_counts, emit_latencies, trajectory_error
from lipsynch.common.errors import InvalidInput
from lipsynch.common.events import FuEvent
from lipsynch.common.timeline import FuSpan

DATA = Path(__file__).parent / "data" / "librivox"


def test_identical_spans_score_zero_and_a_shut_mouth_scores_high() -> None:
    ref = load_reference(DATA / "sense_and_sensibility_01_austen_64kb-0870.phone.json")
    same = trajectory_error(ref, ref, 7.1)
    assert same.jaw_rmse == 0 and same.lip_rmse == 0
    shut = trajectory_error([], ref, 7.1)
    assert 1.5 < shut.jaw_rmse < 4.0


def test_jaw_rmse_of_a_known_offset() -> None:
    ref = [FuSpan("AA", 0.0, 1.0)]  # 94.25 held
    ana = [FuSpan("AH", 0.0, 1.0)]  # 94.5 held
    assert trajectory_error(ana, ref, 1.0).jaw_rmse == pytest.approx(0.25)


def test_closure_recall_and_precision() -> None:
    ref = [
        FuSpan("AA", 0, 0.2),
        FuSpan("m", 0.2, 0.25),
        FuSpan("AA", 0.25, 0.5),
        FuSpan("b", 0.5, 0.52),
        FuSpan("AA", 0.52, 0.8),
    ]
    ana = [
        FuSpan("AA", 0, 0.23),
        FuSpan("p", 0.23, 0.27),
        FuSpan("AA", 0.27, 0.6),
        FuSpan("m", 0.6, 0.7),
        FuSpan("AA", 0.7, 0.8),
    ]
    c = closure_counts(ana, ref)
    assert (c.reference, c.found) == (1, 1)  # the 20 ms b is too short to count
    assert (c.analysed, c.confirmed) == (2, 1)  # the m at 0.6 is 80 ms after the b ended
    assert c.recall == 1.0 and c.precision == 0.5


def test_emit_latency_uses_the_first_emission_and_the_final_start() -> None:
    events = [FuEvent("AH", 0.30, None, 1, 0, 0.38), FuEvent("AA", 0.28, 0.4, 1, 1, 0.9)]
    assert emit_latencies(events) == [pytest.approx(0.10)]


def test_find_clips_refuses_a_folder_without_references(tmp_path: Path) -> None:
    with pytest.raises(InvalidInput, match="phone.json"):
        find_clips([tmp_path])
    assert len(find_clips([DATA])) == 5


def test_eval_command_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "scores.json"
    clip = DATA / "sense_and_sensibility_01_austen_64kb-0880.wav"
    assert main(["eval", str(clip), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "streaming" in table and "offline" in table
    doc = json.loads(out.read_text())
    streaming = doc["total"]["streaming"]
    assert streaming["closures"] == 2 and 0 < streaming["jaw_rmse"] < 2.44
    assert streaming["latency_p50"] is not None and doc["total"]["offline"]["latency_p50"] is None
