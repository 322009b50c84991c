"""The muscle model's parameter names, shared by both ends.

A *pose* is a mapping from parameter name to value: the jaw joint in degrees
(90 = closed, larger = more open) and one contraction factor per muscle
pair, 0 relaxed to 1 the most the surface allows. Muscles come in mirrored
pairs (left and right); a pose gives one factor per pair, and the key-frame
codec sends each side as its own muscle, as the paper counts them.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

JAW = "jaw"
JAW_CLOSED = 90.0
#: The widest opening the face model allows (degrees). Table values stay below 97.
JAW_MAX = 110.0

#: The paper's six pairs for lip-synch, in its order.
MOUTH_MUSCLES: tuple[str, ...] = ("ZMJ", "ILS", "ILI", "MENT", "RIS", "OO")

#: Pairs used by expressions beyond speech.
EXPRESSION_MUSCLES: tuple[str, ...] = (
    "FRONT_IN",  # inner frontalis: raises the inner brows (surprise, sadness)
    "FRONT_LAT",  # lateral frontalis: raises the outer brows (surprise)
    "CORR",  # corrugator supercilii: draws the brows together and down (frown, anger)
    "DAO",  # depressor anguli oris: pulls the lip corners down (sadness)
    "LLS",  # levator labii superioris: raises the upper lip (anger, disgust)
    "BLINK",  # orbicularis oculi, palpebral part: closes the eyelids
)

MUSCLES: tuple[str, ...] = MOUTH_MUSCLES + EXPRESSION_MUSCLES
#: The other articulators the paper names ("the tongue and teeth influence the way certain
#: phonemes are pronounced as in /f/ and /DH/"), 0 at rest to 1: they follow from the FU at the
#: receiver, like the muscles, and are not muscles of the key-frame codec's count.
ARTICULATORS: tuple[str, ...] = (
    "TONGUE",  # the tongue's tip forward between the teeth (TH, DH)
    "LIPTUCK",  # the lower lip drawn up under the upper incisors' edge (f, v)
)
#: Every pose parameter: the jaw first, then the muscle pairs, then the articulators.
PARAMETERS: tuple[str, ...] = (JAW,) + MUSCLES + ARTICULATORS
#: The parameters `lipsynch keyframes` prints and the lip measures compare.
MOUTH_PARAMETERS: tuple[str, ...] = (JAW,) + MOUTH_MUSCLES

MUSCLE_TITLES: Mapping[str, str] = MappingProxyType(
    {
        "ZMJ": "Zygomatic major",
        "ILS": "Incisivus labii superioris",
        "ILI": "Incisivus labii inferioris",
        "MENT": "Mentalis",
        "RIS": "Risorius",
        "OO": "Orbicularis oris",
        "FRONT_IN": "Frontalis, inner part",
        "FRONT_LAT": "Frontalis, lateral part",
        "CORR": "Corrugator supercilii",
        "DAO": "Depressor anguli oris",
        "LLS": "Levator labii superioris",
        "BLINK": "Orbicularis oculi, palpebral part",
        "TONGUE": "Tongue tip between the teeth",
        "LIPTUCK": "Lower lip under the upper incisors",
    }
)

CONTRACTION_MAX = 1.0

Pose = dict[str, float]


def rest_pose() -> Pose:
    """Mouth closed, every muscle relaxed."""
    pose: Pose = {name: 0.0 for name in MUSCLES + ARTICULATORS}
    pose[JAW] = JAW_CLOSED
    return pose


def neutral_value(name: str) -> float:
    """The relaxed value of a parameter: 90 degrees for the jaw, 0 for a muscle."""
    return JAW_CLOSED if name == JAW else 0.0


def full_pose(partial: Mapping[str, float]) -> Pose:
    """A complete pose: the given values, every other parameter relaxed."""
    unknown = set(partial) - set(PARAMETERS)
    if unknown:
        raise KeyError(f"unknown pose parameter(s): {', '.join(sorted(unknown))}")
    pose = rest_pose()
    pose.update({k: float(v) for k, v in partial.items()})
    return pose
