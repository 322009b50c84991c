"""`FaceScene`: the drawing code shared by every backend (headless EGL, GLFW window).

It owns the GL objects for one face (programs from the package's .glsl
files, vertex buffers, the texture) in a given moderngl context, and draws
posed vertex positions into whatever framebuffer is bound.
"""

from __future__ import annotations

import math
from importlib import resources
from typing import cast

import moderngl
import numpy as np

from .camera import Camera
from .head_turn import head_pivot, head_weights
from .mesh import BACK_SKIP_DEGREES
from .model import FaceModel
from .texture import face_texture

#: The key light's direction (from above the camera); the fills are in the fragment shader.
KEY_LIGHT_DIR = (0.0, 0.55, 1.0)


def load_shader(name: str) -> str:
    folder = resources.files("lipsynch.client.face").joinpath("shaders")
    return folder.joinpath(name).read_text(encoding="utf-8")


def uniform(program: moderngl.Program, name: str) -> moderngl.Uniform:
    """The uniform `name` of `program`."""
    # a program's members are typed as any kind (uniform, block, attribute, varying); the shaders
    # here declare every name looked up this way as a plain uniform
    return cast(moderngl.Uniform, program[name])


class FaceScene:
    """GL state for drawing one face in `ctx`; `draw` renders a posed mesh."""

    def __init__(self, ctx: moderngl.Context, model: FaceModel, texture: np.ndarray | None = None) -> None:
        self.ctx = ctx
        self.model = model
        mesh = model.mesh
        self.program = ctx.program(
            vertex_shader=load_shader("face.vert.glsl"), fragment_shader=load_shader("face.frag.glsl")
        )
        self.background = ctx.program(
            vertex_shader=load_shader("background.vert.glsl"),
            fragment_shader=load_shader("background.frag.glsl"),
        )
        n = mesh.vertex_count
        self.positions = ctx.buffer(reserve=n * 12, dynamic=True)
        self.normals = ctx.buffer(reserve=n * 12, dynamic=True)
        static = np.hstack([mesh.uvs, mesh.material]).astype("f4")
        self.static = ctx.buffer(static.tobytes())
        self.indices = ctx.buffer(mesh.triangles.astype("i4").tobytes())
        #: (V,) how far each vertex follows the head's turn, as the vertex shader has it
        self.head_weights = head_weights(mesh, model.rest_positions)
        self.head_weight = ctx.buffer(self.head_weights.astype("f4").tobytes())
        self.head_pivot = head_pivot(model.jaw_pivot)
        #: the head's rotation (3x3) for the next draws, None facing the camera (`head_turn`)
        self.head: np.ndarray | None = None
        self.vao = ctx.vertex_array(
            self.program,
            [
                (self.positions, "3f", "in_position"),
                (self.normals, "3f", "in_normal"),
                (self.static, "2f 2f", "in_uv", "in_material"),
                (self.head_weight, "1f", "in_head"),
            ],
            index_buffer=self.indices,
            index_element_size=4,
        )
        self._triangle_count = int(mesh.triangles.shape[0])
        self.background_vao = ctx.vertex_array(self.background, [])
        self.texture: moderngl.Texture | None = None
        #: skip the backward-facing triangles when the camera is near the front (they would be culled)
        self.skip_hidden_back = True
        self.set_texture(face_texture() if texture is None else texture)

    def set_texture(self, rgb: np.ndarray) -> None:
        """Replace the face's texture atlas ((H, W, 3) uint8, row 0 at v = 0)."""
        if self.texture is not None:
            self.texture.release()
        h, w = rgb.shape[:2]
        tex = self.ctx.texture((w, h), 3, np.ascontiguousarray(rgb, dtype=np.uint8).tobytes())
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
        self.texture = tex

    def draw(
        self,
        framebuffer: moderngl.Framebuffer,
        positions: np.ndarray,
        normals: np.ndarray,
        camera: Camera,
        size: tuple[int, int] | None = None,
        viewport: tuple[int, int, int, int] | None = None,
        scissor: tuple[int, int, int, int] | None = None,
    ) -> None:
        """Draw the posed face (vertex positions and normals) into `framebuffer` (of `size`), or
        into only its `viewport` (x, y from the bottom left, w, h: an inset over another face); with
        `scissor` (the same form) only those pixels of the frame change (`redraw`)."""
        ctx = self.ctx
        width, height = size or framebuffer.size
        framebuffer.use()
        if viewport is not None:
            framebuffer.clear(depth=1.0, viewport=viewport)
            width, height = viewport[2], viewport[3]
        else:
            framebuffer.clear(depth=1.0, viewport=scissor)
        ctx.viewport = viewport or (0, 0, width, height)
        ctx.scissor = scissor
        # a moderngl Context has no depth_mask (a Framebuffer has): these three assignments only set a
        # Python attribute, and GL keeps writing depth
        ctx.depth_mask = True  # type: ignore[attr-defined]  # see above
        ctx.depth_func = "<"
        ctx.enable(moderngl.DEPTH_TEST)
        self.positions.write(np.ascontiguousarray(positions, dtype="f4").tobytes())
        self.normals.write(np.ascontiguousarray(normals, dtype="f4").tobytes())
        vp = camera.view_projection(width / height)
        uniform(self.program, "u_view_projection").write(vp.T.astype("f4").tobytes())
        uniform(self.program, "u_eye").value = tuple(float(v) for v in camera.eye())
        uniform(self.program, "u_key_dir").value = KEY_LIGHT_DIR
        head = self.head
        uniform(self.program, "u_head").write((np.eye(3) if head is None else head).T.astype("f4").tobytes())
        uniform(self.program, "u_head_pivot").value = tuple(float(v) for v in self.head_pivot)
        uniform(self.program, "u_head_on").value = 0.0 if head is None else 1.0
        assert self.texture is not None
        self.texture.use(0)
        uniform(self.program, "u_texture").value = 0
        mesh = self.model.mesh
        closed = mesh.closed_triangles
        ctx.enable(moderngl.CULL_FACE)
        # from near the front, the backward-facing triangles would all be culled: skip them early
        ahead = camera.eye() - np.asarray(camera.target)
        ahead /= np.linalg.norm(ahead)
        if head is not None:  # the camera as the turned head sees it
            ahead = head.T @ ahead
        frontal = self.skip_hidden_back and ahead[2] > math.cos(math.radians(BACK_SKIP_DEGREES))
        self.vao.render(moderngl.TRIANGLES, vertices=3 * (mesh.front_closed_triangles if frontal else closed))
        ctx.disable(moderngl.CULL_FACE)
        self.vao.render(moderngl.TRIANGLES, vertices=3 * (self._triangle_count - closed), first=3 * closed)
        # the background last, on the far plane: only the pixels the face left empty are shaded
        ctx.depth_func = "<="
        ctx.depth_mask = False  # type: ignore[attr-defined]  # not a Context property (see above)
        self.background_vao.render(moderngl.TRIANGLES, vertices=3)
        ctx.depth_mask = True  # type: ignore[attr-defined]  # not a Context property (see above)
        ctx.depth_func = "<"
        ctx.scissor = None

    def release(self) -> None:
        for obj in (
            self.vao,
            self.background_vao,
            self.positions,
            self.normals,
            self.static,
            self.indices,
            self.head_weight,
            self.program,
            self.background,
            self.texture,
        ):
            if obj is not None:
                obj.release()
