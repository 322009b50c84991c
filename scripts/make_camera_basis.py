"""Writes client/camera/camera_basis.json: what each expression does to the tracked landmarks.

  .venv/bin/python scripts/make_camera_basis.py [--more-heads] [--photo-heads [--default-weight W]]
      [--out FILE] [--save-features NPZ]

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
its features to the drawn weights (`expression.CORRECTED`: the corrugator's pull, which the frown
and anger share, as the larger of their two weights). None of these is the round trip's
script, which stays for measuring. About 5,000 frames: several minutes.

With `--more-heads` the correction is learned on other heads too (never
the round trip's head fitted to the test photo, which stays held out): the
default head bent to other proportions (`varied_shape`: face width and
height, mouth width and height, brows; `varied_texture`: another skin tone),
and heads fitted to a render of such a head (`fitted_to_render`, the photo
fit's own path: its painted brows and lips, its hair). Measured and not
kept (round trip p95, default / fitted head): the default head got worse
(surprise 0.144 -> 0.171, sadness 0.122 -> 0.173, anger 0.223 -> 0.274) and
the fitted one no better (smile 0.488 -> 0.532, surprise 0.362 -> 0.330,
sadness 0.377 -> 0.442). With the caller's proportions as features too
(mouth width, brow height, nose to mouth and mouth to chin from the
calibrated neutral, in eye distances, times each weight; the default head
weighed three times) the fitted head's smile went 0.488 -> 0.373 and
surprise 0.362 -> 0.282, but sadness 0.377 -> 0.403, anger stayed 0.800,
and the default head lost (surprise 0.144 -> 0.153, sadness 0.122 -> 0.151,
anger 0.223 -> 0.243). The file is the default head's. About 13,000
frames: half an hour.

With `--photo-heads` the correction is learned on heads fitted to real
photos too, whose skin is blurry and low in contrast as the test photo's is
and as a caller's camera sees it: one frame of each of five GRID talkers of
tests/data/real_face (`PHOTO_HEADS`: bbaf2n, brbk7n, lbbc2a, sbia1a, swiz3n;
the frame with the lips closest and the eyes open, `closed_lips_frame`),
fitted by the photo fit (`fitted_to_frame`), two seeded sequences each, the
default head's frames weighing `--default-weight` each (3). That is a leak
for `tests/test_real_face.py`, which tracks the same clips (one frame of each
of those five talkers is in the training). About 10,400 frames: 11 minutes.
Measured and not kept (round trip p95; the default head's weight 3, and 1,
10 and 30 refitted on the same frames' features, `--save-features`; the
round trip's figures are the same run after run; `tests/test_real_face.py`
and `tests/test_camera.py` passed at weights 3 and 10):

    head       weight  smile  surprise  frown  sadness  anger
    default    before  0.124  0.144     0.133  0.119    0.093
               1       0.134  0.166     0.191  0.235    0.188
               3       0.112  0.157     0.163  0.186    0.151
               10      0.106  0.146     0.150  0.147    0.106
               30      0.109  0.141     0.139  0.123    0.095
    astronaut  before  0.373  0.327     0.800  0.316    0.800
               1       0.205  0.298     0.800  0.419    0.800
               3       0.218  0.295     0.800  0.384    0.800
               10      0.266  0.301     0.800  0.386    0.800
               30      0.305  0.310     0.800  0.382    0.800

The fitted head's smile and surprise are read better, its sadness worse
(a frown is read as sadness, 0.25 -> 0.41 of it at weight 3) and its frown
and anger not at all better (found peaks 0.31 and 0.22, were 0.35 and
0.21); the default head stays within 0.15 only from weight 10, and then
the fitted head gains on two expressions. The astronaut's brows are not the
talkers': on the five training talkers the correction learned on the default
head alone already reads the corrugator at 0.58 to 0.85 of the drawn pull,
and on the five other talkers (held out, fitted as the five are) the round
trip's anger p95 went 0.45 to 0.80 -> 0.18 to 0.80 at weight 1 (pwij3p
0.727 -> 0.182, id2_vcd_swwp2s 0.800 -> 0.309, lwbsza 0.800 -> 0.378,
lbax4n 0.800 as before), the smile 0.34 to 0.59 -> 0.21 to 0.38 and the
surprise 0.10 to 0.25 -> 0.09 to 0.22, their sadness worse as the
astronaut's (0.23 to 0.40 -> 0.27 to 0.46), while the astronaut's anger
stayed 0.800 at every weight.

Rerun it when the face model or the tracker changes; `tests/test_camera.py`
checks the file is current enough to find a smile as a smile.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

import numpy as np

from lipsynch.client.camera.expression import (
    ANGER_SHARE,
    BASIS_FILE,
    CORRECTED,
    CORRUGATOR,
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
from lipsynch.client.face import FaceRenderer, model_file
from lipsynch.client.face.fit import compose_atlas, fit_photo
from lipsynch.client.face.model import FaceModel
from lipsynch.client.face.photo import OwnFace
from lipsynch.client.face.shape import PARTING_POINTS, generic_points
from lipsynch.client.measurement.real_face import fitted_to_frame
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
#: `--more-heads`: (head seed, sequence seeds) of the bent default heads, and (head seed, the smile
#: the photo was taken with, sequence seeds) of the heads fitted to a render of one.
VARIED_HEADS = ((0, (10, 11)), (1, (12, 13)), (2, (14, 15)), (3, (16, 17)))
FITTED_HEADS = ((4, 0.5, (20, 21)), (5, 0.0, (22, 23)), (6, 0.3, (24, 25)))
#: `--photo-heads`: (GRID talker, sequence seeds) of the heads fitted to one frame of a real talker.
REAL_FACES = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_face"
PHOTO_HEADS = (
    ("bbaf2n", (30, 31)),
    ("brbk7n", (32, 33)),
    ("lbbc2a", (34, 35)),
    ("sbia1a", (36, 37)),
    ("swiz3n", (38, 39)),
)
#: `--photo-heads`: the default head's frames weigh this much each (the others one), unless
#: `--default-weight` says otherwise.
DEFAULT_WEIGHT = 3.0
SKIN_TONES = (
    (0.86, 0.68, 0.58),
    (0.76, 0.57, 0.45),
    (0.55, 0.38, 0.28),
    (0.93, 0.78, 0.70),
    (0.68, 0.50, 0.40),
)
HAIR_TONES = (
    (0.15, 0.10, 0.07),
    (0.55, 0.42, 0.25),
    (0.75, 0.62, 0.40),
    (0.30, 0.20, 0.12),
    (0.08, 0.07, 0.07),
)


def varied_shape(seed: int) -> np.ndarray:
    """The default head's warp points bent to other proportions (about a fitted face's range)."""
    rng = np.random.default_rng(1000 + seed)
    g = np.array(generic_points(), np.float64)
    out = g.copy()
    sx, sy = rng.uniform(0.92, 1.10), rng.uniform(0.94, 1.06)
    out[:, 0] *= sx
    out[:, 1] *= sy
    mouth = g[-len(PARTING_POINTS) :].mean(axis=0)
    near = np.exp(-((g - mouth) ** 2).sum(axis=1) / (2 * 0.18**2))
    wide, lower = rng.uniform(0.9, 1.22), rng.uniform(-0.04, 0.04)
    out[:, 0] += near * (wide - 1) * (g[:, 0] - mouth[0]) * sx
    out[:, 1] += near * lower
    top = g[:, 1] < np.quantile(g[:, 1], 0.25)  # the brows and above
    out[top, 1] += rng.uniform(-0.035, 0.035)
    return out.astype(np.float32)


def varied_texture(seed: int) -> np.ndarray:
    """The painted atlas in another skin and hair tone."""
    rng = random.Random(2000 + seed)
    return compose_atlas(
        rng.choice(SKIN_TONES), rng.choice(HAIR_TONES), (0, 0, 2, 2), np.zeros((2, 2, 4), np.uint8)
    )


def fitted_to_render(seed: int, smile: float) -> OwnFace:
    """A head fitted, as a caller's photo is, to a render of a bent head (smiling by `smile`)."""
    with FaceRenderer(
        640, 480, model=FaceModel(varied_shape(seed)), texture=varied_texture(seed)
    ) as renderer:
        photo = renderer.render(full_pose(expression_pose("smile", smile)))
    fit = fit_photo(np.ascontiguousarray(photo[40:440, 160:480]), what="a render")
    return OwnFace.from_bytes(model_file.encode(fit))


