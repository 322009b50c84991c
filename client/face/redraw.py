"""Which rectangle of a frame a new pose changes, so that a renderer keeping its last frame draws only that.

On a CPU rasteriser (Mesa's llvmpipe) most of a frame's cost is shading its pixels, and while a person
talks with the head still only the mouth, the jaw and now and then the lids and brows move. The
rectangle holds every triangle that a changed vertex (its position or its normal) touches, before and
after the change; within it every triangle is drawn in the usual order, so its pixels are those of a
whole frame. The call page does the same (server/web/static/face/redraw.js).

`changed_rect` is pure: the caller passes the arrays and the projection; `KeptFrame` holds what a
renderer's kept frame shows and draws into it through the scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import moderngl

    from .camera import Camera
    from .scene import FaceScene

#: A rectangle (x, y from the bottom left, width, height) in frame pixels, as GL's scissor takes it.
Rect = tuple[int, int, int, int]
#: Nothing drawn changes: the frame kept is the frame.
UNCHANGED: Rect = (0, 0, 0, 0)
#: Past this share of the frame the whole frame is drawn: the rectangle would save little.
MOST_OF_FRAME = 0.6
#: Pixels around the rectangle: a triangle's edge pixels, rounding.
MARGIN = 2


def turned(points: np.ndarray, head: np.ndarray | None, pivot: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """`points` (N, 3) where the face's vertex shader places them: the head's turn about `pivot`,
    followed by each vertex as far as its weight says (`head_turn`)."""
    if head is None:
        return points
    moved = (points - pivot) @ head.T + pivot
    placed: np.ndarray = points + weights[:, None] * (moved - points)
    return placed


def changed_rect(
    before: tuple[np.ndarray, np.ndarray],
    after: tuple[np.ndarray, np.ndarray],
    triangles: np.ndarray,
    view_projection: np.ndarray,
    size: tuple[int, int],
    place: tuple[np.ndarray | None, np.ndarray, np.ndarray] = (None, np.zeros(3), np.zeros(0)),
) -> Rect | None:
    """The rectangle to draw again when the vertices go from `before` to `after` ((positions, normals),
    (V, 3) each), `UNCHANGED` when nothing drawn changes, or None when a whole frame is the better draw.
    `triangles` (T, 3) the vertex indices drawn; `view_projection` the camera's (4x4, row-major);
    `place` the head's turn, pivot and weights (`turned`)."""
    (p0, n0), (p1, n1) = before, after
    changed = np.flatnonzero((p0 != p1).ravel() | (n0 != n1).ravel()) // 3
    if changed.size == 0:
        return UNCHANGED
    moved = np.zeros(len(p0), bool)
    moved[changed] = True
    hit = moved[triangles]
    corner = np.zeros(len(p0), bool)  # every corner of a triangle with a changed corner
    corner[triangles[hit[:, 0] | hit[:, 1] | hit[:, 2]]] = True
    touched = np.flatnonzero(corner)
    if touched.size == 0:
        return UNCHANGED  # only vertices that no drawn triangle uses
    head, pivot, weights = place
    corners = []
    for points in (p0, p1):
        ahead = turned(points[touched], head, pivot, weights[touched] if head is not None else weights)
        clip = np.c_[ahead, np.ones(len(ahead))] @ view_projection.T
        if not np.all(clip[:, 3] > 1e-6):
            return None  # at or behind the eye
        corners.append(clip[:, :2] / clip[:, 3:4])
    ndc = np.concatenate(corners)
    width, height = size
    lo = (ndc.min(axis=0) + 1.0) * 0.5 * (width, height)
    hi = (ndc.max(axis=0) + 1.0) * 0.5 * (width, height)
    x0, y0 = max(0, int(np.floor(lo[0])) - MARGIN), max(0, int(np.floor(lo[1])) - MARGIN)
    x1, y1 = min(width, int(np.ceil(hi[0])) + MARGIN), min(height, int(np.ceil(hi[1])) + MARGIN)
    if x1 <= x0 or y1 <= y0:
        return UNCHANGED  # all of it outside the frame
    if (x1 - x0) * (y1 - y0) > MOST_OF_FRAME * width * height:
        return None
    return (x0, y0, x1 - x0, y1 - y0)


@dataclass(frozen=True)
class _Shown:
    """What a kept frame shows: the buffer that holds it, the scene and texture it was drawn with (by
    identity), the head's turn, the camera's view and projection, whether the hidden back was skipped,
    whether an inset was drawn over it."""

    target: object
    scene: object
    texture: object
    positions: np.ndarray
    normals: np.ndarray
    head: np.ndarray | None
    view_projection: np.ndarray
    skip_hidden_back: bool
    inset: bool

    def drawn_alike(self, other: _Shown) -> bool:
        """Whether a frame drawn as `other` differs from this one only where the mesh moved."""
        return (
            self.target is other.target
            and self.scene is other.scene
            and self.texture is other.texture
            and _same_turn(self.head, other.head)
            and np.array_equal(self.view_projection, other.view_projection)
            and self.skip_hidden_back == other.skip_hidden_back
            and self.inset == other.inset
        )


def _same_turn(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


class KeptFrame:
    """A frame a renderer keeps from one draw to the next: what it shows, and what of it the next
    mesh changes. Another buffer, face, texture, head turn or camera it sees for itself; `forget()`
    draws the next frame whole."""

    def __init__(self) -> None:
        self.shown: _Shown | None = None
        #: what the last `changes` found: a rectangle, `UNCHANGED`, or None (drawn whole)
        self.last: Rect | None = None

    def forget(self) -> None:
        self.shown = None

    def changes(
        self,
        positions: np.ndarray,
        normals: np.ndarray,
        scene: FaceScene,
        camera: Camera,
        target: moderngl.Framebuffer,
        inset: bool = False,
    ) -> Rect | None:
        """What drawing `positions` and `normals` with `scene` and `camera` changes in the frame kept
        in `target` (`changed_rect`), None to draw it whole; the frame is then taken as drawn so, with
        an inset over it or not."""
        head, size = scene.head, target.size
        now = _Shown(
            target,
            scene,
            scene.texture,
            positions.copy(),
            normals.copy(),
            None if head is None else head.copy(),
            camera.view_projection(size[0] / size[1]),
            scene.skip_hidden_back,
            inset,
        )
        before, self.shown, self.last = self.shown, now, None
        if before is None or not before.drawn_alike(now):
            return None
        self.last = changed_rect(
            (before.positions, before.normals),
            (positions, normals),
            scene.model.mesh.triangles,
            now.view_projection,
            size,
            (head, scene.head_pivot, scene.head_weights),
        )
        return self.last

    def draw(
        self,
        scene: FaceScene,
        camera: Camera,
        target: moderngl.Framebuffer,
        positions: np.ndarray,
        normals: np.ndarray,
        inset: bool = False,
    ) -> None:
        """Draw the mesh with `scene` into `target`, which keeps its last frame: only what it changes."""
        rect = self.changes(positions, normals, scene, camera, target, inset)
        if rect != UNCHANGED:
            scene.draw(target, positions, normals, camera, scissor=rect)
