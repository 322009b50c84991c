"""`Inset`: a second face drawn small in a corner of the frame (the caller's own: the self-view).

It has its own model and texture (the caller's face, or the default head)
in the context of the frame it is drawn over, and is drawn last, into its
corner only: a light border, then the face with its background, as the
peer's is drawn (`FaceScene`), so the inset is a small copy of what the
peer's screen shows. Its place is `inset_rect`, which a test reads too.
"""

from __future__ import annotations

from collections.abc import Mapping

import moderngl
import numpy as np

from lipsynch.common.head_pose import without_head

from .camera import Camera
from .head_turn import head_matrix
from .model import FaceModel
from .reduced import OffscreenBuffer
from .scene import FaceScene

#: The inset's share of each side of the frame.
INSET_SHARE = 0.3
#: Its distance from the frame's right and bottom edges, as a share of the shorter side.
MARGIN_SHARE = 0.025
BORDER_PX = 2
BORDER_RGB = (0.92, 0.92, 0.92)


def inset_rect(width: int, height: int) -> tuple[int, int, int, int]:
    """(x, y, w, h) of the inset's face in image pixels (top-left origin): the lower right corner."""
    w, h = max(16, round(width * INSET_SHARE)), max(16, round(height * INSET_SHARE))
    margin = max(BORDER_PX, round(min(width, height) * MARGIN_SHARE))
    return width - w - margin, height - h - margin, w, h


class Inset:
    """The second face's GL objects in `ctx`; `draw` copies it, posed, into its corner.

    A new pose is drawn into a buffer of the inset's size, and that buffer is
    copied into the corner of every frame: the whole mesh costs its vertices at
    any size (measured, 5-10 ms of one core a frame for the inset drawn over
    each frame of the peer's face, with a new pose each frame 12-18 ms), so a
    held pose, or one given again, costs only the copy. The caller decides how
    often the pose changes (`render_process.INSET_RATE`).
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.model: FaceModel | None = None
        self.scene: FaceScene | None = None
        self.camera = Camera()
        self._key: tuple[tuple[str, float], ...] | None = None
        self.buffer = OffscreenBuffer(ctx)  # the last pose drawn, at the inset's size

    def set_face(self, model: FaceModel | None, texture: np.ndarray | None) -> None:
        """Draw this face from now on (None, None: the default head); the context must be current."""
        if self.scene is not None:
            self.scene.release()
        self.model = model or FaceModel()
        self.scene = FaceScene(self.ctx, self.model, texture)
        self._key = None

    def draw(
        self, framebuffer: moderngl.Framebuffer, size: tuple[int, int], pose: Mapping[str, float]
    ) -> None:
        """The face in `pose` into the inset's corner of `framebuffer` (of `size`), with its border."""
        if self.scene is None or self.model is None:
            self.set_face(None, None)
        assert self.scene is not None and self.model is not None
        x, y, w, h = inset_rect(*size)
        if self.buffer.size != (w, h):
            self._key = None  # a new buffer holds no pose yet
        small = self.buffer.framebuffer((w, h))
        key = tuple(sorted(pose.items()))
        if key != self._key:  # a new pose: drawn once into the inset's buffer
            self.scene.head = head_matrix(pose)
            positions = self.model.deform(without_head(pose))
            self.scene.draw(small, positions, self.model.normals(positions), self.camera)
            self._key = key
        gl_y = size[1] - y - h  # GL counts rows from the bottom
        b = BORDER_PX
        framebuffer.clear(*BORDER_RGB, depth=1.0, viewport=(x - b, gl_y - b, w + 2 * b, h + 2 * b))
        self.buffer.copy_to(framebuffer, (x, gl_y, w, h))

    def release(self) -> None:
        self.buffer.release()
        if self.scene is not None:
            self.scene.release()
            self.scene = None
