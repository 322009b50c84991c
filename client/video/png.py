"""PNG output for RGB frames."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from lipsynch.common.errors import InvalidInput


def write_png(path: str | os.PathLike[str], rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image (top row first) as a PNG; creates the folder."""
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise InvalidInput(f"write_png needs an (H, W, 3) uint8 image, got {img.shape} {img.dtype}")
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img, "RGB").save(target, format="PNG")
    except OSError as exc:
        raise InvalidInput(f"cannot write {target}: {exc.strerror or exc}") from exc
