"""The 3-D muscle face: model, renderer, window and pixel measures.

    from lipsynch.client.face import FaceModel, FaceRenderer
    with FaceRenderer(640, 480) as renderer:
        rgb = renderer.render({"jaw": 94.0, "ZMJ": 0.8})   # (480, 640, 3) uint8

`FaceWindow` (GLFW) is imported on first use, so headless rendering never
needs a display.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .camera import Camera
from .measure import mouth_opening_px, mouth_width_px
from .model import FaceModel
from .renderer import FaceRenderer

if TYPE_CHECKING:
    from .window import FaceWindow

__all__ = ["Camera", "FaceModel", "FaceRenderer", "FaceWindow", "mouth_opening_px", "mouth_width_px"]


def __getattr__(name: str) -> Any:
    if name == "FaceWindow":
        from .window import FaceWindow

        return FaceWindow
    raise AttributeError(name)
