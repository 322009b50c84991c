"""The fitted shape: which landmarks bend the generic head, and how the mesh and muscles follow.

A shape is the model (x, y) that each of the `WARP_POINTS` takes on a
person's face. The generic head's own positions of those points
(`generic_points`) were found by the landmark detector on a render of the
default head and are stored with the package (`generic_landmarks.json`,
remade by `scripts/make_generic_landmarks.py`), so both ends of a call
build the same warp from the same numbers without running a detector.

`warp_mesh` moves the skin by the warp (its non-affine part fading toward
the back of the head), carries the eyes, lids and mouth parts along rigidly
with the points they sit behind, and `warp_muscles` moves every muscle's
attachment and insertion with the skin, so a smile pulls the fitted lip
corners toward the fitted cheekbones, and sizes its pull as the warp sizes
the skin it pulls (`LandmarkWarp.local_scale` at the insertion): the same
contraction moves a fitted face as far, for its own features, as the
default head. Unsized, a smile moved the test photo's fitted lip corners
0.064 eye distances where the default head's move 0.085 (the warp enlarges
the skin around its corners 1.35 times, the pull stayed the default
head's), and the camera's tracker saw them move half as far.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from functools import lru_cache
from importlib import resources

import numpy as np

from . import anatomy as A
from . import landmarks as L
from .mesh import FaceMesh
from .muscles import LinearMuscle, Muscle, SheetMuscle
from .warp import LandmarkWarp

#: Detector points that drive the warp (the inner lip lines do not: see `PARTING_POINTS`).
DETECTOR_POINTS: tuple[int, ...] = tuple(
    dict.fromkeys(
        L.FACE_OVAL
        + L.BROWS
        + L.RIGHT_EYE
        + L.LEFT_EYE
        + L.NOSE
        + L.MOUTH_CORNERS
        + L.UPPER_LIP_OUTER
        + L.LOWER_LIP_OUTER
    )
)
#: The upper inner lip line between the corners: on the model it is the lips' parting line.
PARTING_POINTS: tuple[int, ...] = L.UPPER_LIP_INNER[1:-1]
WARP_POINT_COUNT = len(DETECTOR_POINTS) + len(PARTING_POINTS)


@lru_cache(maxsize=1)
def generic_landmarks() -> np.ndarray:
    """(468, 2) model (x, y) of the detector's points on the default head."""
    text = resources.files("lipsynch.client.face").joinpath("generic_landmarks.json").read_text("utf-8")
    points = np.asarray(json.loads(text)["points"], np.float64)
    if points.shape != (468, 2):
        raise ValueError("generic_landmarks.json must hold 468 (x, y) points")
    points.setflags(write=False)
    return points


def warp_points(landmarks: np.ndarray, parting: np.ndarray) -> np.ndarray:
    """The (WARP_POINT_COUNT, 2) warp points from 468 landmarks and the parting-line points."""
    return np.concatenate([landmarks[list(DETECTOR_POINTS)], parting]).astype(np.float64)


@lru_cache(maxsize=1)
def generic_points() -> np.ndarray:
    """The warp points of the default head; on it the parting line is the straight row y = MOUTH_Y."""
    g = generic_landmarks()
    parting = np.c_[g[list(PARTING_POINTS), 0], np.full(len(PARTING_POINTS), A.MOUTH_Y)]
    out = warp_points(g, parting)
    out.setflags(write=False)
    return out


def build_warp(targets: np.ndarray) -> LandmarkWarp:
    t = np.asarray(targets, np.float64)
    if t.shape != (WARP_POINT_COUNT, 2) or not np.isfinite(t).all():
        raise ValueError(f"a face shape is {WARP_POINT_COUNT} finite (x, y) points")
    return LandmarkWarp(generic_points(), t)


def _moved(warp: LandmarkWarp, xy: np.ndarray) -> np.ndarray:
    return warp(np.asarray(xy, np.float64).reshape(-1, 2))


#: The warp's radial functions at the skin of the last mesh warped: (its rest positions, the warp's
#: sources and reach, the kernel). Every fitted face bends the same default head from the same points.
_SKIN_KERNEL: list[tuple[np.ndarray, np.ndarray, float, np.ndarray]] = []


def skin_kernel(mesh: FaceMesh, warp: LandmarkWarp) -> np.ndarray:
    """`warp.kernel` at `mesh`'s skin vertices, computed once for a mesh and a warp's sources."""
    for rest, sources, sigma, kernel in _SKIN_KERNEL:
        if rest is mesh.positions and sigma == warp.sigma and np.array_equal(sources, warp.sources):
            return kernel
    kernel = warp.kernel(mesh.positions[mesh.mask("skin"), :2].astype(np.float64))
    kernel.setflags(write=False)
    _SKIN_KERNEL[:] = [(mesh.positions, warp.sources.copy(), warp.sigma, kernel)]
    return kernel


