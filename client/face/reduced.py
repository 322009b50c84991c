"""`ReducedDraw`: the face drawn into a smaller buffer and stretched over the frame.

Why: on a CPU rasteriser much of a frame's cost is its pixels (a 640x480
frame drawn, stretched and read back on one llvmpipe thread: 13.5 ms at
full size, 10.6 at 0.64 of each side, 9.1 at 0.5, the stretch about 1.5 ms
of it; `scripts/bench_render.py --scales`). When
drawing cannot keep up with the frame rate, as two parties drawing on two
cores may not, a slightly softer face at every slot shows speech better
than a sharp one at two slots of three: lips move ten times a second. The
call's playout chooses the scale (`receiver.render_scale`).
"""

from __future__ import annotations

from collections.abc import Callable

import moderngl

from .scene import load_shader, uniform

#: The smallest share of each side a face is drawn at (a 640x480 frame: 320x240).
MIN_SCALE = 0.5


def reduced_size(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """The buffer a frame of `size` is drawn into at `scale` of each side (at least 16 pixels)."""
    return max(16, round(size[0] * scale)), max(16, round(size[1] * scale))


class OffscreenBuffer:
    """A colour and depth buffer drawn into offscreen, and the pass that copies it over part of a
    target: the reduced draw stretches it over the whole frame, the self-view's inset into a corner."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.program = ctx.program(
            vertex_shader=load_shader("background.vert.glsl"),
            fragment_shader=load_shader("stretch.frag.glsl"),
        )
        self.vao = ctx.vertex_array(self.program, [])
        #: the buffer's size now (None: none made yet)
        self.size: tuple[int, int] | None = None
        self._color: moderngl.Texture | None = None
        self._depth: moderngl.Renderbuffer | None = None
        self._fbo: moderngl.Framebuffer | None = None

    def framebuffer(self, size: tuple[int, int]) -> moderngl.Framebuffer:
        """The buffer, of `size`; made again when the size changes (what it held is then gone)."""
        if self._fbo is None or self.size != size:
            self._release_buffer()
            self._color = self.ctx.texture(size, 3)
            self._color.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self._color.repeat_x = self._color.repeat_y = False
            self._depth = self.ctx.depth_renderbuffer(size)
            self._fbo = self.ctx.framebuffer(color_attachments=[self._color], depth_attachment=self._depth)
            self.size = size
        return self._fbo

    def copy_to(self, target: moderngl.Framebuffer, viewport: tuple[int, int, int, int]) -> None:
        """Stretch what was last drawn into the buffer over `viewport` (GL's x, y, w, h) of `target`."""
        assert self._color is not None
        target.use()
        self.ctx.viewport = viewport
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self._color.use(0)
        uniform(self.program, "u_image").value = 0
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        self.ctx.enable(moderngl.DEPTH_TEST)

    def _release_buffer(self) -> None:
        for obj in (self._fbo, self._color, self._depth):
            if obj is not None:
                obj.release()
        self._fbo = self._color = self._depth = None
        self.size = None

    def release(self) -> None:
        self._release_buffer()
        self.vao.release()
        self.program.release()


class ReducedDraw:
    """The face drawn into an offscreen buffer `scale` times the frame's size, stretched over it."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.buffer = OffscreenBuffer(ctx)

    def framebuffer(self, size: tuple[int, int], scale: float) -> moderngl.Framebuffer:
        """The offscreen buffer for a frame of `size` drawn at `scale` of each side."""
        return self.buffer.framebuffer(reduced_size(size, max(MIN_SCALE, min(1.0, scale))))

    def draw(
        self,
        target: moderngl.Framebuffer,
        size: tuple[int, int],
        scale: float,
        draw: Callable[[moderngl.Framebuffer], None],
    ) -> None:
        """`draw(framebuffer)` into the buffer `scale` times `size`, then stretch it over `target`."""
        draw(self.framebuffer(size, scale))
        self.stretch(target, size)

    def stretch(self, target: moderngl.Framebuffer, size: tuple[int, int]) -> None:
        """Stretch what was last drawn into the offscreen buffer over `target` (of `size`)."""
        self.buffer.copy_to(target, (0, 0, size[0], size[1]))

    def release(self) -> None:
        self.buffer.release()
