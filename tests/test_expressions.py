"""Expressions combine with the mouth by the paper's max rule."""

from __future__ import annotations

import pytest

from lipsynch.common.errors import InvalidInput
from lipsynch.common.events import ExpressionEvent, FuEvent
from lipsynch.common.expressions import EXPRESSIONS, combine, expression_pose
from lipsynch.common.fu import key_positions
from lipsynch.common.muscles import JAW


def test_max_rule_per_muscle() -> None:
    iy = key_positions("IY").first or {}
    smile = expression_pose("smile", 1.0)
    out = combine(iy, [smile])
    assert out["ZMJ"] == max(iy["ZMJ"], smile["ZMJ"]) == 0.9
    assert out["RIS"] == smile["RIS"]
    assert out[JAW] == iy[JAW]
    half = combine(iy, [expression_pose("smile", 0.5)])
    assert half["ZMJ"] == 0.9 and half["RIS"] == pytest.approx(0.15)


def test_jaw_takes_the_wider_opening_and_expressions_never_add() -> None:
    aa = key_positions("AA").first or {}
    out = combine(aa, [expression_pose("surprise", 1.0), expression_pose("surprise", 1.0)])
    assert out[JAW] == 94.25
    assert out["FRONT_IN"] == 1.0
    p = key_positions("p").first or {}
    assert combine(p, [expression_pose("surprise", 0.5)])[JAW] == pytest.approx(91.5)


def test_every_preset_is_in_range() -> None:
    for name in EXPRESSIONS:
        pose = expression_pose(name, 1.0)
        assert all(0 <= v <= 1 for k, v in pose.items() if k != JAW)


def test_expression_envelope_is_piecewise_linear_and_zero_outside() -> None:
    ev = ExpressionEvent("blink", ((1.0, 0.0), (1.05, 1.0), (1.2, 0.0)))
    assert ev.intensity_at(0.9) == 0
    assert ev.intensity_at(1.025) == pytest.approx(0.5)
    assert ev.intensity_at(1.05) == 1.0
    assert ev.intensity_at(1.125) == pytest.approx(0.5)
    assert ev.intensity_at(1.3) == 0


def test_bad_events_are_refused() -> None:
    with pytest.raises(InvalidInput, match="unknown expression"):
        ExpressionEvent("wink", ((0.0, 1.0),))
    with pytest.raises(InvalidInput):
        ExpressionEvent("smile", ((1.0, 0.5), (1.0, 0.5)))
    with pytest.raises(InvalidInput):
        ExpressionEvent("smile", ((1.0, 1.5),))
    with pytest.raises(InvalidInput):
        FuEvent("AA", 1.0, 0.5)
    with pytest.raises(InvalidInput):
        FuEvent("AA", -1.0)
