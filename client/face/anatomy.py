"""Landmarks of the face model, in model units (1 unit = 10 cm).

The head is centred on the origin, y up, z toward the viewer, x toward the
viewer's right (the face's left). Geometry, texture, muscles and the pixel
measures all read their landmarks here, so the lips painted in the texture
are where the lips are in the mesh.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: Height of the lip parting line, and half the mouth's width (lip corners).
MOUTH_Y = -0.50
MOUTH_HALF_WIDTH = 0.235
#: Lip heights above and below the parting line at the middle of the mouth.
UPPER_LIP_HEIGHT = 0.085
LOWER_LIP_HEIGHT = 0.10

EYE_X = 0.315
EYE_Y = 0.10
EYE_RADIUS = 0.122
IRIS_RADIUS = 0.058
#: How far the eyeball's front stands out of the skin of the socket.
EYE_PROTRUSION = 0.07

BROW_Y = 0.255

#: The temporomandibular joint: the jaw turns about the x axis through this point.
JAW_PIVOT = np.array([0.0, -0.12, -0.05], np.float32)
#: Model degrees of jaw rotation per degree of the paper's tables. The paper's
#: jaw values span 90-96 degrees; at our scale (10 cm from joint to lips) 6
#: degrees would part the lips by only 1 cm, so the model doubles them, up to
#: 12 paper degrees past closed; beyond that (expressions, not speech) each
#: further degree turns the model's jaw by half a degree.
JAW_GAIN = 2.0
JAW_LINEAR_UP_TO = 12.0


def model_jaw_degrees(paper_jaw: float) -> float:
    """The model's jaw rotation (degrees past closed) for a paper jaw angle (90 = closed)."""
    d = max(0.0, paper_jaw - 90.0)
    return JAW_GAIN * min(d, JAW_LINEAR_UP_TO) + 0.5 * max(d - JAW_LINEAR_UP_TO, 0.0)


#: The head texture is a frontal planar projection of (x, y) onto the left 3/4
#: of the atlas; the right column holds tiles for the other materials.
HEAD_U_SPAN = 0.75
HEAD_X_RANGE = (-0.85, 0.85)
HEAD_Y_RANGE = (-1.25, 1.30)

#: Atlas tiles (u0, v0, u1, v1) in the right column (v = 0 at the image's top row).
TILES = {
    "eye": (0.75, 0.0, 1.0, 0.2),
    "teeth": (0.75, 0.2, 1.0, 0.4),
    "tongue": (0.75, 0.4, 1.0, 0.6),
    "lid": (0.75, 0.6, 1.0, 0.8),
    "cloth": (0.75, 0.8, 0.875, 1.0),
    "neck": (0.875, 0.8, 1.0, 1.0),
}


def head_uv(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Atlas coordinates of the skin at model (x, y): frontal planar projection."""
    u = (x - HEAD_X_RANGE[0]) / (HEAD_X_RANGE[1] - HEAD_X_RANGE[0]) * HEAD_U_SPAN
    v = (HEAD_Y_RANGE[1] - y) / (HEAD_Y_RANGE[1] - HEAD_Y_RANGE[0])
    return np.stack([np.clip(u, 0.0, HEAD_U_SPAN - 1e-3), np.clip(v, 0.0, 1.0)], axis=-1).astype(np.float32)


def tile_uv(tile: str, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Atlas coordinates of local (s, t) in [0, 1]^2 of a tile."""
    u0, v0, u1, v1 = TILES[tile]
    margin = 0.02
    s = margin + np.clip(s, 0.0, 1.0) * (1 - 2 * margin)
    t = margin + np.clip(t, 0.0, 1.0) * (1 - 2 * margin)
    return np.stack([u0 + s * (u1 - u0), v0 + t * (v1 - v0)], axis=-1).astype(np.float32)


def upper_lip_outline(x: np.ndarray) -> np.ndarray:
    """Height above the parting line of the upper lip's outline (with a Cupid's bow)."""
    r = np.clip(np.abs(x) / MOUTH_HALF_WIDTH, 0.0, 1.0)
    bow = 0.018 * np.exp(-((np.abs(x) - 0.055) ** 2) / 0.0009) - 0.012 * np.exp(-(x**2) / 0.0006)
    height: npt.NDArray[np.float32] = (UPPER_LIP_HEIGHT * (1 - r**2.2) ** 0.6 + bow * (1 - r)).astype(
        np.float32
    )
    return height


def lower_lip_outline(x: np.ndarray) -> np.ndarray:
    """Depth below the parting line of the lower lip's outline."""
    r = np.clip(np.abs(x) / MOUTH_HALF_WIDTH, 0.0, 1.0)
    depth: npt.NDArray[np.float32] = (LOWER_LIP_HEIGHT * (1 - r**2.0) ** 0.7).astype(np.float32)
    return depth


def smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    step: np.ndarray = t * t * (3 - 2 * t)
    return step


def hairline(x: np.ndarray) -> np.ndarray:
    """Height of the front hairline over model x (it recedes at the temples)."""
    ax = np.abs(x)
    height: npt.NDArray[np.float32] = (
        0.80 + 0.04 * np.cos(x * 3.0) - 1.1 * np.clip(ax - 0.45, 0.0, None) ** 1.2
    ).astype(np.float32)
    return height


def hair_amount(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """How much hair covers the front/sides at model (x, y): 0 skin, 1 hair (soft edges)."""
    ax = np.abs(x)
    top = smoothstep(-0.018, 0.018, y - hairline(x))
    front_edge = 0.67 - 0.25 * np.clip(y, 0.0, 0.5)  # sideburns narrow toward the ears
    sides = smoothstep(front_edge - 0.02, front_edge + 0.02, ax) * smoothstep(-0.12, -0.02, y)
    amount: npt.NDArray[np.float32] = np.clip(np.maximum(top, sides), 0.0, 1.0).astype(np.float32)
    return amount
