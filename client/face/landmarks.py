"""Facial landmarks of a photo: MediaPipe's face mesh (468 points), its models shipped in its wheel.

Two detectors come in the same package, and both are used: the plain face
mesh fits the model to a photo (`detect`), and the attention face mesh, a
separately trained network with its own refinement of the eyes and lips,
checks the result on renders (`detect(..., checker=True)`), so that a fit is
never judged by the detector that made it.

`detect` refuses what the fit cannot use, each with one line: no face, more
than one, a face too small, cut off by the photo's edge, or turned too far
from the camera.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from functools import lru_cache
from typing import Any

import numpy as np

from lipsynch.common.errors import InvalidInput

#: Indices into the 468-point mesh (subject's right = viewer's left first).
RIGHT_EYE = (33, 160, 158, 133, 153, 144)
LEFT_EYE = (362, 385, 387, 263, 373, 380)
RIGHT_EYE_CORNERS = (33, 133)  # outer, inner
LEFT_EYE_CORNERS = (263, 362)
BROWS = (70, 63, 105, 66, 107, 46, 53, 52, 65, 55, 300, 293, 334, 296, 336, 276, 283, 282, 295, 285)
NOSE = (168, 6, 197, 195, 5, 4, 1, 2, 98, 327, 129, 358, 64, 294, 48, 278)
NOSE_TIP = 1
NOSE_WINGS = (129, 358)
MOUTH_CORNERS = (61, 291)
UPPER_LIP_OUTER = (185, 40, 39, 37, 0, 267, 269, 270, 409)
LOWER_LIP_OUTER = (146, 91, 181, 84, 17, 314, 405, 321, 375)
UPPER_LIP_INNER = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308)
LOWER_LIP_INNER = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308)
CHIN = 152
FACE_OVAL = (
    10,
    338,
    297,
    332,
    284,
    251,
    389,
    356,
    454,
    323,
    361,
    288,
    397,
    365,
    379,
    378,
    400,
    377,
    152,
    148,
    176,
    149,
    150,
    136,
    172,
    58,
    132,
    93,
    234,
    127,
    162,
    21,
    54,
    103,
    67,
    109,
)

#: The smallest face the fit accepts: eye corners this many pixels apart.
MIN_EYE_DISTANCE_PX = 24.0
#: How far the nose tip may sit off the eyes' midline, as a share of the eye distance.
MAX_TURN = 0.22


def eye_centres(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two eyes' centres (mean of each eye's corners), viewer's left first."""
    right = points[list(RIGHT_EYE_CORNERS)].mean(axis=0)
    left = points[list(LEFT_EYE_CORNERS)].mean(axis=0)
    return right, left


@lru_cache(maxsize=2)
def _mesh(checker: bool) -> Any:
    with quiet_stderr():
        import mediapipe as mp

        return mp.solutions.face_mesh.FaceMesh(
            static_image_mode=True, max_num_faces=3, refine_landmarks=checker, min_detection_confidence=0.5
        )


@contextlib.contextmanager
def quiet_stderr() -> Iterator[None]:
    """MediaPipe's C++ side logs its start-up to fd 2; keep a command's output to its own lines."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def available() -> bool:
    """Whether the detector's package (the `photo` extra) is installed."""
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        return False
    return True


def detect(rgb: np.ndarray, checker: bool = False, what: str = "the photo") -> np.ndarray:
    """(468, 2) pixel coordinates (x right, y down) of the one frontal face in `rgb`."""
    if not available():
        raise InvalidInput("fitting a photo needs the landmark detector: pip install 'lipsynch[photo]'")
    img = np.ascontiguousarray(np.asarray(rgb)[..., :3], dtype=np.uint8)
    h, w = img.shape[:2]
    with quiet_stderr():
        result = _mesh(checker).process(img)
    faces = result.multi_face_landmarks or []
    if not faces:
        raise InvalidInput(f"no face found in {what}: use a frontal photo of one face, well lit")
    if len(faces) > 1:
        raise InvalidInput(f"{len(faces)} faces found in {what}: use a photo of one face")
    pts = np.array([[p.x * w, p.y * h] for p in faces[0].landmark[:468]], np.float64)
    check_frontal(pts, w, h, what)
    return pts


def check_frontal(pts: np.ndarray, width: int, height: int, what: str = "the photo") -> None:
    """Refuse a face that is too small, cut off by the edge, or turned or tilted away."""
    right, left = eye_centres(pts)
    eye_distance = float(np.linalg.norm(left - right))
    if eye_distance < MIN_EYE_DISTANCE_PX:
        raise InvalidInput(
            f"the face in {what} is too small (eyes {eye_distance:.0f} px apart, "
            f"at least {MIN_EYE_DISTANCE_PX:.0f} needed): use a closer photo"
        )
    oval = pts[list(FACE_OVAL)]
    margin = -0.02 * eye_distance
    if (
        oval[:, 0].min() < margin
        or oval[:, 1].min() < margin
        or oval[:, 0].max() > width - margin
        or oval[:, 1].max() > height - margin
    ):
        raise InvalidInput(
            f"the face in {what} is cut off by the edge of the picture: use a photo that shows the whole face"
        )
    axis = (left - right) / eye_distance
    tip = pts[NOSE_TIP] - (right + left) / 2
    turn = float(tip @ axis) / eye_distance
    # the cheeks' widths either side of the nose: a turned face shows one much wider
    wide = float((pts[454] - pts[NOSE_TIP]) @ axis)
    narrow = float((pts[NOSE_TIP] - pts[234]) @ axis)
    lopsided = min(wide, narrow) / max(wide, narrow, 1e-9)
    if abs(turn) > MAX_TURN or lopsided < 0.55:
        raise InvalidInput(
            f"the face in {what} is turned away from the camera (a profile or "
            "partly hidden face): use a frontal photo"
        )
    tilt = abs(float(np.degrees(np.arctan2(axis[1], axis[0]))))
    if tilt > 30.0:
        raise InvalidInput(f"the face in {what} is tilted by {tilt:.0f} degrees: use an upright photo")
