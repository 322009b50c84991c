"""`FaceRenderer`: pose in, RGB frame out, headless (EGL) or in a GLFW window.

Headless rendering uses a standalone EGL context (Mesa llvmpipe on a machine
without a GPU) and an offscreen framebuffer; the "glfw" backend draws into a
visible `FaceWindow` with the same `FaceScene`, then reads the window back.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import TracebackType
from typing import Literal

import moderngl
import numpy as np

from lipsynch.common.errors import DeviceError, InvalidInput
from lipsynch.common.head_pose import without_head

from .camera import Camera
from .head_turn import head_matrix
from .inset import Inset
from .model import FaceModel
from .redraw import KeptFrame
from .reduced import MIN_SCALE, ReducedDraw
from .scene import FaceScene

Backend = Literal["headless", "glfw"]


def create_headless_context() -> moderngl.Context:
    """A standalone OpenGL 3.3+ context through EGL (no display needed)."""
    try:
        return moderngl.create_standalone_context(
            backend="egl",  # type: ignore[arg-type]  # the stubs type every keyword setting as a dict
            require=330,
        )
    except Exception as exc:  # moderngl raises plain Exception for a missing EGL/driver
        raise DeviceError(f"cannot create a headless OpenGL context through EGL: {exc}") from exc


def _rgb(data: bytes, size: tuple[int, int]) -> np.ndarray:
    """Pixels read from a framebuffer (bottom row first) as (H, W, 3) RGB, top row first."""
    return np.frombuffer(data, np.uint8).reshape(size[1], size[0], 3)[::-1].copy()


class FaceRenderer:
    """Renders poses of a `FaceModel` to (H, W, 3) uint8 RGB frames, top row first."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        backend: Backend = "headless",
        model: FaceModel | None = None,
        camera: Camera | None = None,
        samples: int = 0,
        texture: np.ndarray | None = None,
    ) -> None:
        if width < 16 or height < 16 or width > 8192 or height > 8192:
            raise InvalidInput(f"frame size {width}x{height} is out of range (16..8192 pixels a side)")
        self.width, self.height = int(width), int(height)
        self.model = model or FaceModel()
        self.camera = camera or Camera()
        self.backend = backend
        self.window = None
        self._last_key: tuple[tuple[str, float], ...] | None = None
        self._last_mesh: tuple[np.ndarray, np.ndarray] | None = None
        #: the share of each side the face is drawn at before it is stretched over the frame
        self.scale = 1.0
        self._reduced: ReducedDraw | None = None
        self._inset: Inset | None = None  # a second, small face in a corner (`render(inset=)`)
        #: the frame kept from the last draw at full size, whose changes alone are drawn (`redraw`)
        self._kept = KeptFrame()
        if backend == "headless":
            self.ctx = create_headless_context()
            self._fbo: moderngl.Framebuffer | None = self.ctx.simple_framebuffer(
                (self.width, self.height), components=3
            )
            size = (self.width, self.height)
            self._msaa = (
                self.ctx.simple_framebuffer(size, components=3, samples=samples) if samples > 1 else None
            )
        elif backend == "glfw":
            from .window import FaceWindow

            self.window = FaceWindow(self.width, self.height, model=self.model, texture=texture)
            self.ctx = self.window.ctx
            self._fbo = None
            self._msaa = None
        else:
            raise InvalidInput(f"unknown render backend {backend!r} (headless or glfw)")
        if self.window is not None:
            self.scene = self.window.scene
        else:
            self.scene = FaceScene(self.ctx, self.model, texture)
        #: the OpenGL renderer's name, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
        self.gl_renderer = str(self.ctx.info.get("GL_RENDERER", "unknown"))

    def render(
        self, pose: Mapping[str, float], *, stretch: bool = True, inset: Mapping[str, float] | None = None
    ) -> np.ndarray:
        """The face in `pose` as (H, W, 3) uint8 RGB, top row first.

        Drawn at a reduced `scale`, the frame is stretched to the full size,
        or with ``stretch=False`` returned as drawn (smaller), for a caller
        that scales while it encodes. The head turns as the pose's
        `common.head_pose.HEAD_KEYS` say (`head_turn`). With `inset`, the
        inset's face (`set_inset_face`) is drawn in that pose in the lower
        right corner (`face.inset`).
        """
        self.scene.head = head_matrix(pose)
        muscles = without_head(pose)
        key = tuple(sorted(muscles.items()))
        if key != self._last_key:  # a held pose (silence, a long vowel) is deformed once
            positions = self.model.deform(muscles)
            self._last_mesh = (positions, self.model.normals(positions))
            self._last_key = key
        assert self._last_mesh is not None
        return self.draw_and_read(*self._last_mesh, stretch=stretch, inset=inset)

    def render_positions(self, positions: np.ndarray) -> np.ndarray:
        """Render vertex positions from `FaceModel.deform` (or a deformation of your own)."""
        return self.draw_and_read(positions, self.model.normals(positions))

    def set_scale(self, scale: float) -> None:
        """Draw the face at `scale` of each side (0.5-1), from the next frame (`reduced`: why)."""
        self.scale = max(MIN_SCALE, min(1.0, float(scale)))
        if self.window is not None:
            self.window.scale = self.scale

    def draw_and_read(
        self,
        positions: np.ndarray,
        normals: np.ndarray,
        *,
        stretch: bool = True,
        inset: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        if self.window is not None:
            return self.window.draw_positions(positions, normals, read=True, inset=inset)
        assert self._fbo is not None
        size = (self.width, self.height)
        with self.ctx:  # make our context current: another renderer may have taken over
            if self.scale < 1.0:
                if self._reduced is None:
                    self._reduced = ReducedDraw(self.ctx)
                small = self._reduced.framebuffer(size, self.scale)
                self._kept.draw(
                    self.scene, self.camera, small, positions, normals, inset is not None and not stretch
                )
                if not stretch:
                    self._draw_inset(small, small.size, inset)
                    return _rgb(small.read(components=3, alignment=1), small.size)
                self._reduced.stretch(self._fbo, size)
                self._draw_inset(self._fbo, size, inset)
            else:
                target = self._msaa or self._fbo
                self._kept.draw(self.scene, self.camera, target, positions, normals, inset is not None)
                self._draw_inset(target, size, inset)
                if self._msaa is not None:
                    self.ctx.copy_framebuffer(self._fbo, self._msaa)
            return _rgb(self._fbo.read(components=3, alignment=1), self._fbo.size)

    def _draw_inset(
        self, framebuffer: moderngl.Framebuffer, size: tuple[int, int], pose: Mapping[str, float] | None
    ) -> None:
        if pose is None:
            return
        if self._inset is None:
            self._inset = Inset(self.ctx)
        self._inset.draw(framebuffer, size, pose)

    def set_inset_face(self, model: FaceModel | None, texture: np.ndarray | None = None) -> None:
        """The face `render(inset=...)` draws (None: the default head), from the next frame."""
        if self.window is not None:
            self.window.set_inset_face(model, texture)
            return
        with self.ctx:
            if self._inset is None:
                self._inset = Inset(self.ctx)
            self._inset.set_face(model, texture)

    def set_face(self, model: FaceModel | None, texture: np.ndarray | None = None) -> None:
        """Draw another face from the next frame (None: the default head); the context stays."""
        if self.window is not None:
            self.window.set_face(model, texture)
            self.model = self.window.model
            self.scene = self.window.scene
        else:
            with self.ctx:
                self.scene.release()
                self.model = model or FaceModel()
                self.scene = FaceScene(self.ctx, self.model, texture)
        self._last_key = None
        self._last_mesh = None

    def set_texture(self, rgb: np.ndarray) -> None:
        """Replace the face's texture atlas ((H, W, 3) uint8, row 0 at v = 0)."""
        with self.ctx:
            self.scene.set_texture(rgb)

    def close(self) -> None:
        if self.window is not None:
            self.window.close()
            self.window = None
            return
        if getattr(self, "ctx", None) is not None:
            with self.ctx:
                self.scene.release()
                if self._reduced is not None:
                    self._reduced.release()
                if self._inset is not None:
                    self._inset.release()
                for fbo in (self._fbo, self._msaa):
                    if fbo is not None:
                        fbo.release()
            self.ctx.release()
            self.ctx = None  # type: ignore[assignment]  # closed: only an open renderer uses its context

    def __enter__(self) -> FaceRenderer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
