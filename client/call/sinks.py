"""Where a participant shows the peer: an MP4 recording (headless) or a GLFW window.

Both render with the same `FaceRenderer` drawing code; `render` runs in the
playout's GL thread (a GL context belongs to the thread that made it, so
the context is created lazily there), `show` and `audio` in its writer
thread. Either can be given what it draws with already built (a standby
render process builds it before it is needed: `render_process`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from lipsynch.common.muscles import Pose

if TYPE_CHECKING:
    from lipsynch.client.face.model import FaceModel

    from .face_transfer import PeerFace


class FaceTarget(Protocol):
    """What draws the peer's own face (and the caller's, in the self-view): the renderer or the window."""

    def set_face(self, model: FaceModel | None, texture: np.ndarray | None) -> None: ...
    def set_inset_face(self, model: FaceModel | None, texture: np.ndarray | None) -> None: ...


class Renderer(FaceTarget, Protocol):
    """The headless renderer the recording draws with (`lipsynch.client.face.renderer.FaceRenderer`)."""

    def render(self, pose: Pose, *, stretch: bool = ..., inset: Pose | None = ...) -> np.ndarray: ...
    def set_scale(self, scale: float) -> None: ...
    def close(self) -> None: ...


class Window(FaceTarget, Protocol):
    """The window a live call shows the face in (`lipsynch.client.face.window.FaceWindow`)."""

    scale: float

    @property
    def should_close(self) -> bool: ...
    def reveal(self) -> None: ...
    def show(self, pose: Pose, inset: Pose | None = ...) -> None: ...
    def poll_expression_keys(self) -> list[str]: ...
    def close(self) -> None: ...


class RecordingSink:
    """Renders headless through EGL and writes the face and the heard audio to one MP4.

    A frame is seen at its time stamp in the file, whenever it was rendered. A
    frame rendered with an `inset` pose shows the caller's own face small in a
    corner (the self-view: `set_own_face`), as the window does.
    """

    shows_at_slot = True

    def __init__(
        self,
        path: str | Path,
        *,
        width: int = 640,
        height: int = 480,
        fps: float = 30.0,
        audio_rate: int = 16000,
        renderer: Renderer | None = None,
    ) -> None:
        from lipsynch.client.video import Mp4Writer

        self.path = Path(path)
        self.width, self.height, self.fps = width, height, fps
        self._writer = Mp4Writer(self.path, fps=fps, width=width, height=height, audio_rate=audio_rate)
        #: a headless renderer of this size made in this thread, or None: made at the first frame
        self._renderer: Renderer | None = renderer
        self._pending_face: list[PeerFace | None] = []
        self._pending_own: list[PeerFace | None] = []
        self._scale = 1.0
        self.frames = 0

    def set_face(self, face: PeerFace | None) -> None:
        """Show the peer's own face (a `PeerFace`), or None for the default head, from the next frame."""
        self._pending_face.append(face)

    def set_own_face(self, face: PeerFace | None) -> None:
        """The caller's own face for the self-view inset (None: the default head), from the next frame."""
        self._pending_own.append(face)

    def _face(self) -> Renderer:
        if self._renderer is None:
            from lipsynch.client.face.renderer import FaceRenderer

            self._renderer = FaceRenderer(self.width, self.height, backend="headless")
            self._renderer.set_scale(self._scale)
        renderer = self._renderer
        if self._pending_face:
            face = self._pending_face.pop()
            self._pending_face.clear()
            set_peer_face(renderer, face)
        if self._pending_own:
            set_own_face(renderer, self._pending_own[-1])
            self._pending_own.clear()
        return renderer

    def prepare(self) -> None:
        self._face().render({})

    def set_render_scale(self, scale: float) -> None:
        """Draw at `scale` of each side from the next frame; the writer scales frames up as it encodes."""
        self._scale = scale
        if self._renderer is not None:
            self._renderer.set_scale(scale)

    def render(self, pose: Pose, inset: Pose | None = None) -> object:
        return self._face().render(pose, stretch=False, inset=inset)

    def show(self, frame: object) -> None:
        assert isinstance(frame, np.ndarray)
        self._writer.write_frame(frame)
        self.frames += 1

    def audio(self, samples: np.ndarray) -> None:
        self._writer.write_audio(samples)

    def close(self) -> None:
        self._writer.close()
        if self._renderer is not None:
            self._renderer.close()


