"""The contact sheet: every FU's key position, labelled, like the paper's Figs. 1-3."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from lipsynch.common.fu import FOLLOWING_FU, FU_NAMES, HELD_FU, is_diphthong, key_positions
from lipsynch.common.muscles import ARTICULATORS, JAW, MOUTH_MUSCLES, Pose, rest_pose

from .camera import Camera
from .model import FaceModel
from .renderer import FaceRenderer

#: A closer camera than the call's framing: the lower face fills the cell.
SHEET_CAMERA = Camera(distance=3.6, target=(0.0, -0.28, 0.3))
LABEL_HEIGHT = 34


@dataclass(frozen=True)
class SheetCell:
    label: str  # e.g. "AW 1/2"
    detail: str  # the pose's non-rest parameters
    pose: Pose


def describe(pose: Pose) -> str:
    parts = [f"jaw {pose[JAW]:g}"] if pose[JAW] != 90.0 else []
    parts += [f"{m} {pose[m]:g}" for m in MOUTH_MUSCLES + ARTICULATORS if pose.get(m, 0.0) > 0]
    return ", ".join(parts) or "closed, relaxed"


def sheet_cells() -> list[SheetCell]:
    """One cell per key position: phonemes, both positions of each diphthong, p b m, h, NG, rest."""
    cells = []
    for fu in FU_NAMES:
        positions = key_positions(fu).positions
        if positions is None:
            note = "= next FU's position" if fu == FOLLOWING_FU else "= previous position held"
            assert fu in (FOLLOWING_FU, HELD_FU)
            cells.append(SheetCell(fu, f"(rest shown) {note}", rest_pose()))
            continue
        for k, pose in enumerate(positions):
            label = f"{fu} {k + 1}/2" if is_diphthong(fu) else fu
            cells.append(SheetCell(label, describe(pose), pose))
    return cells


def contact_sheet(
    cell_width: int = 200,
    cell_height: int = 200,
    columns: int = 8,
    progress: Callable[[int, int], None] | None = None,
    model: FaceModel | None = None,
    texture: np.ndarray | None = None,
) -> np.ndarray:
    """Render every key position and lay them out in a labelled grid (RGB uint8).

    `model` and `texture`: a fitted face instead of the default head.
    """
    cells = sheet_cells()
    rows = (len(cells) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * cell_width, rows * (cell_height + LABEL_HEIGHT)), (32, 34, 38))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    with FaceRenderer(cell_width, cell_height, camera=SHEET_CAMERA, model=model, texture=texture) as renderer:
        for i, cell in enumerate(cells):
            img = Image.fromarray(renderer.render(cell.pose))
            x = (i % columns) * cell_width
            y = (i // columns) * (cell_height + LABEL_HEIGHT)
            sheet.paste(img, (x, y))
            draw.text((x + 6, y + cell_height + 3), cell.label, fill=(240, 240, 240), font=font)
            detail = _fitted(draw, font, cell.detail, cell_width - 10)
            draw.text((x + 6, y + cell_height + 17), detail, fill=(170, 175, 185), font=font)
            if progress is not None:
                progress(i + 1, len(cells))
    return np.asarray(sheet)


def _fitted(
    draw: ImageDraw.ImageDraw, font: ImageFont.ImageFont | ImageFont.FreeTypeFont, text: str, width: int
) -> str:
    """`text` as it fits in `width` pixels: commas closed up first (v: "jaw 90.75,ILI 1,MENT 1,LIPTUCK 1"),
    then cut with an ellipsis."""
    if draw.textlength(text, font=font) <= width:
        return text
    text = text.replace(", ", ",")
    while len(text) > 1 and draw.textlength(text, font=font) > width:
        text = text[:-2] + "~"
    return text
