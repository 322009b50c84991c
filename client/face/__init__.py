"""The 3-D muscle face: model, renderer, window and pixel measures.

    from lipsynch.client.face import FaceRenderer, mouth_opening_px
    with FaceRenderer(640, 480) as renderer:            # headless, EGL
        rgb = renderer.render({"jaw": 94.0, "ZMJ": 0.8})   # (480, 640, 3) uint8, top row first
    mouth_opening_px(rgb)                                 # lip gap in pixels, 0 when closed

Pose keys are `lipsynch.common.muscles.PARAMETERS` (jaw in the paper's
degrees, 90 closed; contractions 0..1); missing keys are relaxed.
`FaceWindow` (GLFW: orbit with the mouse, keys 1-6 queue expressions for
the caller) is imported on first use, so headless rendering never needs a
display.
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
