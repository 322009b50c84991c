"""Expression weights from face landmarks, against the caller's own neutral face (sans I/O).

Each frame's landmarks are aligned onto the caller's neutral face (a
similarity fit on points expressions hardly move, `pose.RIGID_POINTS`), so
the head's turn, distance and position drop out; what is left is how the
brows, eyelids and mouth moved, in eye distances. That displacement is
explained as a sum of the displacements each expression makes on the default
head at full intensity (`camera_basis.json`, measured by the same tracker on
our own renders by `scripts/make_camera_basis.py`), weights in [0, 1], by
bounded least squares with a little ridge, so that an expression the tracker
barely sees is not guessed at. The mouth's own motion in speech (the jaw,
rounding, the lips) has columns of its own, whose weights are thrown away:
the mouth stays the FUs', and speaking is not read as an expression. So
has what a turned head leaves after the alignment (the default head seen
12 degrees to each side, 8 up and down).

- **Correction**: the tracker's landmarks do not move as the sum of the
  columns does (a smile seen 12 degrees from the side reads two thirds of
  itself, sadness's mouth is taken for the lips', anger's for rounding), so
  the weights are read through a linear map learned on our own renders
  (`camera_basis.json`'s `correction`, fitted by `scripts/make_camera_basis.py`
  on seeded sequences of the default head: expressions, blinks, speech and
  turns at random, tracked as a call tracks): from every column's weight,
  the displacement itself, the weights times the head's yaw and pitch, and
  the pose, to each expression's weight but the frown's, and to the
  corrugator's pull that the frown and anger share (`CORRECTED`), clipped to
  [0, 1].
- **Frown or anger** (`split_brows`): the two gather the brows alike, anger
  adds the upper lip, so the landmarks tell well how far the brows are
  gathered (the corrugator) but not whose; read apart, each took a share of
  the other (a drawn frown of 0.8 read 0.5 and anger 0.3 beside it). The
  corrugator goes to anger as far as the anger read is of it
  (`ANGER_SHARE`), the rest to the frown.

- **Calibration**: the neutral face is the per-coordinate median over the
  first `calibration_s` seconds of frames with a face; the mouth's and
  chin's, over those with the lips closed (`CLOSED_GAP`; where too few
  are, the fifth with the lips closest, `CLOSED_SHARE`): a caller who
  speaks from the start would otherwise have a half-open neutral mouth,
  and a closed one read as smiling and sad. Until then every
  weight is 0 but the blink's, read against the median of the frames so
  far from the `PROVISIONAL_FRAMES`th on: eyes are open in most frames from
  the first, and a blink in the first 1.5 s is a blink (half the blinks of
  the GRID clips in tests/data/real_face were there). The head's pose in
  the first `PROVISIONAL_FRAMES` frames (each angle's median) is taken for
  level, facing the screen (not re-taken every frame of the 1.5 s: a head
  that moved meanwhile read as going back to level while it stayed where it
  went): a face's proportions other than the default head's read as a
  pitch (a head fitted to a photo read 7 degrees up), its asymmetry as a
  yaw and a roll (heads fitted to GRID talkers' frames read up to 7 degrees
  of yaw and 2.7 of roll at rest), and a camera above or beside the screen
  sees the caller looking down or turned.
  The neutral is taken once more at `settle_s` (10 s), over the first
  calibration's frames and those since with the head facing the camera
  (`FRONTAL_DEG`): a caller who smiles as the call starts ("hello!") was
  calibrated smiling and read as sad for the rest of the call; a median
  over those frames is a smile only where the caller smiled for more than
  half of them. (Over every frame, a head turned 15 degrees for most of
  the conversation script's first ten seconds made the neutral a turned
  face's: its frown's 95th percentile 0.08 -> 0.47.)
- **Speech**: the mouth stays the FUs', and a talker's lips read as smiles,
  sadness and anger (GRID's talkers, tests/data/real_face, who never smile:
  34 onsets in 15 s). While the lips open and close (`SpeechGate`: the gap
  between them rose and fell by `SPEECH_PROMINENCE` eye distances within
  `SPEECH_WINDOW_S`, and for `SPEECH_HANG_S` after, while they settle), the expressions read
  from the mouth (`MOUTH_EXPRESSIONS`) may fall but not rise: one held
  before speaking goes on, speech does not start one. An expression's own
  lips moving once (surprise's dropped jaw) is not an open and close.
- **Smoothing**: an exponential filter that lags one frame (alpha 1/2),
  blinks unfiltered (one lasts three or four frames); weights under
  `dead_zone` read 0.
- **No face** (none, two, a black frame): no new weight; the last ones ease
  to 0 with time constant `ease_s`, so the face goes back to neutral.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .pose import RIGID_POINTS, HeadPose, head_pose, similarity

#: What the camera estimates (common/expressions' names).
EXPRESSIONS: tuple[str, ...] = ("smile", "surprise", "frown", "sadness", "anger", "blink")
#: The corrugator's pull, which the frown and anger share (the larger of the two weights).
CORRUGATOR = "corrugator"
#: What the learned correction reads. Not the frown itself: a map trained to find it reads other brows
#: as frowns (the fitted head's and GRID's talkers': frown mean 0.12 -> 0.29 on the fitted head, 3 -> 7
#: false frowns on GRID); the corrugator, split between the frown and anger (`split_brows`), does not.
CORRECTED: tuple[str, ...] = ("smile", "surprise", "sadness", "anger", "blink", CORRUGATOR)
#: Anger's weight over the corrugator's below which the brows are all a frown's, above which all
#: anger's (linear between). On the correction's training frames with no speech and one expression
#: drawn past 0.4 (`scripts/make_camera_basis.py` prints them), the ratio was 0.28 at the frowns'
#: median, 0.47 and 0.52 at their 90th and 95th percentiles, and 0.74 at anger's median, 0.60 and
#: 0.57 at its 10th and 5th.
ANGER_SHARE = (0.4, 0.6)
#: The mouth's speech motion, explained but never sent (the FUs drive the mouth).
SPEECH: tuple[str, ...] = ("jaw", "OO", "ILS", "ILI", "MENT", "LIPTUCK")
#: What a turned head leaves after the alignment (perspective, the mesh's depth): explained, never sent.
VIEW: tuple[str, ...] = ("yaw_left", "yaw_right", "pitch_up", "pitch_down")
#: The mesh points whose motion is read: brows, eyelids, mouth, chin.
FEATURE_POINTS: tuple[int, ...] = (
    70, 63, 105, 66, 107, 46, 53, 52, 65, 55, 300, 293, 334, 296, 336, 276, 283, 282, 295, 285,
    159, 145, 158, 153, 160, 144, 386, 374, 385, 380, 387, 373,
    61, 291, 0, 17, 13, 14, 37, 267, 84, 314, 40, 270, 91, 321, 78, 308,
    152,
)  # fmt: skip
BASIS_FILE = Path(__file__).with_name("camera_basis.json")
#: Frames of calibration after which a blink is read against the median of those so far.
PROVISIONAL_FRAMES = 4
#: What the mouth's evidence drives, which speech does not start (`SpeechGate`).
MOUTH_EXPRESSIONS: tuple[str, ...] = ("smile", "sadness", "anger")
#: The inner lips' mesh points (upper, lower) whose gap tells the lips open and close.
INNER_LIPS = (13, 14)
#: Speech is the lips' gap rising and falling by this much (eye distances) within the window...
SPEECH_PROMINENCE = 0.06
SPEECH_WINDOW_S = 0.5
#: ...and lasts this long after the last such open and close (a sentence's pauses, the lips settling).
SPEECH_HANG_S = 0.8
#: The mouth's and chin's feature points, whose neutral is the calibration's closed-lipped frames...
MOUTH_POINTS: tuple[int, ...] = FEATURE_POINTS[32:]
#: ...those with the lips closer than this (eye distances; closed lips read -0.003 to 0.003, a
#: talker's open ones 0.05-0.15), or where too few are, this share of them with the lips closest
#: (at least 3).
CLOSED_GAP = 0.02
CLOSED_SHARE = 0.2
#: After the first calibration, only frames with the head within this of level (yaw and pitch,
#: degrees) go into the neutral taken again at `settle_s`.
FRONTAL_DEG = 4.0


@dataclass(frozen=True)
class Basis:
    """Each column's displacement of `FEATURE_POINTS` (x, y; eye distances) at full intensity."""

    columns: tuple[str, ...]
    matrix: np.ndarray  # (2 * len(FEATURE_POINTS), len(columns))
    #: the default head's landmarks on its frontal render: the canonical face of `pose`
    canonical: np.ndarray  # (468, 3)
    #: `correction_features` -> the weights of `CORRECTED` (None: the solve's own weights)
    correction: np.ndarray | None = None  # (features, len(CORRECTED))


