"""`FaceWindow`: the face in a resizable GLFW window, with the same `FaceScene` as headless.

Mouse: drag with the left button to orbit, scroll to zoom, double-click (or
R) to reset the view. Keys 1-6 ask for an expression (smile, surprise,
frown, sadness, anger, blink, in `EXPRESSION_KEYS` order): the window does
not pose the face itself, it queues the request; the caller reads
`poll_expression_keys()` (or passes `on_expression`) and turns each into an
expression event, as the live call does. M is queued the same way as
`MUTE_KEY` (the call mutes or unmutes the microphone), V as
`SELF_VIEW_KEY` (the call hides or shows its self-view, an inset of the
caller's own face: `show(pose, inset=...)`). Esc or Q closes the window.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping
from types import TracebackType

import glfw
import moderngl
import numpy as np

from lipsynch.common.errors import DeviceError
from lipsynch.common.head_pose import without_head

from .camera import Camera
from .head_turn import head_matrix
from .inset import Inset
from .model import FaceModel
from .redraw import KeptFrame
from .reduced import ReducedDraw
from .scene import FaceScene

#: Keys 1..6 in order.
EXPRESSION_KEYS: tuple[str, ...] = ("smile", "surprise", "frown", "sadness", "anger", "blink")
_DIGITS = {glfw.KEY_1 + i: name for i, name in enumerate(EXPRESSION_KEYS)}
#: What key M asks for: a call mutes (or unmutes) its microphone.
MUTE_KEY = "mute"
#: What key V asks for: a call hides (or shows again) its self-view.
SELF_VIEW_KEY = "self-view"
_DIGITS.update({glfw.KEY_KP_1 + i: name for i, name in enumerate(EXPRESSION_KEYS)})


def _init_glfw() -> None:
    glfw.ERROR_REPORTING = "exception"
    try:
        ok = glfw.init()
    except glfw.GLFWError as exc:
        raise DeviceError(f"cannot open a window: {exc} (no display? use the headless backend)") from exc
    if not ok:
        raise DeviceError("cannot open a window: GLFW failed to initialise (no display? use headless)")


class FaceWindow:
    """A GLFW window showing the face; `show(pose)` draws one frame and handles input."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        model: FaceModel | None = None,
        title: str = "lipsynch",
        texture: np.ndarray | None = None,
        visible: bool = True,
        on_expression: Callable[[str], None] | None = None,
    ) -> None:
        _init_glfw()
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.RESIZABLE, True)
        glfw.window_hint(glfw.VISIBLE, visible)
        try:
            self._window = glfw.create_window(int(width), int(height), title, None, None)
        except glfw.GLFWError as exc:
            glfw.terminate()
            raise DeviceError(f"cannot open a {width}x{height} OpenGL 3.3 window: {exc}") from exc
        glfw.make_context_current(self._window)
        glfw.swap_interval(0)
        self.ctx = moderngl.create_context(require=330)
        self.model = model or FaceModel()
        self.scene = FaceScene(self.ctx, self.model, texture)
        self.camera: Camera = Camera()
        #: the share of each side the face is drawn at before it is stretched over the window
        self.scale = 1.0
        self._reduced: ReducedDraw | None = None
        self._inset: Inset | None = None
        #: the face's last full-size frame, kept off screen (a window's own buffers are not kept
        #: after a swap): a new pose draws only what it changes (`redraw`), then it is copied on screen
        self._frame: moderngl.Framebuffer | None = None
        self._kept = KeptFrame()
        self.on_expression = on_expression
        self._keys: deque[str] = deque()
        self._dragging = False
        self._last_cursor = (0.0, 0.0)
        self._last_click = 0.0
        glfw.set_key_callback(self._window, self._on_key)
        glfw.set_mouse_button_callback(self._window, self._on_mouse_button)
        glfw.set_cursor_pos_callback(self._window, self._on_cursor)
        glfw.set_scroll_callback(self._window, self._on_scroll)

    def set_face(self, model: FaceModel | None, texture: np.ndarray | None) -> None:
        """Draw another face from now on (None, None: the default head)."""
        glfw.make_context_current(self._window)
        self.scene.release()
        self.model = model or FaceModel()
        self.scene = FaceScene(self.ctx, self.model, texture)

    # input -----------------------------------------------------------------

    def _on_key(self, window: object, key: int, scancode: int, action: int, mods: int) -> None:
        if action != glfw.PRESS:
            return
        if key in _DIGITS:
            self.press_expression(_DIGITS[key])
        elif key == glfw.KEY_M:
            self.press_expression(MUTE_KEY)
        elif key == glfw.KEY_V:
            self.press_expression(SELF_VIEW_KEY)
        elif key in (glfw.KEY_ESCAPE, glfw.KEY_Q):
            glfw.set_window_should_close(self._window, True)
        elif key == glfw.KEY_R:
            self.camera = Camera()

    def press_expression(self, name: str) -> None:
        """What keys 1-6 do: queue the expression and tell `on_expression`."""
        self._keys.append(name)
        if self.on_expression is not None:
            self.on_expression(name)

    def _on_mouse_button(self, window: object, button: int, action: int, mods: int) -> None:
        if button != glfw.MOUSE_BUTTON_LEFT:
            return
        self._dragging = action == glfw.PRESS
        if action == glfw.PRESS:
            now = time.monotonic()
            if now - self._last_click < 0.3:
                self.camera = Camera()
            self._last_click = now
            self._last_cursor = glfw.get_cursor_pos(self._window)

    def _on_cursor(self, window: object, x: float, y: float) -> None:
        if self._dragging:
            dx, dy = x - self._last_cursor[0], y - self._last_cursor[1]
            self.camera = self.camera.orbit(-0.4 * dx, 0.4 * dy)
        self._last_cursor = (x, y)

    def _on_scroll(self, window: object, dx: float, dy: float) -> None:
        self.camera = self.camera.zoom(0.9**dy)

    def set_title(self, title: str) -> None:
        glfw.set_window_title(self._window, title)

    def reveal(self) -> None:
        """Show a window made hidden (`visible=False`: built ahead of when it is needed)."""
        glfw.show_window(self._window)

    def poll_expression_keys(self) -> list[str]:
        """The expressions asked for (keys 1-6) since the last call, oldest first."""
        out = list(self._keys)
        self._keys.clear()
        return out

    # drawing ---------------------------------------------------------------

    @property
    def should_close(self) -> bool:
        return bool(glfw.window_should_close(self._window))

    @property
    def framebuffer_size(self) -> tuple[int, int]:
        w, h = glfw.get_framebuffer_size(self._window)
        return int(w), int(h)

    def show(self, pose: Mapping[str, float], inset: Mapping[str, float] | None = None) -> None:
        """Pose the face (and turn its head: `head_turn`), draw it, present the frame, process events;
        with `inset`, the inset's face (`set_inset_face`) in that pose in the lower right corner."""
        self.scene.head = head_matrix(pose)
        positions = self.model.deform(without_head(pose))
        self.draw_positions(positions, self.model.normals(positions), inset=inset)

    def set_inset_face(self, model: FaceModel | None, texture: np.ndarray | None) -> None:
        """The face an inset shows (None, None: the default head), from the next frame."""
        glfw.make_context_current(self._window)
        if self._inset is None:
            self._inset = Inset(self.ctx)
        self._inset.set_face(model, texture)

    def draw_positions(
        self,
        positions: np.ndarray,
        normals: np.ndarray,
        read: bool = False,
        inset: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        """Draw posed vertices; with `read` return the frame as (H, W, 3) RGB (else an empty array)."""
        glfw.make_context_current(self._window)
        size = self.framebuffer_size
        if self.scale < 1.0:
            if self._reduced is None:
                self._reduced = ReducedDraw(self.ctx)
            self._reduced.draw(
                self.ctx.screen,
                size,
                self.scale,
                lambda fbo: self._kept.draw(self.scene, self.camera, fbo, positions, normals),
            )
        else:
            frame = self._frame_of(size)
            self._kept.draw(self.scene, self.camera, frame, positions, normals)
            self.ctx.copy_framebuffer(self.ctx.screen, frame)
        if inset is not None:
            if self._inset is None:
                self._inset = Inset(self.ctx)
            self._inset.draw(self.ctx.screen, size, inset)
        pixels = self.read_pixels() if read else np.empty((0, 0, 3), np.uint8)
        glfw.swap_buffers(self._window)
        glfw.poll_events()
        return pixels

    def _frame_of(self, size: tuple[int, int]) -> moderngl.Framebuffer:
        """The off-screen frame at the window's `size`, made again (and drawn whole) on a new size."""
        if self._frame is None or self._frame.size != size:
            if self._frame is not None:
                self._frame.release()
            self._frame = self.ctx.simple_framebuffer(size, components=3)
        return self._frame

    def read_pixels(self) -> np.ndarray:
        w, h = self.framebuffer_size
        data = self.ctx.screen.read(viewport=(0, 0, w, h), components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(h, w, 3)[::-1].copy()

    def poll(self) -> None:
        glfw.poll_events()

    def wait(self, timeout: float) -> None:
        """Sleep until an input event or `timeout` seconds (an interactive loop's frame pacing)."""
        glfw.wait_events_timeout(timeout)

    def close(self) -> None:
        if getattr(self, "_window", None) is None:
            return
        self.scene.release()
        if self._reduced is not None:
            self._reduced.release()
        if self._inset is not None:
            self._inset.release()
        if self._frame is not None:
            self._frame.release()
        self.ctx.release()
        glfw.destroy_window(self._window)
        self._window = None  # type: ignore[assignment]  # closed: only an open window uses it
        glfw.terminate()

    def __enter__(self) -> FaceWindow:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