Head = tuple[str, FaceModel | None, np.ndarray | None, tuple[int, ...], float]


def training_heads(more: bool, photos: bool = False, default_weight: float | None = None) -> list[Head]:
    """(name, model, texture, sequence seeds, weight of each frame) of the heads the correction is
    learned on."""
    if default_weight is None:
        default_weight = DEFAULT_WEIGHT if photos else 1.0
    heads: list[Head] = [("default", None, None, tuple(range(SEQUENCES)), default_weight)]
    if more:
        heads += [
            (f"bent {h}", FaceModel(varied_shape(h)), varied_texture(h), seeds, 1.0)
            for h, seeds in VARIED_HEADS
        ]
        for h, smile, seeds in FITTED_HEADS:
            face = fitted_to_render(h, smile)
            heads.append((f"fitted to bent {h}", face.model(), face.texture(), seeds, 1.0))
    if photos:
        for talker, seeds in PHOTO_HEADS:
            face = fitted_to_frame(REAL_FACES / f"{talker}.mp4")
            heads.append((f"fitted to {talker}", face.model(), face.texture(), seeds, 1.0))
    return heads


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


def correction_targets(weights: dict[str, float]) -> list[float]:
    """What the correction is fitted to find: the drawn weights of `CORRECTED`, the corrugator's pull
    being the larger of the frown's and anger's (each pulls it fully)."""
    drawn = {**weights, CORRUGATOR: max(weights["frown"], weights["anger"])}
    return [drawn[c] for c in CORRECTED]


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