def keep_skin_kernel(mesh: FaceMesh, warp: LandmarkWarp, kernel: np.ndarray) -> None:
    """Take `kernel` as `skin_kernel(mesh, warp)` from now on (one computed earlier and kept)."""
    kernel.setflags(write=False)
    _SKIN_KERNEL[:] = [(mesh.positions, warp.sources.copy(), warp.sigma, kernel)]


def warp_mesh(mesh: FaceMesh, warp: LandmarkWarp, eye_centres: np.ndarray) -> tuple[FaceMesh, np.ndarray]:
    """A copy of `mesh` bent by `warp`, and the moved eye centres."""
    p = mesh.positions.astype(np.float64).copy()
    skin = mesh.mask("skin")
    xy = p[skin, :2]
    full = warp(xy, skin_kernel(mesh, warp)) if len(xy) <= 20000 else _moved(warp, xy)
    affine = np.c_[xy, np.ones(len(xy))] @ warp.affine
    behind = A.smoothstep(-0.35, 0.25, p[skin, 2])[:, None]  # the back of the head: affine only
    p[skin, :2] = affine + (full - affine) * behind
    eyes = eye_centres.astype(np.float64).copy()
    eyes[:, :2] = _moved(warp, eyes[:, :2])
    for part in ("eye", "upper_lid", "lower_lid"):
        idx = np.nonzero(mesh.mask(part))[0]
        side = (mesh.positions[idx, 0] > 0).astype(int)  # eye 0 at x < 0
        p[idx, :2] += eyes[side, :2] - eye_centres[side, :2].astype(np.float64)
    mouth = np.array([[0.0, A.MOUTH_Y]])
    corners = np.array([[-A.MOUTH_HALF_WIDTH, A.MOUTH_Y], [A.MOUTH_HALF_WIDTH, A.MOUTH_Y]])
    moved_mouth = _moved(warp, mouth)[0]
    moved_corners = _moved(warp, corners)
    widen = float(np.clip((moved_corners[1, 0] - moved_corners[0, 0]) / (2 * A.MOUTH_HALF_WIDTH), 0.8, 1.25))
    for part in ("upper_teeth", "lower_teeth", "tongue", "cavity"):
        idx = np.nonzero(mesh.mask(part))[0]
        p[idx, 0] = moved_mouth[0] + p[idx, 0] * widen
        p[idx, 1] += moved_mouth[1] - A.MOUTH_Y
    for side in (-1, 1):
        idx = np.nonzero(mesh.mask("ear") & (np.sign(mesh.positions[:, 0]) == side))[0]
        anchor = np.array([[side * 0.74, -0.06]])
        p[idx, :2] += _moved(warp, anchor)[0] - anchor[0]
    out = replace(mesh, positions=p.astype(np.float32), material=mesh.material.copy())
    return out, eyes.astype(np.float32)


def warp_point(warp: LandmarkWarp, point: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y = _moved(warp, np.array([point[:2]]))[0]
    return (float(x), float(y), float(point[2]))


def warp_muscles(muscles: list[Muscle], warp: LandmarkWarp) -> list[Muscle]:
    """The muscles with their attachment and insertion points moved by `warp`, each pulling as much
    farther as the warp enlarges the face around its insertion; the sphincter, as its own zone is
    enlarged (its centre is not where it pulls: the lips about it, squeezed or stretched unlike)."""
    out: list[Muscle] = []
    scale = warp.scale()
    for m in muscles:
        if isinstance(m, LinearMuscle):
            out.append(
                replace(
                    m,
                    attachment=warp_point(warp, m.attachment),
                    insertion=warp_point(warp, m.insertion),
                    strength=m.strength * warp.local_scale(m.insertion[:2]),
                )
            )
        elif isinstance(m, SheetMuscle):
            out.append(
                replace(
                    m,
                    origin=warp_point(warp, m.origin),
                    insertion=warp_point(warp, m.insertion),
                    half_width=m.half_width * scale,
                    strength=m.strength * warp.local_scale(m.insertion[:2]),
                )
            )
        else:
            corners = _moved(
                warp, np.array([[-A.MOUTH_HALF_WIDTH, A.MOUTH_Y], [A.MOUTH_HALF_WIDTH, A.MOUTH_Y]])
            )
            widen = float((corners[1, 0] - corners[0, 0]) / (2 * A.MOUTH_HALF_WIDTH))
            out.append(
                replace(
                    m,
                    centre=warp_point(warp, m.centre),
                    semi_axes=(m.semi_axes[0] * widen, m.semi_axes[1] * scale),
                    strength=m.strength * math.sqrt(abs(widen) * scale),
                )
            )
    return out
