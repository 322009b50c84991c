"""The camera's round trip on our own face: draw known expressions and head poses, track, compare.

The script (`camera_script.json`, 240 frames) draws the default head with
expressions one after another (blinks among them) while the head turns, and
the camera's tracker and estimator read every frame as a call would (video
mode, calibrated on the first 1.6 s). The renderer turns the head by the
script's yaw, pitch and roll (`common.head_pose`'s axes, about the neck).

Figures: per expression the mean and 95th percentile of |found - drawn|
over the frames after calibration, and where each drawn alone is read
(`confusion`); yaw and pitch the same in degrees; blink
recall, a drawn blink being found when the blink weight passes the sender's
`BLINK_THRESHOLD` within 0.1 s of its peak (and the found blinks with no
drawn one near). And per muscle the same for the face a viewer is shown
(`SHOWN_MUSCLES`, the weights combined by the max rule, drawn and found): the
frown and anger pull the same corrugator, so a frown read as anger's brows
is a wrong weight but the right brows. The head is the default one, or one
fitted to a photo (`--photo` of `scripts/bench_camera.py`), whose
proportions the basis, measured on the default head, does not know.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsynch.client.call.expression_sources import load_expression_script
from lipsynch.client.camera.envelopes import BLINK_THRESHOLD
from lipsynch.client.camera.expression import EXPRESSIONS, ExpressionEstimator, Reading
from lipsynch.client.camera.tracker import FaceTracker
from lipsynch.client.face import FaceRenderer
from lipsynch.client.face.photo import OwnFace, face_from_photo
from lipsynch.common.events import ExpressionEvent
from lipsynch.common.expressions import combine, expression_pose
from lipsynch.common.head_pose import HEAD_PITCH, HEAD_ROLL, HEAD_YAW
from lipsynch.common.muscles import full_pose

SCRIPT = Path(__file__).with_name("camera_script.json")
#: The expressions' muscles whose pull a viewer sees (the jaw and the blink are compared elsewhere).
SHOWN_MUSCLES: tuple[str, ...] = ("CORR", "FRONT_IN", "FRONT_LAT", "DAO", "ZMJ", "RIS", "LLS", "OO")


@dataclass(frozen=True)
class Drawn:
    t: float
    weights: dict[str, float]
    yaw: float
    pitch: float
    roll: float


def _head(keys: list[dict[str, float]], t: float) -> tuple[float, float, float]:
    """The scripted head at `t` (smoothstep between keys, as `HeadScript`)."""
    axes = ("yaw", "pitch", "roll")
    for a, b in zip(keys, keys[1:], strict=False):
        if a["t"] <= t < b["t"]:
            x = (t - a["t"]) / (b["t"] - a["t"])
            w = x * x * (3 - 2 * x)
            yaw, pitch, roll = (a.get(k, 0.0) + (b.get(k, 0.0) - a.get(k, 0.0)) * w for k in axes)
            return yaw, pitch, roll
    last = keys[-1] if t >= keys[-1]["t"] else keys[0]
    return last.get("yaw", 0.0), last.get("pitch", 0.0), last.get("roll", 0.0)


def _intensity(event: ExpressionEvent, t: float) -> float:
    return event.intensity_at(t) if event.start <= t <= event.end else 0.0


def drawn_frames(script: Path = SCRIPT) -> list[Drawn]:
    spec = json.loads(script.read_text())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "expressions.json"
        path.write_text(json.dumps(spec["expressions"]))
        events = load_expression_script(path)
    fps, n = float(spec["fps"]), int(round(spec["seconds"] * spec["fps"]))
    out = []
    for k in range(n):
        t = k / fps
        weights = dict.fromkeys(EXPRESSIONS, 0.0)
        for event in events:
            weights[event.name] = max(weights[event.name], _intensity(event, t))
        yaw, pitch, roll = _head(spec["head"], t)
        out.append(Drawn(t, weights, yaw, pitch, roll))
    return out


def render(
    drawn: list[Drawn], width: int = 640, height: int = 480, face: OwnFace | None = None
) -> list[np.ndarray]:
    frames = []
    model, texture = (face.model(), face.texture()) if face is not None else (None, None)
    with FaceRenderer(width, height, model=model, texture=texture) as renderer:
        for d in drawn:
            pose = full_pose(combine({}, [expression_pose(n, v) for n, v in d.weights.items() if v > 0]))
            pose.update({HEAD_YAW: d.yaw, HEAD_PITCH: d.pitch, HEAD_ROLL: d.roll})
            frames.append(renderer.render(pose))
    return frames


def track(frames: list[np.ndarray], fps: float) -> tuple[list[Reading], float]:
    """The readings of every frame, and the tracker's wall seconds a frame."""
    estimator = ExpressionEstimator()
    readings = []
    spent = 0.0
    with FaceTracker() as tracker:
        for k, frame in enumerate(frames):
            began = time.perf_counter()
            points = tracker.track(frame).points
            spent += time.perf_counter() - began
            readings.append(estimator.update(k / fps, points))
    return readings, spent / max(len(frames), 1)