def set_peer_face(target: FaceTarget, face: PeerFace | None) -> None:
    """Give a renderer or window the peer's face: a `PeerFace` (model and texture), or None."""
    if face is None:
        target.set_face(None, None)
    else:
        target.set_face(face.model, face.texture)


def set_own_face(target: FaceTarget, face: PeerFace | None) -> None:
    """Give a renderer or window the caller's own face for the self-view inset (None: the default)."""
    if face is None:
        target.set_inset_face(None, None)
    else:
        target.set_inset_face(face.model, face.texture)


class WindowSink:
    """A resizable GLFW window: mouse to orbit, keys 1-6 for expressions, Esc or close to hang up.

    `on_key` gets the expression a key asked for (smile, surprise, frown,
    sadness, anger, blink), "mute" for M and "self-view" for V; `on_close` is
    called when the user closes it.
    """

    def __init__(
        self,
        *,
        width: int = 640,
        height: int = 480,
        title: str = "lipsynch",
        on_key: Callable[[str], None] | None = None,
        on_close: Callable[[], None] | None = None,
        window: Window | None = None,
    ) -> None:
        self.width, self.height, self.title = width, height, title
        self.on_key = on_key or (lambda key: None)
        self.on_close = on_close or (lambda: None)
        #: a window made hidden in this thread (shown at the first frame), or None: opened then
        self._window: Window | None = window
        self._revealed = window is None
        self._pending_face: list[PeerFace | None] = []
        self._pending_own: list[PeerFace | None] = []
        self._scale = 1.0
        self._mark: str | None = None
        self._mark_shown: str | None = None

    def set_render_scale(self, scale: float) -> None:
        """Draw at `scale` of each side from the next frame, stretched over the window."""
        self._scale = scale

    def set_face(self, face: PeerFace | None) -> None:
        """Show the peer's own face (a `PeerFace`), or None for the default head, from the next frame."""
        self._pending_face.append(face)

    def set_own_face(self, face: PeerFace | None) -> None:
        """The caller's own face for the self-view inset (None: the default head), from the next frame."""
        self._pending_own.append(face)

    def set_mark(self, mark: str | None) -> None:
        """A mark about the peer (e.g. "microphone muted") in the window's title, from the next frame."""
        self._mark = mark

    def _open(self) -> Window:
        if self._window is None:
            from lipsynch.client.face.window import FaceWindow

            self._window = FaceWindow(self.width, self.height, title=self.title)
        window = self._window
        if not self._revealed:
            window.reveal()
            self._revealed = True
        if self._mark != self._mark_shown and hasattr(window, "set_title"):
            window.set_title(self.title if self._mark is None else f"{self.title} - {self._mark}")
            self._mark_shown = self._mark
        if self._pending_face:
            face = self._pending_face.pop()
            self._pending_face.clear()
            set_peer_face(window, face)
        if self._pending_own:
            set_own_face(window, self._pending_own[-1])
            self._pending_own.clear()
        return window

    def prepare(self) -> None:
        self._open()

    def render(self, pose: Pose, inset: Pose | None = None) -> object:
        window = self._open()
        window.scale = self._scale
        window.show(pose, inset)
        for name in window.poll_expression_keys():
            self.on_key(name)
        if window.should_close:
            self.on_close()
        return window

    def show(self, frame: object) -> None:
        pass  # the window swapped its buffers in render

    def audio(self, samples: np.ndarray) -> None:
        pass  # the device clock plays the audio

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
