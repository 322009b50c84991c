"""Writes client/camera/camera_basis.json: what each expression does to the tracked landmarks.

  .venv/bin/python scripts/make_camera_basis.py

Renders the default head at 640x480 with nothing, then each expression (and
each of the mouth's speech parameters) at a third, two thirds and full
intensity, tracks every render with the camera's own tracker, and stores
each column's displacement of the feature points per unit of intensity (a
least-squares slope through the three), with the neutral render's landmarks
as the canonical face for the head pose. Rerun it when the face model or
the tracker changes; `tests/test_camera.py` checks the file is current
enough to find a smile as a smile.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from lipsynch.client.camera.expression import (
    BASIS_FILE,
    EXPRESSIONS,
    FEATURE_POINTS,
    SPEECH,
    VIEW,
    displacement,
)
from lipsynch.client.camera.tracker import FaceTracker
from lipsynch.client.face import FaceRenderer
from lipsynch.common.expressions import expression_pose
from lipsynch.common.head_pose import HEAD_PITCH, HEAD_YAW
from lipsynch.common.muscles import JAW, JAW_CLOSED, full_pose

INTENSITIES = (1 / 3, 2 / 3, 1.0)
#: The jaw's column per unit: 20 degrees past closed.
JAW_SPAN = 20.0
#: The view columns at full intensity: the head turned this far by the renderer (degrees; yaw, pitch in
#: `common.head_pose`'s axes).
VIEWS = {
    "yaw_left": (-12.0, 0.0),
    "yaw_right": (12.0, 0.0),
    "pitch_up": (0.0, -8.0),
    "pitch_down": (0.0, 8.0),
}


def pose_of(column: str, intensity: float) -> dict[str, float]:
    if column in EXPRESSIONS:
        return full_pose(expression_pose(column, intensity))
    if column == JAW:
        return full_pose({JAW: JAW_CLOSED + JAW_SPAN * intensity})
    return full_pose({column: intensity})


def track(tracker: FaceTracker, frame: np.ndarray) -> np.ndarray:
    """The landmarks of a still frame as the video mode settles on it (three looks)."""
    points = None
    for _ in range(3):
        points = tracker.track(frame).points
    if points is None:
        sys.exit("the tracker found no face on the default head's render")
    return points


def main() -> int:
    columns = EXPRESSIONS + SPEECH + VIEW
    out: dict[str, object] = {"columns": list(columns), "feature_points": list(FEATURE_POINTS)}
    displacements: dict[str, list[float]] = {}
    with FaceRenderer(640, 480) as renderer, FaceTracker() as tracker:
        neutral = track(tracker, renderer.render(full_pose({})))
        for column in columns:
            moved = []
            for i in INTENSITIES:
                if column in VIEWS:
                    yaw, pitch = VIEWS[column]
                    frame = renderer.render({**full_pose({}), HEAD_YAW: yaw * i, HEAD_PITCH: pitch * i})
                else:
                    frame = renderer.render(pose_of(column, i))
                moved.append(displacement(track(tracker, frame), neutral))
            levels = np.array(INTENSITIES)
            slope = (levels[:, None] * np.stack(moved)).sum(axis=0) / float((levels**2).sum())
            displacements[column] = [round(float(v), 6) for v in slope]
            print(f"{column:9s} |displacement| {np.linalg.norm(slope):.4f} eye distances")
            track(tracker, renderer.render(full_pose({})))
    out["displacements"] = displacements
    out["canonical"] = [[round(float(v), 3) for v in p] for p in neutral]
    BASIS_FILE.write_text(json.dumps(out) + "\n")
    print(f"wrote {BASIS_FILE.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
