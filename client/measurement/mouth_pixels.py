"""Pixel measures of the mouth on rendered frames of the default framing.

`mouth_opening_px` is the height, in pixels, of the gap between the lips
(dark mouth cavity, teeth or tongue) over the middle of the mouth: 0 for
closed lips. `mouth_width_px` is the distance between the lip corners
(the extent of lip-coloured pixels). Both look in a window around where
the default camera sees the mouth, scaled to the frame's size, so they work
on any frame rendered with the default `Camera` (PNG, MP4 frames).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from lipsynch.client.face import anatomy as A
from lipsynch.client.face.camera import Camera

#: Skin whose median max-min channel spread is below this is pale enough to pass for teeth.
PALE_SKIN_SPREAD = 60
#: The default lip depth; fixed by the model's geometry (checked by the tests).
LIP_Z = 0.97


@dataclass(frozen=True)
class MouthWindow:
    """Pixel rectangle around the mouth (x0:x1, y0:y1) and the mouth's centre and half-width."""

    x0: int
    x1: int
    y0: int
    y1: int
    centre_x: float
    centre_y: float
    half_width: float  # pixels from centre to a lip corner at rest


@lru_cache(maxsize=16)
def mouth_window(width: int, height: int) -> MouthWindow:
    cam = Camera()
    pts = np.array(
        [
            [0.0, A.MOUTH_Y, LIP_Z],
            [A.MOUTH_HALF_WIDTH, A.MOUTH_Y, LIP_Z - 0.13],
            [0.0, A.MOUTH_Y + A.UPPER_LIP_HEIGHT, LIP_Z],
            [0.0, A.MOUTH_Y - 0.42, LIP_Z],
        ]
    )
    (cx, cy), (corner_x, _), (_, top), (_, bottom) = cam.project(pts, width, height)
    half = corner_x - cx
    x0 = int(max(0, np.floor(cx - 1.6 * half)))
    x1 = int(min(width, np.ceil(cx + 1.6 * half)))
    y0 = int(max(0, np.floor(top - 0.25 * (cy - top))))
    y1 = int(min(height, np.ceil(bottom)))
    return MouthWindow(x0, x1, y0, y1, float(cx), float(cy), float(half))


def _as_rgb(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"expected an (H, W, 3) RGB image, got shape {img.shape}")
    return img[..., :3].astype(np.int32)


def interior_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the inside of the mouth: dark cavity and tongue, or unsaturated bright teeth.

    `rgb` is the window around the mouth, mostly skin. When that skin is
    pale (a photo's, nearly as unsaturated as teeth), teeth are told from it
    by their hue as well: as much green as red, where skin has more red.
    (Not on the painted head, whose skin is far from the teeth: there the
    hue rule would only lose teeth to H.264's colour shifts.)
    """
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    luma = (299 * r + 587 * g + 114 * b) // 1000
    spread = rgb.max(axis=-1) - rgb.min(axis=-1)
    dark = luma < 45
    teeth = (spread < 45) & (luma > 95)
    if spread.size and float(np.median(spread)) < PALE_SKIN_SPREAD:
        teeth &= r - g < 16
    mask: np.ndarray = dark | teeth
    return mask


def lip_mask(rgb: np.ndarray) -> np.ndarray:
    """Lip-coloured pixels: red well above green and blue, neither dark nor skin-pale."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    lips: np.ndarray = (r - g > 55) & (r - b > 45) & (r > 90) & (g < 0.62 * r)
    return lips


def mouth_opening_px(image: np.ndarray) -> float:
    """Height in pixels of the gap between the lips over the middle of the mouth (0 = closed).

    The median, over the columns within 40% of the half-width of the mouth's
    centre, of the number of mouth-interior pixels in the column.
    """
    rgb = _as_rgb(image)
    win = mouth_window(rgb.shape[1], rgb.shape[0])
    half = 0.4 * win.half_width
    c0 = int(round(win.centre_x - half))
    c1 = int(round(win.centre_x + half)) + 1
    roi = rgb[win.y0 : win.y1, c0:c1]
    counts = interior_mask(roi).sum(axis=0)
    return float(np.median(counts)) if counts.size else 0.0


def mouth_width_px(image: np.ndarray) -> float:
    """Distance in pixels between the leftmost and rightmost lip-coloured columns."""
    rgb = _as_rgb(image)
    win = mouth_window(rgb.shape[1], rgb.shape[0])
    roi = rgb[win.y0 : win.y1, win.x0 : win.x1]
    cols = np.nonzero(lip_mask(roi).sum(axis=0) >= 2)[0]
    if cols.size == 0:
        return 0.0
    return float(cols[-1] - cols[0] + 1)