@lru_cache(maxsize=1)
def default_basis() -> Basis:
    data = json.loads(BASIS_FILE.read_text())
    columns = tuple(data["columns"])
    matrix = np.array([data["displacements"][c] for c in columns], np.float64).T
    correction = np.array(data["correction"], np.float64) if "correction" in data else None
    return Basis(columns, matrix, np.array(data["canonical"], np.float64), correction)


def correction_features(weights: np.ndarray, moved: np.ndarray, pose: HeadPose) -> np.ndarray:
    """What the learned correction reads: every column's weight, the displacement, the weights
    times |yaw| and |pitch| (tens of degrees), and the pose's own terms (a constant first)."""
    y, p, r = pose.yaw / 10.0, pose.pitch / 10.0, pose.roll / 10.0
    terms = np.array([1.0, y, p, r, y * y, p * p, y * p, abs(y), abs(p), abs(r)])
    return np.concatenate([weights, moved, weights * abs(y), weights * abs(p), terms])


def split_brows(anger: float, corrugator: float) -> tuple[float, float]:
    """(frown, anger) from the corrugator's pull and the anger read, by `ANGER_SHARE`: the brows the
    two share go to one or the other, not half to each."""
    lo, hi = ANGER_SHARE
    share = min(max((anger / max(corrugator, 1e-6) - lo) / (hi - lo), 0.0), 1.0)
    return corrugator * (1.0 - share), corrugator * share


