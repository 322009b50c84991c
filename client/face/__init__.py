"""The 3-D muscle face: model, renderer and window.

    from lipsynch.client.face import FaceRenderer
    with FaceRenderer(640, 480) as renderer:            # headless, EGL
        rgb = renderer.render({"jaw": 94.0, "ZMJ": 0.8})   # (480, 640, 3) uint8, top row first

Pose keys are `lipsynch.common.muscles.PARAMETERS` (jaw in the paper's
degrees, 90 closed; contractions 0..1); missing keys are relaxed.
`FaceWindow` (GLFW: orbit with the mouse, keys 1-6 queue expressions for
the caller) is imported on first use, so headless rendering never needs a
display. The pixel measures of the mouth on rendered frames
(`mouth_opening_px`) and the render-rate benchmark are measurement, in
`lipsynch.client.measurement`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .camera import Camera
from .model import FaceModel
from .renderer import FaceRenderer

if TYPE_CHECKING:
    from .window import FaceWindow

__all__ = ["Camera", "FaceModel", "FaceRenderer", "FaceWindow"]


def __getattr__(name: str) -> Any:
    if name == "FaceWindow":
        from .window import FaceWindow

        return FaceWindow
    raise AttributeError(name)
