"""The head turns: the receiver's pose track (pure, no sleeps) and the renderer (Mesa through EGL,
and a GLFW window under Xvfb) turning the head in the direction the angles say."""

from __future__ import annotations

import numpy as np
import pytest

from lipsynch.client.face import FaceModel, FaceRenderer, FaceWindow
from lipsynch.client.media.clock import ManualClock
from lipsynch.client.receiver.core import ReceiverCore
from lipsynch.client.receiver.head_track import HeadPoseTrack
from lipsynch.client.receiver.latency import LatencyLog
from lipsynch.client.receiver.playout import ReceiverPlayout
from lipsynch.common import wire
from lipsynch.common.head_pose import EASE, EXTRAPOLATE_MAX, HEAD_KEYS, HOLD

W, H = 192, 144


# -- the pose track ------------------------------------------------------------------------------


def test_the_track_interpolates_goes_on_briefly_then_holds_and_lets_go() -> None:
    track = HeadPoseTrack()
    assert not track.active
    track.add([(1.0, 0.0, 0.0, 0.0), (1.5, 10.0, -4.0, 2.0)])
    assert track.active
    assert track.at(1.25) == pytest.approx((5.0, -2.0, 1.0))
    # past the newest sample: on at the last rate (20 deg/s of yaw) for EXTRAPOLATE_MAX, then held
    assert track.at(1.6) == pytest.approx((12.0, -4.8, 2.4))
    held = track.at(1.5 + EXTRAPOLATE_MAX)
    assert held == pytest.approx((20.0, -8.0, 4.0))
    assert track.at(1.5 + HOLD) == pytest.approx(held)
    # then back to facing the camera, smoothly
    easing = [track.at(1.5 + HOLD + EASE * k / 10)[0] for k in range(11)]
    assert all(a >= b for a, b in zip(easing, easing[1:], strict=False))
    assert easing[5] == pytest.approx(10.0) and easing[-1] == 0.0
    assert track.at(100.0) == (0.0, 0.0, 0.0)


def test_a_head_let_go_comes_back_smoothly_and_a_late_sample_counts() -> None:
    track = HeadPoseTrack()
    track.add([(0.0, 20.0, 0.0, 0.0)])
    assert track.at(3.0)[0] == 20.0  # held
    track.add([(20.0, -10.0, 0.0, 0.0)])  # after a long gap: eased into from facing the camera
    assert track.at(10.0)[0] == 0.0
    assert track.at(20.0 - EASE)[0] == pytest.approx(0.0)
    assert track.at(20.0 - EASE / 2)[0] == pytest.approx(-5.0)
    assert track.at(20.0)[0] == -10.0
    track.add([(19.0, -30.0, 0.0, 0.0)])  # came after its time was shown: counted, and used
    assert track.stats.late == 1
    assert track.at(20.0)[0] == -10.0


def test_the_shown_pose_carries_the_head_once_the_peer_sends_one() -> None:
    clock = ManualClock()
    playout = ReceiverPlayout(clock)
    assert not set(HEAD_KEYS) & set(playout.pose_at(1.0))
    playout.on_head([(1.0, 0.0, 0.0, 0.0), (2.0, 10.0, 5.0, -5.0)], arrival=0.0)
    pose = playout.pose_at(1.5)
    assert [pose[k] for k in HEAD_KEYS] == pytest.approx([5.0, 2.5, -2.5])
    assert "jaw" in pose
    core = ReceiverCore(LatencyLog(), now=clock, wall_offset=0.0)
    core.on_message(wire.parse(wire.encode(wire.HeadPose(((3.0, -8.0, 0.0, 0.0),)))), 0.0)
    assert core.stats.head_poses == 1
    assert core.pose_for(3.0)["head_yaw"] == -8.0


# -- the renderer --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def renderer() -> FaceRenderer:
    with FaceRenderer(W, H) as r:
        yield r  # type: ignore[misc]


def _lips(rgb: np.ndarray) -> tuple[float, float, float]:
    """The lips' centre (x, y pixels) and the tilt of their long axis (degrees, counter-clockwise)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    pink = {(int(y), int(x)) for y, x in zip(*np.nonzero((r - g > 55) & (r > 120) & (b > 60)), strict=True)}
    blobs: list[list[tuple[int, int]]] = []  # pink: the lips, and a little of the cheeks and ears
    while pink:
        todo, blob = [pink.pop()], []
        while todo:
            y, x = todo.pop()
            blob.append((y, x))
            for n in ((y + 1, x), (y - 1, x), (y, x + 1), (y, x - 1)):
                if n in pink:
                    pink.remove(n)
                    todo.append(n)
        blobs.append(blob)
    lips = np.array(max(blobs, key=len))
    ys, xs = lips[:, 0], lips[:, 1]
    assert len(xs) > 30
    cov = np.cov(np.vstack([xs, ys]))
    evals, evecs = np.linalg.eigh(cov)
    vx, vy = evecs[:, int(np.argmax(evals))]
    if vx < 0:
        vx, vy = -vx, -vy
    return float(xs.mean()), float(ys.mean()), float(np.degrees(np.arctan2(-vy, vx)))


def test_the_head_turns_the_way_its_angles_say(renderer: FaceRenderer) -> None:
    rest = renderer.render({"jaw": 90.0})
    zero = renderer.render({"jaw": 90.0, "head_yaw": 0.0, "head_pitch": 0.0, "head_roll": 0.0})
    assert np.array_equal(rest, zero)  # a head facing the camera is drawn exactly as before
    x0, y0, tilt0 = _lips(rest)
    right, left = (_lips(renderer.render({"head_yaw": a}))[0] for a in (25.0, -25.0))
    assert right > x0 + 10 and left < x0 - 10  # yaw +: the face turns to the viewer's right
    up, down = (_lips(renderer.render({"head_pitch": a}))[1] for a in (15.0, -15.0))
    assert up < y0 - 4 and down > y0 + 4  # pitch +: the chin up
    ccw, cw = (_lips(renderer.render({"head_roll": a}))[2] for a in (10.0, -10.0))
    assert ccw - tilt0 == pytest.approx(10.0, abs=3.0) and cw - tilt0 == pytest.approx(-10.0, abs=3.0)
    # the torso stays: the bottom rows (shoulders) barely change while the face moves
    turned = renderer.render({"head_yaw": 25.0})
    assert np.abs(turned[-12:].astype(int) - rest[-12:]).mean() < 3.0
    assert np.abs(turned[: H // 2].astype(int) - rest[: H // 2]).mean() > 8.0


def test_a_reduced_size_frame_turns_the_head_too(renderer: FaceRenderer) -> None:
    full = renderer.render({"head_yaw": -20.0, "jaw": 95.0})
    renderer.set_scale(0.5)
    try:
        small = renderer.render({"head_yaw": -20.0, "jaw": 95.0})
    finally:
        renderer.set_scale(1.0)
    assert abs(_lips(small)[0] - _lips(full)[0]) < 2.0


def test_a_window_turns_the_head_as_headless_does(display: str, renderer: FaceRenderer) -> None:
    pose = {"head_yaw": 25.0, "head_roll": -10.0, "jaw": 93.0}
    with FaceWindow(W, H, model=FaceModel()) as window:
        window.show(pose)  # the call's window sink draws this way
        shown = window.read_pixels()
    with FaceRenderer(W, H, backend="glfw") as windowed:
        drawn = windowed.render(pose)
    headless = renderer.render(pose)
    for frame in (shown, drawn):
        assert frame.shape == headless.shape
        assert np.abs(frame.astype(int) - headless.astype(int)).mean() < 2.0
