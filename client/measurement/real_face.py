"""Real talkers through the camera: recordings read as a call's camera reads them, and what it sends.

A clip is decoded by PyAV, thinned to the camera's `MAX_FPS` as `CameraSource` thins a recording,
tracked by a fresh video-mode face mesh and read by one estimator that calibrates on its first
1.5 s, as a call's camera starts. What the sender then sends (`CameraExpressions`) is what a viewer
would see: its blinks, and its expression onsets (an expression reaching the onset level, which on
a talker with a straight face is speech read as an expression). Used by `tests/test_real_face.py`
(hand-marked blinks and a nod) and `scripts/bench_real_face.py` (false onsets).

And heads fitted to a real talker's frame (`fitted_to_frame`), as a caller's own face is fitted to
a photo: other faces than the default head for the round trip on our own face
(`scripts/bench_camera.py --real-face-heads`) and for `scripts/make_camera_basis.py --photo-heads`.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from lipsynch.client.camera.envelopes import CODES, CameraExpressions
from lipsynch.client.camera.expression import ExpressionEstimator, Reading
from lipsynch.client.face.photo import OwnFace

#: A nod is found when the head's pitch has moved this far from where it was just before.
NOD_DEGREES = 2.0


def track(path: Path, estimator: ExpressionEstimator | None = None) -> list[Reading]:
    """The readings of a recording, frames thinned to the call's rate as `CameraSource` thins them."""
    from lipsynch.client.camera import tracker as camera_tracker
    from lipsynch.client.camera.frames import FrameSpec, read_frames
    from lipsynch.client.camera.source import MAX_FPS

    estimator = estimator or ExpressionEstimator()
    readings: list[Reading] = []
    last: float | None = None
    with camera_tracker.FaceTracker() as tracker:  # a fresh video-mode graph, as a call's camera starts
        for t, rgb in read_frames(FrameSpec(video=path)):
            if last is not None and t < last + 1.0 / MAX_FPS - 0.005:
                continue
            last = t
            readings.append(estimator.update(t, tracker.track(rgb).points))
    return readings


def sent_blinks(readings: list[Reading]) -> list[float]:
    """When the sender's envelopes send a blink for these readings."""
    return [u.t for u in CameraExpressions().update(readings) if u.blink]


def sent_onsets(readings: list[Reading]) -> list[tuple[float, str]]:
    """(time, estimate) of every expression onset the sender's envelopes send for these readings."""
    names = {code: name for name, code in CODES.items()}
    return [
        (u.t, names[code])
        for u in CameraExpressions().update(readings)
        for code, _, onset in u.channels
        if onset
    ]


def onset_counts(readings: list[Reading]) -> Counter[str]:
    return Counter(name for _, name in sent_onsets(readings))


def nod_found(readings: list[Reading], t: float, until: float, tolerance: float) -> float | None:
    """The first time near `t` the pitch (as the call sends it) has moved `NOD_DEGREES` from before,
    if it then stays at least half that far until the head goes back (`until`)."""
    before = [r.pose.pitch for r in readings if r.pose is not None and t - 0.5 <= r.t <= t - tolerance]
    if not before:
        return None
    level = float(np.median(before))
    moved = [(r.t, abs(r.pose.pitch - level)) for r in readings if r.pose is not None]
    found = next((rt for rt, d in moved if abs(rt - t) <= tolerance and d >= NOD_DEGREES), None)
    if found is None or any(d < NOD_DEGREES / 2 for rt, d in moved if found <= rt <= until - tolerance):
        return None
    return found


def closed_lips_frame(clip: Path) -> tuple[int, np.ndarray]:
    """(index, RGB) of the clip's frame with the lips closest, among those with the eyes open (at
    least 0.85 of the clip's median opening: no blink, no lowered lids)."""
    import av

    from lipsynch.client.face import landmarks

    with av.open(str(clip)) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    looks = []
    for k, frame in enumerate(frames):
        pts = landmarks.detect(frame, what=f"{clip.name} frame {k}")
        right, left = landmarks.eye_centres(pts)
        eyes = float(np.linalg.norm(left - right))
        lids = (np.linalg.norm(pts[159] - pts[145]) + np.linalg.norm(pts[386] - pts[374])) / eyes
        looks.append((float(np.linalg.norm(pts[13] - pts[14])) / eyes, float(lids), k))
    median_lids = float(np.median([lids for _, lids, _ in looks]))
    _, _, k = min(look for look in looks if look[1] >= 0.85 * median_lids)
    return k, frames[k]


def fitted_to_frame(clip: Path) -> OwnFace:
    """A head fitted, by the photo fit, to one frame of a real talker's clip (`closed_lips_frame`)."""
    from lipsynch.client.face import model_file
    from lipsynch.client.face.fit import fit_photo

    k, frame = closed_lips_frame(clip)
    print(f"{clip.stem}: fitted to frame {k}", flush=True)
    fit = fit_photo(np.ascontiguousarray(frame), what=f"{clip.name} frame {k}")
    return OwnFace.from_bytes(model_file.encode(fit))
