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
from .scene import FaceScene, load_shader, uniform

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
        self.program = ctx.program(
            vertex_shader=load_shader("background.vert.glsl"),
            fragment_shader=load_shader("stretch.frag.glsl"),
        )
        self.vao = ctx.vertex_array(self.program, [])
        self._size: tuple[int, int] | None = None
        self._color: moderngl.Texture | None = None
        self._depth: moderngl.Renderbuffer | None = None
        self._fbo: moderngl.Framebuffer | None = None

    def set_face(self, model: FaceModel | None, texture: np.ndarray | None) -> None:
        """Draw this face from now on (None, None: the default head); the context must be current."""
        if self.scene is not None:
            self.scene.release()
        self.model = model or FaceModel()
        self.scene = FaceScene(self.ctx, self.model, texture)
        self._key = None

    def _buffer(self, size: tuple[int, int]) -> moderngl.Framebuffer:
        if self._fbo is None or self._size != size:
            self._release_buffer()
            self._color = self.ctx.texture(size, 3)
            self._color.repeat_x = self._color.repeat_y = False
            self._depth = self.ctx.depth_renderbuffer(size)
            self._fbo = self.ctx.framebuffer(color_attachments=[self._color], depth_attachment=self._depth)
            self._size = size
            self._key = None
        return self._fbo

    def draw(
        self, framebuffer: moderngl.Framebuffer, size: tuple[int, int], pose: Mapping[str, float]
    ) -> None:
        """The face in `pose` into the inset's corner of `framebuffer` (of `size`), with its border."""
        if self.scene is None or self.model is None:
            self.set_face(None, None)
        assert self.scene is not None and self.model is not None
        x, y, w, h = inset_rect(*size)
        small = self._buffer((w, h))
        key = tuple(sorted(pose.items()))
        if key != self._key:  # a new pose: drawn once into the inset's buffer
            self.scene.head = head_matrix(pose)
            positions = self.model.deform(without_head(pose))
            self.scene.draw(small, positions, self.model.normals(positions), self.camera)
            self._key = key
        gl_y = size[1] - y - h  # GL counts rows from the bottom
        b = BORDER_PX
        framebuffer.clear(*BORDER_RGB, depth=1.0, viewport=(x - b, gl_y - b, w + 2 * b, h + 2 * b))
        framebuffer.use()
        self.ctx.viewport = (x, gl_y, w, h)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        assert self._color is not None
        self._color.use(0)
        uniform(self.program, "u_image").value = 0
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        self.ctx.enable(moderngl.DEPTH_TEST)

    def _release_buffer(self) -> None:
        for obj in (self._fbo, self._color, self._depth):
            if obj is not None:
                obj.release()
        self._fbo = self._color = self._depth = None

    def release(self) -> None:
        self._release_buffer()
        self.vao.release()
        self.program.release()
        if self.scene is not None:
            self.scene.release()
            self.scene = None
