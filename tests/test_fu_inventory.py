"""The FU inventory reproduces the paper's Tables 1 and 2 exactly."""

from __future__ import annotations

import pytest

from lipsynch.common.errors import UnknownFu
from lipsynch.common.fu import (
    ARPABET_TO_FU,
    ARTICULATION,
    FU_NAMES,
    PAPER_DIPHTHONGS,
    PAPER_PHONEMES,
    fu_from_arpabet,
    key_positions,
)
from lipsynch.common.muscles import JAW, MUSCLES, PARAMETERS

# Table 1 as printed: phoneme -> (muscles, factors). "ILI&S" is both ILI and ILS.
TABLE_1 = """
AA | Jaw | 94.25
AE | ZMJ Jaw | 0.85 94
AH | Jaw | 94.5
AO | ILI Jaw | 0.75 95
AX | Jaw | 96
CH | ILI&S Jaw | 1 92
DH | Jaw | 90.75
EH | ZMJ Jaw | 0.65 92
ER | Jaw | 92
IH | Jaw | 93.5
IY | ZMJ Jaw | 0.9 91.5
SH | ILI Jaw | 1.5 93
TH | Jaw | 90.75
UH | ILI&S Jaw | 1 90.4
UW | ILI&S Jaw | 1 90.4
WH | ILI&S Jaw | 1 91
ZH | ILI Jaw | 1.5 93
d | Jaw | 90.75
f | ILI&S | 1
g | Jaw | 91.5
j | ILI&S Jaw | 1 92.5
k | Jaw | 91.5
l | ILI Jaw | 1 96
n | Jaw | 91.5
r | ILI&S Jaw | 0.5 90.5
s | ZMJ Jaw | 0.5 90.75
t | Jaw | 91.5
v | ILI Mentalis Jaw | 1 1 90.75
w | ILI Jaw | 1 95.5
y | Jaw | 91.5
z | Jaw | 90.75
"""

TABLE_2 = """
AW | Jaw | 94 | ILI&S Jaw | 1 91
AY | Jaw | 93.5 | Jaw | 91.4
EY | Jaw | 91.25 | ZMJ Jaw | 0.9 91.25
OW | ILI Jaw | 0.5 93 | ILI Jaw | 1 96
OY | ILI Jaw | 0.5 94 | ILI Jaw | 0.25 90.75
"""

NAMES = {"Jaw": [JAW], "ILI&S": ["ILI", "ILS"], "ILI": ["ILI"], "ZMJ": ["ZMJ"], "Mentalis": ["MENT"]}


def _row(muscles: str, factors: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for muscle, factor in zip(muscles.split(), factors.split(), strict=True):
        for name in NAMES[muscle]:
            out[name] = float(factor)
    return out


def _table_1() -> dict[str, dict[str, float]]:
    rows = {}
    for line in TABLE_1.strip().splitlines():
        fu, muscles, factors = (c.strip() for c in line.split("|"))
        rows[fu] = _row(muscles, factors)
    return rows


def _table_2() -> dict[str, tuple[dict[str, float], dict[str, float]]]:
    rows = {}
    for line in TABLE_2.strip().splitlines():
        fu, m1, f1, m2, f2 = (c.strip() for c in line.split("|"))
        rows[fu] = (_row(m1, f1), _row(m2, f2))
    return rows


def test_table_1_is_reproduced_row_by_row() -> None:
    expected = _table_1()
    assert len(expected) == 31
    assert {fu: dict(row) for fu, row in PAPER_PHONEMES.items()} == expected


def test_table_2_is_reproduced_row_by_row() -> None:
    expected = _table_2()
    got = {fu: (dict(a), dict(b)) for fu, (a, b) in PAPER_DIPHTHONGS.items()}
    assert got == expected


@pytest.mark.parametrize("fu", sorted(_table_1()))
def test_phoneme_key_position_matches_table(fu: str) -> None:
    pose = key_positions(fu).positions
    assert pose is not None and len(pose) == 1
    row = {**_table_1()[fu], **ARTICULATION.get(fu, {})}  # the table, plus the tongue and teeth
    for name in PARAMETERS:
        want = row.get(name, 90.0 if name == JAW else 0.0)
        assert pose[0][name] == pytest.approx(min(want, 1.0) if name != JAW else want)


def test_the_tongue_and_teeth_of_f_v_th_dh_and_nothing_else() -> None:
    """Section III A: "the tongue and teeth influence ... /f/ and /DH/"; the tables cannot say it."""
    for fu in FU_NAMES:
        for pose in key_positions(fu).positions or ():
            assert pose["TONGUE"] == (1.0 if fu in ("TH", "DH") else 0.0), fu
            assert pose["LIPTUCK"] == (1.0 if fu in ("f", "v") else 0.0), fu


@pytest.mark.parametrize("fu", sorted(_table_2()))
def test_diphthong_has_two_positions_matching_table(fu: str) -> None:
    positions = key_positions(fu).positions
    assert positions is not None and len(positions) == 2
    for pose, row in zip(positions, _table_2()[fu], strict=True):
        for name in PARAMETERS:
            assert pose[name] == pytest.approx(row.get(name, 90.0 if name == JAW else 0.0))


@pytest.mark.parametrize("fu", ["SH", "ZH"])
def test_factor_above_one_saturates_at_full_contraction(fu: str) -> None:
    assert PAPER_PHONEMES[fu]["ILI"] == 1.5  # the table stays as printed
    (pose,) = key_positions(fu).positions or ()
    assert pose["ILI"] == 1.0
    assert pose[JAW] == 93.0


def test_no_key_position_exceeds_normalised_range() -> None:
    for fu in FU_NAMES:
        for pose in key_positions(fu).positions or ():
            assert all(0.0 <= pose[m] <= 1.0 for m in MUSCLES)
            assert pose[JAW] >= 90.0


@pytest.mark.parametrize("fu", ["p", "b", "m", "rest"])
def test_closed_fus_are_relaxed_with_jaw_closed(fu: str) -> None:
    (pose,) = key_positions(fu).positions or ()
    assert pose[JAW] == 90.0
    assert all(pose[m] == 0.0 for m in MUSCLES)


@pytest.mark.parametrize("fu", ["h", "NG"])
def test_context_fus_have_no_position_of_their_own(fu: str) -> None:
    assert key_positions(fu).positions is None


def test_every_cmu_phone_maps_to_an_fu() -> None:
    cmu = (
        "AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH "
        "UH UW V W Y Z ZH SIL"
    ).split()
    for phone in cmu:
        assert ARPABET_TO_FU[phone] in FU_NAMES
    assert fu_from_arpabet("AW") == "AW"
    assert fu_from_arpabet("HH") == "h"
    assert fu_from_arpabet("ah1") == "AH"
    assert fu_from_arpabet("+NSN+") == "rest"
    assert fu_from_arpabet("SIL") == "rest"
    for diphthong in ("AW", "AY", "EY", "OW", "OY"):
        assert fu_from_arpabet(diphthong) in PAPER_DIPHTHONGS


def test_unknown_names_raise_clear_errors() -> None:
    with pytest.raises(UnknownFu, match="'XX'"):
        key_positions("XX")
    with pytest.raises(UnknownFu, match="QQ"):
        fu_from_arpabet("QQ")
