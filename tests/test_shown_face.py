"""The face as shown: a stream of events replayed through a receiver, against the settled answer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lipsynch.client.measurement.scores import final_spans, trajectory
from lipsynch.client.measurement.shown import mouth_error, shown_trajectory
from lipsynch.common.events import FuEvent

SPEECH = [
    ("rest", 0.0, 0.2),
    ("m", 0.2, 0.3),
    ("AA", 0.3, 0.6),
    ("p", 0.6, 0.7),
    ("IY", 0.7, 1.0),
    ("rest", 1.0, 1.5),
]


def events(emit_lag: float, revise: dict[int, str] | None = None, revise_lag: float = 0.0) -> list[FuEvent]:
    out = [
        FuEvent(fu, start, end, seq=i, emitted_at=start + emit_lag)
        for i, (fu, start, end) in enumerate(SPEECH)
    ]
    for i, fu in (revise or {}).items():
        _, start, end = SPEECH[i]
        out.append(FuEvent(fu, start, end, seq=i, revision=1, emitted_at=start + revise_lag))
    return out


def test_events_known_in_time_show_the_settled_face() -> None:
    evs = events(emit_lag=-1.0)
    shown = shown_trajectory(evs, 1.5)
    assert mouth_error(shown, trajectory(final_spans(evs), 1.5)).jaw_rmse < 1e-6


def test_a_revision_that_comes_too_late_is_not_shown_and_counts_against_the_face() -> None:
    settled_in_time = events(emit_lag=0.03, revise={2: "UW"}, revise_lag=0.05)
    settled_late = events(emit_lag=0.03, revise={2: "UW"}, revise_lag=2.0)
    final = trajectory(final_spans(settled_late), 1.5)
    on_time = mouth_error(shown_trajectory(settled_in_time, 1.5), final).jaw_rmse
    late = mouth_error(shown_trajectory(settled_late, 1.5), final).jaw_rmse
    assert on_time < 0.3 < late  # AA (jaw open wide) was shown where the settled answer says UW


def test_eval_reports_the_face_as_shown(tmp_path: Path) -> None:
    import json

    from lipsynch.client.cli import main

    clip = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"
    out = tmp_path / "scores.json"
    assert main(["eval", str(clip), "--no-offline", "--json", str(out)]) == 0
    total = json.loads(out.read_text())["total"]["streaming"]
    assert np.isfinite(total["shown_jaw_rmse"]) and total["shown_jaw_rmse"] > 0
    assert total["shown_jaw_rmse"] >= total["jaw_rmse"] * 0.8  # the viewer's face is not better than settled
    assert np.isfinite(total["shown_vs_settled_jaw_rmse"]) and np.isfinite(total["shown_lip_rmse"])


def test_what_a_call_sends_shows_the_viewer_at_least_as_good_a_face_as_the_settled_analysis() -> None:
    """A call's analysis has no settling pass: its corrections would land after the face was shown."""
    from lipsynch.client.analysis.streaming import LIVE_CALL, AnalyzerConfig
    from lipsynch.client.measurement.evaluation import evaluate, find_clips, total

    clip = Path(__file__).parent / "data/librivox/sense_and_sensibility_01_austen_64kb-0870.phone.json"
    clips = find_clips([clip])
    words = total([s for s in evaluate(clips, AnalyzerConfig(), offline=False)])
    call = total([s for s in evaluate(clips, LIVE_CALL, offline=False)])
    assert call.shown_jaw_rmse <= words.shown_jaw_rmse + 0.05  # measured 1.68 against 1.68 here
    assert call.rtf < 0.6 * words.rtf  # and it costs far less CPU
    assert call.events < words.events