def _blinks(times: np.ndarray, values: np.ndarray, threshold: float) -> list[float]:
    """The peak times of runs above `threshold`."""
    peaks, run = [], []
    for t, v in zip(times, values, strict=True):
        if v > threshold:
            run.append((v, t))
        elif run:
            peaks.append(max(run)[1])
            run = []
    if run:
        peaks.append(max(run)[1])
    return peaks


def _shown(weights: dict[str, float]) -> dict[str, float]:
    """The expressions' muscle pulls as a receiver combines them (the blink aside)."""
    return combine({}, [expression_pose(n, v) for n, v in weights.items() if v > 0 and n != "blink"])


def confusion(drawn: list[Drawn], readings: list[Reading], keep: list[int]) -> dict[str, dict[str, float]]:
    """Where each expression is read: over the frames drawn with it alone at 0.3 or more (the blink
    aside), the mean found weight of every expression, per unit of the drawn one."""
    names = [n for n in EXPRESSIONS if n != "blink"]
    out: dict[str, dict[str, float]] = {}
    for name in names:
        alone = [i for i in keep if drawn[i].weights[name] >= 0.3]
        alone = [i for i in alone if all(drawn[i].weights[n] == 0 for n in names if n != name)]
        if alone:
            scale = sum(drawn[i].weights[name] for i in alone)
            out[name] = {n: round(sum(readings[i].weights[n] for i in alone) / scale, 2) for n in names}
    return out


def compare(drawn: list[Drawn], readings: list[Reading], calibration_s: float = 1.6) -> dict[str, object]:
    keep = [i for i, d in enumerate(drawn) if d.t >= calibration_s]
    out: dict[str, object] = {"frames": len(drawn), "compared": len(keep)}
    found_faces = sum(r.face for r in readings)
    out["faces_found"] = found_faces
    errors: dict[str, dict[str, float]] = {}
    for name in EXPRESSIONS:
        if name == "blink":
            continue
        e = np.array([abs(readings[i].weights[name] - drawn[i].weights[name]) for i in keep])
        peak = max(drawn[i].weights[name] for i in keep)
        found_peak = max(readings[i].weights[name] for i in keep)
        errors[name] = {
            "mean": round(float(e.mean()), 3),
            "p95": round(float(np.quantile(e, 0.95)), 3),
            "max": round(float(e.max()), 3),
            "drawn_peak": round(peak, 2),
            "found_peak": round(found_peak, 2),
        }
    out["expressions"] = errors
    out["confusion"] = confusion(drawn, readings, keep)
    drawn_pull = [_shown(drawn[i].weights) for i in keep]
    found_pull = [_shown(dict(readings[i].weights)) for i in keep]
    shown: dict[str, dict[str, float]] = {}
    for muscle in SHOWN_MUSCLES:
        e = np.array(
            [
                abs(f.get(muscle, 0.0) - d.get(muscle, 0.0))
                for d, f in zip(drawn_pull, found_pull, strict=True)
            ]
        )
        shown[muscle] = {"mean": round(float(e.mean()), 3), "p95": round(float(np.quantile(e, 0.95)), 3)}
    out["shown"] = shown
    angles: dict[str, dict[str, float]] = {}
    for axis in ("yaw", "pitch", "roll"):
        e = np.array(
            [
                abs(getattr(readings[i].pose, axis) - getattr(drawn[i], axis))
                for i in keep
                if readings[i].pose is not None
            ]
        )
        angles[axis] = {
            "mean": round(float(e.mean()), 2),
            "p95": round(float(np.quantile(e, 0.95)), 2),
            "max": round(float(e.max()), 2),
        }
    out["head_deg"] = angles
    times = np.array([d.t for d in drawn])
    truth = _blinks(times, np.array([d.weights["blink"] for d in drawn]), 0.5)
    found = _blinks(times, np.array([r.weights["blink"] for r in readings]), BLINK_THRESHOLD)
    hits = sum(any(abs(f - t) <= 0.1 for f in found) for t in truth)
    false = sum(not any(abs(f - t) <= 0.1 for t in truth) for f in found)
    out["blinks"] = {
        "drawn": len(truth),
        "found": hits,
        "recall": round(hits / max(len(truth), 1), 3),
        "spurious": false,
    }
    return out


def run_roundtrip(
    script: Path = SCRIPT, photo: str | None = None, face: OwnFace | None = None
) -> dict[str, object]:
    """The figures for the default head, or for one fitted to `photo` (or `face`, already fitted)."""
    drawn = drawn_frames(script)
    fps = float(json.loads(script.read_text())["fps"])
    if photo is not None:
        face = face_from_photo(photo)
    frames = render(drawn, face=face)
    readings, per_frame = track(frames, fps)
    report = compare(drawn, readings)
    report["track_ms_per_frame"] = round(1000 * per_frame, 1)
    return report
