"""Head yaw, pitch and roll from face landmarks: a rigid fit to a canonical face (numpy only).

The canonical face is the default head's own landmarks, tracked on its
frontal render (`camera_basis.json`, written by `scripts/make_camera_basis.py`),
so a frontal caller reads (0, 0, 0). The fit is Umeyama's similarity
transform (rotation, scale, translation) of the canonical points onto the
frame's, on points that expressions hardly move: eye corners, the nose's
ridge and the sides of the face. The angles, in degrees, follow
`common.head_pose` (what the receiver turns the head by): yaw positive turns
the face to the viewer's right, pitch positive lifts the chin, roll positive
tilts the head counter-clockwise on screen; R = Ry(yaw) Rx(-pitch) Rz(roll)
in the model's frame (x right, y up, z toward the camera).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Points of the 468-point mesh that expressions and speech hardly move.
RIGID_POINTS: tuple[int, ...] = (33, 133, 362, 263, 168, 6, 197, 195, 5, 4, 1, 234, 454, 127, 356, 10)


@dataclass(frozen=True)
class HeadPose:
    yaw: float
    pitch: float
    roll: float


def similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale s, rotation R and translation t with target ~ s R source + t (Umeyama 1991)."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    a, b = source - mu_s, target - mu_t
    cov = b.T @ a / len(source)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(source.shape[1])
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[-1, -1] = -1.0
    rot = u @ sign @ vt
    var = float((a**2).sum() / len(source))
    scale = float(np.trace(np.diag(d) @ sign) / var) if var > 0 else 1.0
    return scale, rot, mu_t - scale * rot @ mu_s


#: Image axes (x right, y down, z away from the camera) to the model's (y up, z toward it).
_TO_MODEL = np.array([1.0, -1.0, -1.0])


def rotation_angles(rot: np.ndarray) -> HeadPose:
    """Yaw, pitch, roll (degrees) of a rotation in the model's frame, R = Ry(yaw) Rx(-pitch) Rz(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, float(rot[1, 2]))))
    yaw = math.atan2(float(rot[0, 2]), float(rot[2, 2]))
    roll = math.atan2(float(rot[1, 0]), float(rot[1, 1]))
    return HeadPose(math.degrees(yaw), math.degrees(pitch), math.degrees(roll))


def head_pose(points: np.ndarray, canonical: np.ndarray) -> HeadPose:
    """The pose of the face whose (468, 3) image-axes landmarks are `points`, against `canonical`'s."""
    idx = list(RIGID_POINTS)
    _, rot, _ = similarity(canonical[idx] * _TO_MODEL, points[idx] * _TO_MODEL)
    return rotation_angles(rot)
