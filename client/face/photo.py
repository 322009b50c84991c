"""`--photo`: a frontal photograph as the face's texture.

The photo is warped onto the head part of the atlas by the similarity
(scale, rotation, shift) that takes the photo's two eye centres to the
model's. Without eye positions the photo is taken to be a centred portrait
with the eyes 42% of the way down and 30% of its width apart. The atlas
tiles for eyeballs, teeth, tongue, lids and clothes keep the painted ones.
"""

from __future__ import annotations

import os

import numpy as np
from PIL import Image

from lipsynch.common.errors import InvalidInput

from . import anatomy as A
from .texture import SIZE, face_texture


def load_photo(path: str | os.PathLike[str]) -> np.ndarray:
    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("RGB"))
    except (OSError, ValueError) as exc:
        raise InvalidInput(f"cannot read the photo {path}: {exc}") from exc


def default_eyes(width: int, height: int) -> tuple[float, float, float, float]:
    return (0.35 * width, 0.42 * height, 0.65 * width, 0.42 * height)


def photo_texture(photo: np.ndarray, eyes: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """The default atlas with its head region replaced by the warped photo."""
    h, w = photo.shape[:2]
    if h < 32 or w < 32:
        raise InvalidInput(f"the photo is too small ({w}x{h}); use at least 32x32 pixels")
    (x1, y1, x2, y2) = eyes or default_eyes(w, h)
    if abs(x2 - x1) + abs(y2 - y1) < 4:
        raise InvalidInput("the two eye positions must be apart")
    atlas = face_texture().copy()
    head_w = int(A.HEAD_U_SPAN * SIZE)
    # model (x, y) of every head texel
    xs = A.HEAD_X_RANGE[0] + (np.arange(head_w) + 0.5) / head_w * (A.HEAD_X_RANGE[1] - A.HEAD_X_RANGE[0])
    ys = A.HEAD_Y_RANGE[1] - (np.arange(SIZE) + 0.5) / SIZE * (A.HEAD_Y_RANGE[1] - A.HEAD_Y_RANGE[0])
    X, Y = np.meshgrid(xs, ys)
    # similarity taking the model's eyes (viewer's left = model -x) to the photo's
    m1 = np.array([-A.EYE_X, A.EYE_Y])
    m2 = np.array([A.EYE_X, A.EYE_Y])
    p1, p2 = np.array([x1, y1]), np.array([x2, y2])
    mv, pv = m2 - m1, p2 - p1
    # the photo's y grows downward; the model's upward
    mv_c = complex(mv[0], -mv[1])
    pv_c = complex(pv[0], pv[1])
    k = pv_c / mv_c
    z = (X - m1[0]) + 1j * (-(Y - m1[1]))
    target = k * z + complex(p1[0], p1[1])
    px, py = target.real, target.imag
    inside = (px >= 0) & (px <= w - 1) & (py >= 0) & (py <= h - 1)
    xi = np.clip(px, 0, w - 1)
    yi = np.clip(py, 0, h - 1)
    x0, y0 = np.floor(xi).astype(int), np.floor(yi).astype(int)
    x1i, y1i = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (xi - x0)[..., None], (yi - y0)[..., None]
    src = photo.astype(np.float32)
    sample = (src[y0, x0] * (1 - fx) * (1 - fy) + src[y0, x1i] * fx * (1 - fy)
              + src[y1i, x0] * (1 - fx) * fy + src[y1i, x1i] * fx * fy)
    head = atlas[:, :head_w].astype(np.float32)
    head[inside] = sample[inside]
    atlas[:, :head_w] = np.clip(head, 0, 255).astype(np.uint8)
    return atlas
