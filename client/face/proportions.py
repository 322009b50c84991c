"""Does a fitted face keep the photo's proportions? Landmarks measured on the photo and on a render.

The landmarks come from the checking detector (`landmarks.detect(...,
checker=True)`), not the one the fit used. Each proportion is a distance
over the distance between the eyes' centres, so the photo's size and the
render's framing drop out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import landmarks as L

PROPORTIONS = ("mouth width", "eyes to mouth", "eyes to nose tip", "nose width", "eyes to chin")


def proportions(points: np.ndarray) -> dict[str, float]:
    right, left = L.eye_centres(points)
    eyes = (right + left) / 2
    unit = float(np.linalg.norm(left - right))
    mouth = points[list(L.MOUTH_CORNERS)]

    def dist(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.linalg.norm(a - b)) / unit

    return {
        "mouth width": dist(mouth[0], mouth[1]),
        "eyes to mouth": dist(eyes, mouth.mean(axis=0)),
        "eyes to nose tip": dist(eyes, points[L.NOSE_TIP]),
        "nose width": dist(points[L.NOSE_WINGS[0]], points[L.NOSE_WINGS[1]]),
        "eyes to chin": dist(eyes, points[L.CHIN]),
    }


@dataclass(frozen=True)
class ProportionCheck:
    photo: dict[str, float]
    render: dict[str, float]
    default_head: dict[str, float]
    eye_distance_px: float  # on the fitted render
    default_eye_distance_px: float  # on the default head's render, same framing

    def errors(self) -> dict[str, float]:
        """Relative difference, render against photo, per proportion."""
        return {k: self.render[k] / self.photo[k] - 1.0 for k in PROPORTIONS}

    def as_dict(self) -> dict[str, object]:
        return {
            "photo": self.photo,
            "render": self.render,
            "default_head": self.default_head,
            "error": self.errors(),
            "eye_distance_px": self.eye_distance_px,
            "default_eye_distance_px": self.default_eye_distance_px,
        }


def eye_distance(points: np.ndarray) -> float:
    right, left = L.eye_centres(points)
    return float(np.linalg.norm(left - right))


def check_fit(photo: np.ndarray, fitted_render: np.ndarray, default_render: np.ndarray) -> ProportionCheck:
    """Measure the photo, the fitted face's render and the default head's render with the checker."""
    on_photo = L.detect(photo, checker=True, what="the photo")
    on_render = L.detect(fitted_render, checker=True, what="the fitted render")
    on_default = L.detect(default_render, checker=True, what="the default head's render")
    return ProportionCheck(
        proportions(on_photo),
        proportions(on_render),
        proportions(on_default),
        eye_distance(on_render),
        eye_distance(on_default),
    )
