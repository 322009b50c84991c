"""Writes client/camera/camera_basis.json: what each expression does to the tracked landmarks.

  .venv/bin/python scripts/make_camera_basis.py

Renders the default head at 640x480 with nothing, then each expression (and
each of the mouth's speech parameters) at a third, two thirds and full
intensity, tracks every render with the camera's own tracker, and stores
each column's displacement of the feature points per unit of intensity (a
least-squares slope through the three), with the neutral render's landmarks
as the canonical face for the head pose.

Then the correction (`expression.correction_features`): `SEQUENCES` seeded
sequences of the default head, 40 s each at 15 frames a second (what the
call's camera tracks), expressions coming and going at random intensities
over one another, blinks, the head turning, nodding and tilting, and in
every other one the mouth speaking (the speech columns at random); tracked
in video mode as a call tracks them, read by the estimator with the basis
above, and a ridge regression (standardised, the constant unpenalised) from
its features to the drawn weights (`expression.CORRECTED`). None of these is the round trip's
script, which stays for measuring. About 5,000 frames: several minutes.

Rerun it when the face model or the tracker changes; `tests/test_camera.py`
checks the file is current enough to find a smile as a smile.
"""

from __future__ import annotations

import json
import random
import sys

import numpy as np

from lipsynch.client.camera.expression import (
    BASIS_FILE,
    CORRECTED,
    EXPRESSIONS,
    FEATURE_POINTS,
    SPEECH,
    VIEW,
    Basis,
    ExpressionEstimator,
    correction_features,
    displacement,
)
from lipsynch.client.camera.pose import HeadPose
from lipsynch.client.camera.tracker import FaceTracker
from lipsynch.client.face import FaceRenderer
from lipsynch.common.expressions import combine, expression_pose
from lipsynch.common.head_pose import HEAD_PITCH, HEAD_ROLL, HEAD_YAW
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


#: The correction's training: sequences, their length and frame rate, and the ridge (per frame).
SEQUENCES = 8
SEQUENCE_S = 40.0
FPS = 15
RIDGE = 1e-4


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


def episodes(rng: random.Random, n: int) -> np.ndarray:
    """One expression's intensity per frame: episodes of random length, attack, release and peak."""
    v = np.zeros(n)
    t = 1.6 + rng.uniform(0, 1.5)
    times = np.arange(n) / FPS
    while t < n / FPS:
        dur, attack, release = rng.uniform(0.4, 2.0), rng.uniform(0.1, 0.4), rng.uniform(0.1, 0.5)
        peak = rng.uniform(0.2, 1.0)
        shape = np.interp(times, [t, t + attack, t + dur, t + dur + release], [0, peak, peak, 0], 0, 0)
        v = np.maximum(v, shape)
        t += dur + release + rng.expovariate(0.25)
    return v


def head_walk(rng: random.Random, n: int, amplitude: float, period: float) -> np.ndarray:
    """An angle per frame: still for the calibration, then eased between random keys."""
    keys = [(0.0, 0.0), (1.6, 0.0)]
    while keys[-1][0] < n / FPS + 2:
        keys.append((keys[-1][0] + rng.uniform(0.5, period), rng.uniform(-amplitude, amplitude)))
    ts, vs = np.array([k[0] for k in keys]), np.array([k[1] for k in keys])
    times = np.arange(n) / FPS
    i = np.clip(np.searchsorted(ts, times, side="right") - 1, 0, len(ts) - 2)
    x = (times - ts[i]) / (ts[i + 1] - ts[i])
    return np.asarray(vs[i] + (vs[i + 1] - vs[i]) * x * x * (3 - 2 * x))