def eye_distance(points: np.ndarray) -> float:
    return float(np.linalg.norm(points[263, :2] - points[33, :2]))


def displacement(points: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """How `FEATURE_POINTS` moved from `neutral`, in the neutral face's frame and eye distances."""
    idx = list(RIGID_POINTS)
    scale, rot, shift = similarity(points[idx], neutral[idx])
    aligned = scale * points @ rot.T + shift
    feat = list(FEATURE_POINTS)
    moved: np.ndarray = (aligned[feat, :2] - neutral[feat, :2]) / max(eye_distance(neutral), 1e-6)
    return moved.reshape(-1)


def bounded_ridge(
    a: np.ndarray, b: np.ndarray, ridge: float, upper: float = 1.0, sweeps: int = 40
) -> np.ndarray:
    """argmin |a w - b|^2 + ridge |w|^2 with 0 <= w <= upper, by coordinate descent (small sizes)."""
    gram = a.T @ a + ridge * np.eye(a.shape[1])
    rhs = a.T @ b
    w = np.zeros(a.shape[1])
    for _ in range(sweeps):
        for k in range(len(w)):
            rest = rhs[k] - gram[k] @ w + gram[k, k] * w[k]
            w[k] = min(max(rest / gram[k, k], 0.0), upper)
    return w


def median_pose(poses: Sequence[HeadPose]) -> HeadPose:
    """Each angle's median over `poses`."""
    return HeadPose(*(float(np.median([getattr(p, a) for p in poses])) for a in ("yaw", "pitch", "roll")))


def neutral_face(frames: np.ndarray) -> np.ndarray:
    """The per-coordinate median of aligned frames; the mouth's and chin's over those with the lips
    closed (`CLOSED_GAP`), or where fewer than `CLOSED_SHARE` of them are, over that share with the
    lips closest (at least 3): the mouth at rest is closed. (Not the closest share always: a smile
    presses the lips a little closer than a straight face, and ten seconds that began with a smile
    took the smile's mouth for the neutral one.)"""
    neutral: np.ndarray = np.median(frames, axis=0)
    gaps = np.array([lip_gap(f) for f in frames])
    share = max(3, round(CLOSED_SHARE * len(frames)))
    closed = np.flatnonzero(gaps < CLOSED_GAP)
    if len(closed) < share:
        closed = np.argsort(gaps, kind="stable")[:share]
    mouth = list(MOUTH_POINTS)
    neutral[mouth] = np.median(frames[closed][:, mouth], axis=0)
    return neutral


def lip_gap(points: np.ndarray) -> float:
    """How far the inner lips are apart (eye distances; about 0 closed)."""
    upper, lower = INNER_LIPS
    return float(points[lower, 1] - points[upper, 1]) / max(eye_distance(points), 1e-6)


class SpeechGate:
    """Whether the lips are speaking: their gap, over the last `window` s, peaked `prominence` above
    both its first and its latest value (an open and close, not one opening or one closing), within
    `hang` s of now."""

    def __init__(
        self,
        prominence: float = SPEECH_PROMINENCE,
        window: float = SPEECH_WINDOW_S,
        hang: float = SPEECH_HANG_S,
    ) -> None:
        self.prominence = prominence
        self.window = window
        self.hang = hang
        self._gaps: list[tuple[float, float]] = []
        self._until: float | None = None

    def update(self, t: float, points: np.ndarray | None) -> bool:
        if points is not None:
            gap = lip_gap(points)
            self._gaps = [(s, g) for s, g in self._gaps if s > t - self.window - 1e-9] + [(t, gap)]
            peak = max(g for _, g in self._gaps)
            if min(peak - self._gaps[0][1], peak - gap) > self.prominence:
                self._until = t + self.hang
        return self._until is not None and t <= self._until


@dataclass(frozen=True)
class Reading:
    """The estimate for one frame at media time `t`: weights in [0, 1], the pose when a face was seen."""

    t: float
    weights: Mapping[str, float]
    pose: HeadPose | None
    face: bool


class ExpressionEstimator:
    """Frames' landmarks (or None: no usable face) in, smoothed expression weights out."""

    def __init__(
        self,
        basis: Basis | None = None,
        calibration_s: float = 1.5,
        settle_s: float = 10.0,
        ridge: float = 2e-4,
        alpha: float = 0.5,
        dead_zone: float = 0.15,
        ease_s: float = 0.15,
    ) -> None:
        self.basis = basis or default_basis()
        self.calibration_s = calibration_s
        self.settle_s = settle_s
        #: the neutral is the one taken at `settle_s` (no more frames are kept for it)
        self.settled = False
        self.ridge = ridge
        self.alpha = alpha
        self.dead_zone = dead_zone
        self.ease_s = ease_s
        self.neutral: np.ndarray | None = None
        self._calibrating: list[np.ndarray] = []
        self._first_poses: list[HeadPose] = []
        #: the head's pose against the default head's while calibrating, taken for level
        self.level = HeadPose(0.0, 0.0, 0.0)
        self._calibration_start: float | None = None
        self._smooth = dict.fromkeys(EXPRESSIONS, 0.0)
        self._last_t: float | None = None
        self._cols = [self.basis.columns.index(c) for c in EXPRESSIONS]
        self.speech = SpeechGate()
        self.frames = 0
        self.faces = 0

    def _calibrate(self, t: float, points: np.ndarray, pose: HeadPose) -> None:
        """Keep the frame, aligned onto the first; the neutral from them at `calibration_s`, and again
        at `settle_s` from them and the frames since with the head facing the camera (`FRONTAL_DEG`:
        a turned head's landmarks, aligned, are not a frontal face's)."""
        if self._calibration_start is None:
            self._calibration_start = t
        elapsed = t - self._calibration_start
        if self.neutral is not None and max(abs(pose.yaw), abs(pose.pitch)) > FRONTAL_DEG:
            return
        ref = self._calibrating[0] if self._calibrating else points
        idx = list(RIGID_POINTS)
        scale, rot, shift = similarity(points[idx], ref[idx])
        self._calibrating.append(scale * points @ rot.T + shift)
        if self.neutral is None and elapsed >= self.calibration_s and len(self._calibrating) >= 3:
            self.neutral = neutral_face(np.stack(self._calibrating))
        elif self.neutral is not None and elapsed >= self.settle_s:
            self.neutral = neutral_face(np.stack(self._calibrating))
            self._calibrating = []
            self.settled = True

    def solve(self, points: np.ndarray, neutral: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every column's weight for one frame against the calibrated neutral face (or `neutral`),
        and the displacement they explain."""
        neutral = self.neutral if neutral is None else neutral
        assert neutral is not None
        moved = displacement(points, neutral)
        return bounded_ridge(self.basis.matrix, moved, self.ridge), moved

    def raw_weights(self, points: np.ndarray, pose: HeadPose) -> dict[str, float]:
        """The unsmoothed weights of one frame (`pose`: its head, level as calibrated)."""
        return self._weights(points, pose, None)

    def _weights(self, points: np.ndarray, pose: HeadPose, neutral: np.ndarray | None) -> dict[str, float]:
        w, moved = self.solve(points, neutral)
        out = {name: float(w[k]) for name, k in zip(EXPRESSIONS, self._cols, strict=True)}
        if self.basis.correction is not None:
            found = correction_features(w, moved, pose) @ self.basis.correction
            read = {name: min(max(float(v), 0.0), 1.0) for name, v in zip(CORRECTED, found, strict=True)}
            out["frown"], out["anger"] = split_brows(read.pop("anger"), read.pop(CORRUGATOR))
            out.update(read)
        return out

    def update(self, t: float, points: np.ndarray | None) -> Reading:
        """The reading for a frame at media time `t` (frames in time order)."""
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        self.frames += 1
        speaking = self.speech.update(t, points)
        before = dict(self._smooth)
        pose = None
        if points is not None:
            self.faces += 1
            measured = head_pose(points, self.basis.canonical)
            if self.neutral is None and len(self._first_poses) < PROVISIONAL_FRAMES:
                self._first_poses.append(measured)  # the head's level from its first frames
                self.level = median_pose(self._first_poses)
            level = self.level
            pose = HeadPose(
                measured.yaw - level.yaw, measured.pitch - level.pitch, measured.roll - level.roll
            )
            if not self.settled:
                self._calibrate(t, points, pose)
        if points is None or self.neutral is None:
            fade = math.exp(-dt / self.ease_s) if self.ease_s > 0 else 0.0
            for name in EXPRESSIONS:
                self._smooth[name] *= fade
            if points is not None and len(self._calibrating) >= PROVISIONAL_FRAMES:
                assert pose is not None
                so_far = np.median(self._calibrating, axis=0)
                self._smooth["blink"] = self._weights(points, pose, so_far)["blink"]
        else:
            assert pose is not None
            raw = self.raw_weights(points, pose)
            for name in EXPRESSIONS:
                a = 1.0 if name == "blink" else self.alpha
                self._smooth[name] += a * (raw[name] - self._smooth[name])
            if speaking:  # the mouth's expressions may fall but not rise while the lips speak
                for name in MOUTH_EXPRESSIONS:
                    self._smooth[name] = min(self._smooth[name], before[name])
        out = {n: (0.0 if v < self.dead_zone else min(v, 1.0)) for n, v in self._smooth.items()}
        return Reading(t, out, pose, points is not None)


def weights_table(readings: Sequence[Reading]) -> np.ndarray:
    """(frames, expressions) weights of a run of readings."""
    return np.array([[r.weights[n] for n in EXPRESSIONS] for r in readings], np.float64)
