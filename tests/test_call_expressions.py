"""Expression sources of a call: keys, scripts, blinks and brows from the voice."""

from __future__ import annotations

import json
import wave
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.call.expression_sources import (
    BlinkGenerator,
    BrowRaiser,
    KeyExpressions,
    estimate_pitch,
    load_expression_script,
)
from lipsynch.common.errors import InvalidSpec
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import fu_from_arpabet


def test_keys_one_to_six_are_the_six_expressions() -> None:
    keys = KeyExpressions()
    names = [keys.press(str(k), 2.0) for k in range(1, 7)]
    assert [e.name for e in names if e] == ["smile", "surprise", "frown", "sadness", "anger", "blink"]
    smile = names[0]
    assert smile is not None and smile.start == 2.0 and smile.intensity_at(2.5) == pytest.approx(0.8)
    assert smile.intensity_at(smile.end + 0.01) == 0
    assert len({e.seq for e in names if e}) == 6
    assert keys.press("7", 2.0) is None


def test_script_loads_both_forms(tmp_path: Path) -> None:
    path = tmp_path / "script.json"
    path.write_text(
        json.dumps(
            [
                {"name": "blink", "points": [[3.0, 0], [3.1, 1], [3.3, 0]]},
                {"name": "smile", "start": 1.0, "end": 2.0, "intensity": 0.6},
            ]
        )
    )
    events = load_expression_script(path)
    assert [e.name for e in events] == ["smile", "blink"]
    assert events[0].intensity_at(1.5) == pytest.approx(0.6)
    assert events[0].intensity_at(0.9) == 0
    assert events[1].intensity_at(3.1) == 1.0


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("not json", "not readable JSON"),
        ('{"name": "smile"}', "JSON list"),
        ('[{"name": "wink", "start": 1, "end": 2}]', "unknown expression"),
        ('[{"name": "smile", "start": 2, "end": 1}]', "after 'start'"),
        ('[{"name": "smile", "start": 1}]', "item 0"),
        ('[{"name": "smile", "points": [[1, 2]]}]', "outside"),
    ],
)
def test_bad_scripts_name_the_problem(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(InvalidSpec, match=message):
        load_expression_script(path)
    with pytest.raises(InvalidSpec, match="does not exist"):
        load_expression_script(tmp_path / "missing.json")


def test_blinks_come_at_a_natural_rate_and_repeat_with_the_seed() -> None:
    blinks = BlinkGenerator(seed=3).advance(600.0)
    per_minute = len(blinks) / 10
    assert 10 <= per_minute <= 25
    gaps = np.diff([b.start for b in blinks])
    assert gaps.min() >= 0.8 and gaps.std() > 0.3  # irregular, never back to back
    assert [b.start for b in BlinkGenerator(seed=3).advance(600.0)] == [b.start for b in blinks]
    gen = BlinkGenerator(seed=3)
    assert gen.advance(0.5) == [] and len(gen.advance(600.0)) == len(blinks)


def test_pitch_of_a_tone_and_of_noise() -> None:
    rate = 16000
    t = np.arange(int(0.06 * rate)) / rate
    tone = (8000 * np.sin(2 * np.pi * 150 * t)).astype(np.int16)
    f0 = estimate_pitch(tone, rate)
    assert f0 is not None and abs(f0 - 150) < 3
    noise = np.random.default_rng(1).normal(0, 3000, len(t)).astype(np.int16)
    assert estimate_pitch(noise, rate) is None


def test_brows_rise_on_loud_high_vowels_of_real_speech(librivox_dir: Path) -> None:
    raised = 0
    vowels = 0
    for wav in sorted(librivox_dir.glob("*.wav")):
        with wave.open(str(wav)) as w:
            samples = np.frombuffer(w.readframes(w.getnframes()), dtype=np.int16)
        ref = json.loads(wav.with_name(wav.name.replace(".wav", ".phone.json")).read_text())
        events = [
            FuEvent(fu_from_arpabet(p["t"]), p["b"], p["b"] + p["d"]) for word in ref["w"] for p in word["w"]
        ]
        raiser = BrowRaiser()
        block = 320
        out = []
        k = 0
        for start in range(0, len(samples), block):  # streamed as a call would feed it
            raiser.add_audio(samples[start : start + block], start)
            now = (start + block) / 16000
            while k < len(events) and (events[k].end or 0) <= now - 0.1:
                out += raiser.add_fus([events[k]])
                k += 1
        vowels += sum(1 for e in events if e.fu in ("AA", "AE", "AH", "IY", "EH", "IH"))
        raised += sum(1 for e in out if e.name == "FRONT_IN")
        assert all(0 < e.intensity_at(e.start + 0.2) <= 0.7 for e in out)
    assert 1 <= raised <= vowels // 5  # some, but only on the marked syllables