def fit_correction(heads: list[Head], basis: Basis, save: Path | None = None) -> np.ndarray:
    rows, targets, alone, weight, head_of = [], [], [], [], []
    began = time.monotonic()
    for name, model, texture, seeds, head_weight in heads:
        with FaceRenderer(640, 480, model=model, texture=texture) as renderer:
            for seed in seeds:
                weights, poses = sequence(seed)
                estimator = _Features(basis)
                with FaceTracker() as tracker:  # a fresh video-mode graph, as a call's camera starts
                    for k, (w, pose) in enumerate(zip(weights, poses, strict=True)):
                        estimator.update(k / FPS, tracker.track(renderer.render(pose)).points)
                        if k / FPS in estimator.kept:
                            rows.append(estimator.kept[k / FPS])
                            targets.append(correction_targets(w))
                            alone.append(brows_alone(w) if seed % 2 == 0 else "")  # even: no speech
                            weight.append(head_weight)
                            head_of.append(name)
                print(
                    f"{name}, sequence {seed}: {len(weights)} frames, {len(rows)} features so far, "
                    f"{time.monotonic() - began:.0f} s",
                    flush=True,
                )
    x, y, wt = np.array(rows), np.array(targets), np.array(weight)
    if save is not None:
        np.savez_compressed(save, x=x, y=y, weight=wt, alone=np.array(alone), head=np.array(head_of))
    constant = x.shape[1] - 10  # `correction_features`' constant term
    scale = x.std(axis=0)
    scale[scale == 0] = 1.0
    scale[constant] = 1.0
    xs = x / scale
    penalty = RIDGE * wt.sum() * np.eye(x.shape[1])
    penalty[constant, constant] = 0.0
    m = np.linalg.solve((xs * wt[:, None]).T @ xs + penalty, (xs * wt[:, None]).T @ y) / scale[:, None]
    err = np.abs(np.clip(x @ m, 0, 1) - y)
    heads_of = np.array(head_of)
    for name in dict.fromkeys(head_of):
        means = ", ".join(
            f"{n} {e:.3f}" for n, e in zip(CORRECTED, err[heads_of == name].mean(axis=0), strict=True)
        )
        print(f"fitted, {name}, |found - drawn| mean: {means}")
    print_anger_share(np.clip(x @ m, 0, 1), np.array(alone))
    return np.asarray(m)


def brows_alone(weights: dict[str, float]) -> str:
    """The frown or anger when it is the one expression drawn (past 0.4, the blink aside), else none."""
    drawn = [n for n in EXPRESSIONS if n != "blink" and weights[n] > 0]
    return drawn[0] if len(drawn) == 1 and drawn[0] in ("frown", "anger") and weights[drawn[0]] > 0.4 else ""


def print_anger_share(found: np.ndarray, alone: np.ndarray) -> None:
    """Anger's read over the corrugator's on the frames without speech drawn with a frown alone or
    anger alone (`brows_alone`), the figures `expression.ANGER_SHARE` is chosen by."""
    col = {name: k for k, name in enumerate(CORRECTED)}
    ratio = found[:, col["anger"]] / np.maximum(found[:, col[CORRUGATOR]], 1e-6)
    for name, quantiles in (("frown", (0.5, 0.9, 0.95)), ("anger", (0.5, 0.1, 0.05))):
        if (alone == name).any():
            at = ", ".join(f"{q:.0%} {np.quantile(ratio[alone == name], q):.2f}" for q in quantiles)
            print(f"anger / corrugator read, {name} alone drawn ({(alone == name).sum()} frames): {at}")
    print(f"ANGER_SHARE {ANGER_SHARE}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--more-heads", action="store_true", help="learn the correction on other heads too")
    parser.add_argument(
        "--photo-heads",
        action="store_true",
        help="and on heads fitted to frames of real talkers (PHOTO_HEADS)",
    )
    parser.add_argument(
        "--default-weight",
        type=float,
        metavar="W",
        help=f"the default head's frames' weight (with --photo-heads {DEFAULT_WEIGHT}, else 1)",
    )
    parser.add_argument(
        "--out", type=Path, default=BASIS_FILE, help="where to write the file (default: %(default)s)"
    )
    parser.add_argument(
        "--save-features",
        type=Path,
        metavar="NPZ",
        help="also write the training's features and targets here",
    )
    args = parser.parse_args(argv)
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
    correction = fit_correction(
        training_heads(args.more_heads, args.photo_heads, args.default_weight), basis, args.save_features
    )
    out["displacements"] = displacements
    out["canonical"] = [[round(float(v), 3) for v in p] for p in neutral]
    out["correction"] = [[float(f"{v:.6g}") for v in row] for row in correction]
    args.out.write_text(json.dumps(out) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
