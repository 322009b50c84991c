"""The head's rotation: its axes and signs, and its keys in a shown pose.

A head pose is yaw, pitch and roll in degrees, about the neck, in the
model's frame (x to the viewer's right, y up, z toward the camera):

- yaw turns about y; positive turns the face to the viewer's right (the
  caller's own left), so the nose moves right on screen;
- pitch turns about x; positive lifts the chin (the nose moves up);
- roll turns about z; positive tilts the head counter-clockwise as the
  viewer sees it (the top of the head toward the viewer's left).

Roll is applied first, then pitch, then yaw (`head_rotation`). A shown pose
(the muscle parameters the receiver hands the renderer) carries the head
under `HEAD_KEYS` once the peer has sent a head pose; a pose without them
is a head facing the camera.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Final

HEAD_YAW: Final = "head_yaw"
HEAD_PITCH: Final = "head_pitch"
HEAD_ROLL: Final = "head_roll"
HEAD_KEYS: Final = (HEAD_YAW, HEAD_PITCH, HEAD_ROLL)

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def head_angles(pose: Mapping[str, float]) -> tuple[float, float, float]:
    """(yaw, pitch, roll) of a shown pose, zeros where it has none."""
    return (float(pose.get(HEAD_YAW, 0.0)), float(pose.get(HEAD_PITCH, 0.0)), float(pose.get(HEAD_ROLL, 0.0)))


def without_head(pose: Mapping[str, float]) -> dict[str, float]:
    """The muscle parameters of a shown pose (what the face model deforms)."""
    return {k: v for k, v in pose.items() if k not in HEAD_KEYS}


def head_rotation(yaw: float, pitch: float, roll: float) -> Matrix3:
    """The 3x3 rotation (rows) that turns head-frame vectors: R = Ry(yaw) Rx(-pitch) Rz(roll)."""
    cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    cp, sp = math.cos(math.radians(-pitch)), math.sin(math.radians(-pitch))
    cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
    # Rx(-pitch) Rz(roll)
    a = ((cr, -sr, 0.0), (cp * sr, cp * cr, -sp), (sp * sr, sp * cr, cp))
    # Ry(yaw) a
    return (
        (cy * a[0][0] + sy * a[2][0], cy * a[0][1] + sy * a[2][1], cy * a[0][2] + sy * a[2][2]),
        a[1],
        (-sy * a[0][0] + cy * a[2][0], -sy * a[0][1] + cy * a[2][1], -sy * a[0][2] + cy * a[2][2]),
    )


# -- the track: what a receiver shows between and after samples (and what a sender predicts) --------

#: Past the newest sample the head goes on at the last two samples' rate for at most this long...
EXTRAPOLATE_MAX: Final = 0.5
#: ...holds there until this long after the sample, then eases back to facing the camera over `EASE`.
HOLD: Final = 5.0
EASE: Final = 1.0

Sample = tuple[float, float, float, float]  # (media time, yaw, pitch, roll)
Angles = tuple[float, float, float]


def _smooth(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _after(prev: Sample | None, last: Sample, t: float) -> Angles:
    """The head after its newest sample: extrapolated, held, then eased to neutral."""
    rate: Angles = (0.0, 0.0, 0.0)
    if prev is not None and 0.0 < last[0] - prev[0] <= HOLD:
        dt = last[0] - prev[0]
        rate = ((last[1] - prev[1]) / dt, (last[2] - prev[2]) / dt, (last[3] - prev[3]) / dt)
    ahead = min(t - last[0], EXTRAPOLATE_MAX)
    fade = 1.0 - _smooth((t - last[0] - HOLD) / EASE)
    return (
        (last[1] + rate[0] * ahead) * fade,
        (last[2] + rate[1] * ahead) * fade,
        (last[3] + rate[2] * ahead) * fade,
    )


def head_at(samples: list[Sample], t: float) -> Angles:
    """The head at media time `t` from time-ordered `samples` (the same rule at both ends).

    After the newest sample: `_after`. Between two samples less than `HOLD`
    apart: the earlier one's `_after` (what the sender's filter predicted,
    and found close enough until the later sample), plus the later sample's
    correction of it, growing linearly to all of it at the later sample;
    without a rate (the first two samples) that is a straight line. Across a
    longer gap: the earlier sample's `_after`, easing into the later sample
    over the `EASE` before it (a head that was let go returns smoothly).
    Before the first: the first, eased in the same way.
    """
    if not samples:
        return (0.0, 0.0, 0.0)
    lo, hi = 0, len(samples)
    while lo < hi:  # the first sample after t
        mid = (lo + hi) // 2
        if samples[mid][0] <= t:
            lo = mid + 1
        else:
            hi = mid
    if lo == len(samples):
        return _after(samples[-2] if len(samples) > 1 else None, samples[-1], t)
    nxt = samples[lo]
    if lo == 0:
        before: Angles = (0.0, 0.0, 0.0)
    else:
        cur = samples[lo - 1]
        prev = samples[lo - 2] if lo > 1 else None
        if nxt[0] - cur[0] <= HOLD:
            w = (t - cur[0]) / (nxt[0] - cur[0])
            guess, miss = _after(prev, cur, t), _after(prev, cur, nxt[0])
            return (
                guess[0] + (nxt[1] - miss[0]) * w,
                guess[1] + (nxt[2] - miss[1]) * w,
                guess[2] + (nxt[3] - miss[2]) * w,
            )
        before = _after(prev, cur, t)
    w = _smooth((t - (nxt[0] - EASE)) / EASE)
    return (
        before[0] + (nxt[1] - before[0]) * w,
        before[1] + (nxt[2] - before[1]) * w,
        before[2] + (nxt[3] - before[2]) * w,
    )
