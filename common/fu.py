"""The inventory of fundamental units (FUs): paper Tables 1 and 2.

Each FU has one mouth position (a phoneme) or two (a diphthong: a short
initial and a longer final position). `PAPER_PHONEMES` and
`PAPER_DIPHTHONGS` hold the tables exactly as printed ("ILI&S" is written
out as both ILI and ILS; the jaw in degrees, 90 = closed; a muscle that is
not named is relaxed).

Special FUs, as the paper's text gives them:

- ``p``, ``b``, ``m``: all six pairs relaxed, the mouth closed (jaw 90);
- ``h``: the position of the following FU (resolved by the timeline);
- ``NG``: the previous position held (resolved by the timeline);
- ``rest``: silence between speech: closed and relaxed.

The paper's text adds the tongue and teeth for /f/ and /DH/: `ARTICULATION`
gives TH and DH the tongue's tip between the teeth and f and v the lower lip
under the upper incisors (`lipsynch.common.muscles.ARTICULATORS`), on top
of the tables' values.

**Factors above 1.** Table 1 gives ILI = 1.5 for SH and ZH, while the text
normalises the largest contraction a muscle can take without displacing the
surface absurdly to 1. We keep the tables verbatim here (so they can be
checked against the paper) and *saturate* when a key position is built:
`key_positions()` clamps every contraction to [0, 1]. SH and ZH therefore
pull ILI fully, as CH does, and nothing downstream (timeline, codec, face)
ever sees a contraction above 1. Reading 1.5 as "the most there is" keeps
the paper's intent (SH/ZH are the strongest ILI pulls) without letting the
face deform past what it was built for.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from .errors import UnknownFu
from .muscles import CONTRACTION_MAX, JAW, JAW_CLOSED, JAW_MAX, Pose, full_pose

_Row = Mapping[str, float]


def _ro(d: dict[str, float]) -> _Row:
    return MappingProxyType(d)


#: Table 1, verbatim: "Defaults to create mouth positions for phonemes".
PAPER_PHONEMES: Mapping[str, _Row] = MappingProxyType(
    {
        "AA": _ro({JAW: 94.25}),
        "AE": _ro({"ZMJ": 0.85, JAW: 94.0}),
        "AH": _ro({JAW: 94.5}),
        "AO": _ro({"ILI": 0.75, JAW: 95.0}),
        "AX": _ro({JAW: 96.0}),
        "CH": _ro({"ILI": 1.0, "ILS": 1.0, JAW: 92.0}),
        "DH": _ro({JAW: 90.75}),
        "EH": _ro({"ZMJ": 0.65, JAW: 92.0}),
        "ER": _ro({JAW: 92.0}),
        "IH": _ro({JAW: 93.5}),
        "IY": _ro({"ZMJ": 0.9, JAW: 91.5}),
        "SH": _ro({"ILI": 1.5, JAW: 93.0}),
        "TH": _ro({JAW: 90.75}),
        "UH": _ro({"ILI": 1.0, "ILS": 1.0, JAW: 90.4}),
        "UW": _ro({"ILI": 1.0, "ILS": 1.0, JAW: 90.4}),
        "WH": _ro({"ILI": 1.0, "ILS": 1.0, JAW: 91.0}),
        "ZH": _ro({"ILI": 1.5, JAW: 93.0}),
        "d": _ro({JAW: 90.75}),
        "f": _ro({"ILI": 1.0, "ILS": 1.0}),
        "g": _ro({JAW: 91.5}),
        "j": _ro({"ILI": 1.0, "ILS": 1.0, JAW: 92.5}),
        "k": _ro({JAW: 91.5}),
        "l": _ro({"ILI": 1.0, JAW: 96.0}),
        "n": _ro({JAW: 91.5}),
        "r": _ro({"ILI": 0.5, "ILS": 0.5, JAW: 90.5}),
        "s": _ro({"ZMJ": 0.5, JAW: 90.75}),
        "t": _ro({JAW: 91.5}),
        "v": _ro({"ILI": 1.0, "MENT": 1.0, JAW: 90.75}),
        "w": _ro({"ILI": 1.0, JAW: 95.5}),
        "y": _ro({JAW: 91.5}),
        "z": _ro({JAW: 90.75}),
    }
)

#: Table 2, verbatim: (initial position, final position) per diphthong.
PAPER_DIPHTHONGS: Mapping[str, tuple[_Row, _Row]] = MappingProxyType(
    {
        "AW": (_ro({JAW: 94.0}), _ro({"ILI": 1.0, "ILS": 1.0, JAW: 91.0})),
        "AY": (_ro({JAW: 93.5}), _ro({JAW: 91.4})),
        "EY": (_ro({JAW: 91.25}), _ro({"ZMJ": 0.9, JAW: 91.25})),
        "OW": (_ro({"ILI": 0.5, JAW: 93.0}), _ro({"ILI": 1.0, JAW: 96.0})),
        "OY": (_ro({"ILI": 0.5, JAW: 94.0}), _ro({"ILI": 0.25, JAW: 90.75})),
    }
)

#: What the tables cannot say: "the tongue and teeth influence the way certain phonemes are
#: pronounced as in /f/ and /DH/" (Section III A). The dentals put the tongue's tip between the
#: teeth, the labiodentals the lower lip under the upper incisors; added to their key positions.
ARTICULATION: Mapping[str, _Row] = MappingProxyType(
    {
        "TH": _ro({"TONGUE": 1.0}),
        "DH": _ro({"TONGUE": 1.0}),
        "f": _ro({"LIPTUCK": 1.0}),
        "v": _ro({"LIPTUCK": 1.0}),
    }
)

CLOSED_FUS: tuple[str, ...] = ("p", "b", "m")
FOLLOWING_FU = "h"  # takes the position of the next FU
HELD_FU = "NG"  # holds the previous position
REST = "rest"

#: Every FU name, as in the paper's tables plus p b m h NG rest.
FU_NAMES: tuple[str, ...] = (
    tuple(PAPER_PHONEMES) + tuple(PAPER_DIPHTHONGS) + CLOSED_FUS + (FOLLOWING_FU, HELD_FU, REST)
)

#: CMU/ARPAbet phones (as PocketSphinx's en-us model emits them) to FUs.
#: CMU has no separate WH (it writes W) nor AX (it writes AH).
ARPABET_TO_FU: Mapping[str, str] = MappingProxyType(
    {
        "AA": "AA", "AE": "AE", "AH": "AH", "AO": "AO", "AW": "AW", "AY": "AY",
        "B": "b", "CH": "CH", "D": "d", "DH": "DH", "EH": "EH", "ER": "ER",
        "EY": "EY", "F": "f", "G": "g", "HH": "h", "IH": "IH", "IY": "IY",
        "JH": "j", "K": "k", "L": "l", "M": "m", "N": "n", "NG": "NG",
        "OW": "OW", "OY": "OY", "P": "p", "R": "r", "S": "s", "SH": "SH",
        "T": "t", "TH": "TH", "UH": "UH", "UW": "UW", "V": "v", "W": "w",
        "Y": "y", "Z": "z", "ZH": "ZH", "SIL": REST,
    }
)  # fmt: skip


def fu_from_arpabet(phone: str) -> str:
    """The FU for a CMU phone; silence and noise fillers (+NSN+, +SPN+, ...) are rest.

    Stress digits (``AH0``) are ignored.
    """
    base = phone.strip().upper().rstrip("012")
    if base in ARPABET_TO_FU:
        return ARPABET_TO_FU[base]
    if base.startswith("+") or base in ("", "NSN", "SPN", "BREATH", "COUGH", "NOISE", "<SIL>"):
        return REST
    raise UnknownFu(f"unknown ARPAbet phone {phone!r}")


def is_diphthong(fu: str) -> bool:
    return fu in PAPER_DIPHTHONGS


def check_fu(fu: str) -> str:
    """Return `fu` if it is an FU name, else raise `UnknownFu` naming the choices."""
    if fu not in FU_NAMES:
        raise UnknownFu(f"unknown FU {fu!r} (known: {' '.join(FU_NAMES)})")
    return fu


def _saturate(row: _Row) -> Pose:
    pose: Pose = {}
    for name, value in row.items():
        if name == JAW:
            pose[name] = min(max(float(value), JAW_CLOSED), JAW_MAX)
        else:
            pose[name] = min(max(float(value), 0.0), CONTRACTION_MAX)
    return full_pose(pose)


@dataclass(frozen=True)
class FuPositions:
    """The key positions of an FU: one for a phoneme, two for a diphthong.

    `None` for h and NG, whose position depends on their neighbours.
    """

    name: str
    positions: tuple[Pose, ...] | None

    @property
    def first(self) -> Pose | None:
        return None if self.positions is None else self.positions[0]

    @property
    def last(self) -> Pose | None:
        return None if self.positions is None else self.positions[-1]


def key_positions(fu: str) -> FuPositions:
    """The saturated key positions of `fu` (contractions clamped to [0, 1])."""
    check_fu(fu)
    if fu in PAPER_PHONEMES:
        return FuPositions(fu, (_saturate({**PAPER_PHONEMES[fu], **ARTICULATION.get(fu, {})}),))
    if fu in PAPER_DIPHTHONGS:
        first, final = PAPER_DIPHTHONGS[fu]
        return FuPositions(fu, (_saturate(first), _saturate(final)))
    if fu in CLOSED_FUS or fu == REST:
        return FuPositions(fu, (full_pose({}),))
    return FuPositions(fu, None)


def jaw_opening(pose: Mapping[str, float]) -> float:
    """Degrees the jaw is open beyond closed (0 = closed)."""
    value = pose.get(JAW, JAW_CLOSED)
    return max(0.0, value - JAW_CLOSED) if math.isfinite(value) else 0.0