def sequence(seed: int) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    """Seeded frames to draw: (the expressions' weights, the whole pose) per frame."""
    rng = random.Random(seed)
    n = int(SEQUENCE_S * FPS)
    drawn = {name: episodes(rng, n) for name in EXPRESSIONS if name != "blink"}
    blink = np.zeros(n)
    t = 1.8
    while t < SEQUENCE_S:
        k = int(t * FPS)
        blink[k : k + 3] = (0.6, 1.0, 0.5)[: max(0, min(3, n - k))]
        t += rng.uniform(1.0, 4.0)
    drawn["blink"] = blink
    yaw, pitch, roll = head_walk(rng, n, 16, 2.0), head_walk(rng, n, 9, 2.0), head_walk(rng, n, 8, 2.5)
    speech: dict[str, np.ndarray] = {}
    if seed % 2:
        for column in SPEECH:
            level = np.clip([rng.gauss(0, 0.5) for _ in range(n)], 0, 1)
            level = np.convolve(level, np.ones(2) / 2, mode="same")
            speech[column] = np.where(np.arange(n) / FPS >= 1.6, level, 0) * (rng.random() < 0.7)
    weights, poses = [], []
    for k in range(n):
        w = {name: float(drawn[name][k]) for name in EXPRESSIONS}
        overlays = [expression_pose(name, v) for name, v in w.items() if v > 0]
        overlays += [pose_of(c, float(v[k])) for c, v in speech.items() if v[k] > 0]
        pose = full_pose(combine({}, overlays))
        pose.update({HEAD_YAW: float(yaw[k]), HEAD_PITCH: float(pitch[k]), HEAD_ROLL: float(roll[k])})
        weights.append(w)
        poses.append(pose)
    return weights, poses


class _Features(ExpressionEstimator):
    """The estimator, keeping each calibrated frame's correction features instead of weighing them."""

    def __init__(self, basis: Basis) -> None:
        super().__init__(basis)
        self.kept: dict[float, np.ndarray] = {}

    def raw_weights(self, points: np.ndarray, pose: HeadPose) -> dict[str, float]:
        w, moved = self.solve(points)
        assert self._last_t is not None
        self.kept[self._last_t] = correction_features(w, moved, pose)
        return dict.fromkeys(EXPRESSIONS, 0.0)


def fit_correction(renderer: FaceRenderer, basis: Basis) -> np.ndarray:
    rows, targets = [], []
    for seed in range(SEQUENCES):
        weights, poses = sequence(seed)
        estimator = _Features(basis)
        with FaceTracker() as tracker:  # a fresh video-mode graph, as a call's camera starts
            for k, (w, pose) in enumerate(zip(weights, poses, strict=True)):
                estimator.update(k / FPS, tracker.track(renderer.render(pose)).points)
                if k / FPS in estimator.kept:
                    rows.append(estimator.kept[k / FPS])
                    targets.append([w[name] for name in CORRECTED])
        print(f"sequence {seed}: {len(weights)} frames, {len(rows)} features so far", flush=True)
    x, y = np.array(rows), np.array(targets)
    constant = x.shape[1] - 10  # `correction_features`' constant term
    scale = x.std(axis=0)
    scale[scale == 0] = 1.0
    scale[constant] = 1.0
    xs = x / scale
    penalty = RIDGE * len(x) * np.eye(x.shape[1])
    penalty[constant, constant] = 0.0
    m = np.linalg.solve(xs.T @ xs + penalty, xs.T @ y) / scale[:, None]
    err = np.abs(np.clip(x @ m, 0, 1) - y)
    means = ", ".join(f"{n} {e:.3f}" for n, e in zip(CORRECTED, err.mean(axis=0), strict=True))
    print(f"fitted, |found - drawn| mean: {means}")
    return np.asarray(m)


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
        matrix = np.array([displacements[c] for c in columns], np.float64).T
        basis = Basis(tuple(columns), matrix, np.array(neutral, np.float64))
        correction = fit_correction(renderer, basis)
    out["displacements"] = displacements
    out["canonical"] = [[round(float(v), 3) for v in p] for p in neutral]
    out["correction"] = [[float(f"{v:.6g}") for v in row] for row in correction]
    BASIS_FILE.write_text(json.dumps(out) + "\n")
    print(f"wrote {BASIS_FILE.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
