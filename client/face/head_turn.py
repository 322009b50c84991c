"""How the head turns on its neck: which vertices follow it, about which point, by which matrix.

The whole face (skin, eyes, teeth, ears...) turns rigidly; the torso stays;
the neck bends between them, each vertex following the head by a weight
that rises from 0 where the neck meets the shoulders to 1 under the chin.
The pivot is on the neck's axis, between the ears and the top of the spine,
found from the model's own jaw joint so a fitted head turns about its own
neck. The vertex shader blends `position` and `R (position - pivot) + pivot`
by the weight (and the normals alike): one matrix a frame, no per-vertex
work on the CPU, and the browser draws it with the same shader.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lipsynch.common.head_pose import head_angles, head_rotation

from .mesh import PART_ID, FaceMesh

#: The pivot from the jaw joint: down the neck and back toward the spine (model units).
NECK_FROM_JAW = np.array((0.0, -0.38, -0.10), np.float32)
#: Heights (model y) over which the neck goes from the torso's (0) to the head's (1) motion.
NECK_BAND = (-1.50, -1.00)


def head_weights(mesh: FaceMesh, rest: np.ndarray) -> np.ndarray:
    """(V,) float32: how much each vertex follows the head."""
    weights = np.ones(mesh.vertex_count, np.float32)
    weights[mesh.part == PART_ID["torso"]] = 0.0
    neck = mesh.part == PART_ID["neck"]
    lo, hi = NECK_BAND
    x = np.clip((rest[neck, 1] - lo) / (hi - lo), 0.0, 1.0)
    weights[neck] = (x * x * (3.0 - 2.0 * x)).astype(np.float32)
    return weights


def head_pivot(jaw_pivot: np.ndarray) -> np.ndarray:
    """The point the head turns about, for a model whose jaw turns about `jaw_pivot`."""
    pivot = np.asarray(jaw_pivot, np.float32) + NECK_FROM_JAW
    pivot[0] = 0.0  # on the midline
    return pivot


def head_matrix(pose: Mapping[str, float]) -> np.ndarray | None:
    """The 3x3 rotation of a shown pose's head, or None for a head facing the camera."""
    yaw, pitch, roll = head_angles(pose)
    if yaw == 0.0 and pitch == 0.0 and roll == 0.0:
        return None
    return np.array(head_rotation(yaw, pitch, roll), np.float64)
