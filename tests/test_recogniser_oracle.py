"""scripts/oracle_shown.py scores what a call would show: its events are the recogniser's own."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from lipsynch.client.analysis.fu_decoder import DecoderSettings
from lipsynch.client.analysis.phone_net import BUNDLED, load
from lipsynch.client.analysis.streaming import LIVE_CALL
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.measurement.evaluation import find_clips, stream_events

from .conftest import LIBRIVOX

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "oracle_shown.py"


def oracle() -> ModuleType:
    spec = importlib.util.spec_from_file_location("oracle_shown", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["oracle_shown"] = module
    spec.loader.exec_module(module)
    return module


def test_the_network_rows_events_are_those_a_stream_emits() -> None:
    o = oracle()
    net, settings = load(BUNDLED), DecoderSettings()
    clip = find_clips([LIBRIVOX])[0]
    data = o.prepare(clip, net, settings)
    ours = o.frame_events(data.network, net.meta.lookahead + settings.lag)
    theirs, _ = stream_events(read_audio_file(clip.audio), LIVE_CALL)
    assert [(e.fu, e.start, e.end, e.seq, e.revision, e.emitted_at) for e in ours] == [
        (e.fu, e.start, e.end, e.seq, e.revision, e.emitted_at) for e in theirs
    ]


def test_the_reference_at_its_own_start_is_its_own_settled_face() -> None:
    o = oracle()
    net = load(BUNDLED)
    clip = find_clips([LIBRIVOX])[0]
    data = o.prepare(clip, net, DecoderSettings())
    rows = [("oracle", lambda d, rng: d.reference, 0, o.fixed_delay(0.5))]
    ((_, scored),) = list(o.score_rows([data], rows, 0, 30.0))
    # known long before it is shown, the face is the timeline of the reference's 10 ms frames
    assert scored.shown_vs_settled_jaw_rmse < 1e-6
    assert scored.jaw_rmse < 0.2  # the reference cut to 10 ms frames
    assert scored.closures_found == scored.closures
