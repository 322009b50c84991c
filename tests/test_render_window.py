"""The GLFW window backend under a real X server (Xvfb), drawing with the same scene as headless."""

from __future__ import annotations

import glfw
import numpy as np
import pytest

from lipsynch.client.face import FaceModel, FaceRenderer, FaceWindow
from lipsynch.client.face.window import EXPRESSION_KEYS
from lipsynch.client.measurement.mouth_pixels import mouth_opening_px


@pytest.fixture(scope="module")
def model() -> FaceModel:
    return FaceModel()


def test_window_draws_the_face_and_reports_expression_keys(display: str, model: FaceModel) -> None:
    pressed: list[str] = []
    with FaceWindow(320, 240, model=model, on_expression=pressed.append) as window:
        positions = model.deform({"jaw": 95.0})
        img = window.draw_positions(positions, model.normals(positions), read=True)
        assert img.shape == (240, 320, 3)
        centre = img[80:160, 120:200].astype(int)
        assert (centre[..., 0] - centre[..., 2]).mean() > 30  # skin, warm, in the middle of the window
        assert mouth_opening_px(img) > 5
        # GLFW calls this callback for a key press; drive it the way GLFW does
        window._on_key(None, glfw.KEY_1, 0, glfw.PRESS, 0)
        window._on_key(None, glfw.KEY_6, 0, glfw.PRESS, 0)
        window._on_key(None, glfw.KEY_2, 0, glfw.RELEASE, 0)
        assert window.poll_expression_keys() == [EXPRESSION_KEYS[0], EXPRESSION_KEYS[5]]
        assert window.poll_expression_keys() == []
        assert pressed == ["smile", "blink"]
        assert not window.should_close
        window._on_key(None, glfw.KEY_ESCAPE, 0, glfw.PRESS, 0)
        assert window.should_close


def test_window_resizes_and_orbits(display: str, model: FaceModel) -> None:
    with FaceWindow(320, 240, model=model) as window:
        glfw.set_window_size(window._window, 400, 300)
        for _ in range(50):  # the X server confirms the resize asynchronously
            window.poll()
            if window.framebuffer_size == (400, 300):
                break
            glfw.wait_events_timeout(0.05)
        assert window.framebuffer_size == (400, 300)
        window.show({})
        front = window.read_pixels()
        assert front.shape == (300, 400, 3)
        window._on_mouse_button(None, glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
        x, y = window._last_cursor
        window._on_cursor(None, x + 100.0, y)
        window._on_mouse_button(None, glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)
        assert window.camera.yaw_deg != 0.0
        window.show({})
        turned = window.read_pixels()
        assert np.abs(front.astype(int) - turned.astype(int)).mean() > 3


def test_glfw_backend_renders_what_headless_renders(display: str, model: FaceModel) -> None:
    pose = {"jaw": 93.0, "ZMJ": 0.5}
    with FaceRenderer(320, 240, backend="glfw", model=model) as windowed:
        a = windowed.render(pose)
    with FaceRenderer(320, 240, model=model) as headless:
        b = headless.render(pose)
    assert a.shape == b.shape
    assert np.abs(a.astype(int) - b.astype(int)).mean() < 2.0


def test_a_window_draws_smaller_and_stretches_as_headless_does(display: str, model: FaceModel) -> None:
    pose = {"jaw": 95.0}
    with FaceRenderer(320, 240, backend="glfw", model=model) as windowed:
        sharp = windowed.render(pose)
        windowed.set_scale(0.64)
        soft = windowed.render(pose)
    with FaceRenderer(320, 240, model=model) as headless:
        headless.set_scale(0.64)
        b = headless.render(pose)
    assert soft.shape == b.shape == sharp.shape
    assert np.abs(soft.astype(int) - b.astype(int)).mean() < 2.0
    assert not np.array_equal(soft, sharp)  # it did draw smaller


def test_a_window_drawing_only_what_changed_shows_the_whole_frame(display: str, model: FaceModel) -> None:
    """A window keeps the face's last frame off screen and a new pose draws only what it changes
    (`face.redraw`): along a spoken phrase with an inset and the camera orbited, each frame shown
    equals the same pose drawn again whole, pixel for pixel."""
    from lipsynch.client.measurement.render_benchmark import benchmark_poses

    poses = benchmark_poses(24)
    with FaceWindow(320, 240, model=model) as window:
        for i, pose in enumerate(poses):
            inset = pose if 8 <= i < 12 else None
            if i == 16:
                window.camera = window.camera.orbit(6.0, 0.0)
            positions = model.deform(pose)
            normals = model.normals(positions)
            shown = window.draw_positions(positions, normals, read=True, inset=inset)
            rect = window._kept.last
            window._kept.forget()
            assert np.array_equal(shown, window.draw_positions(positions, normals, read=True, inset=inset)), i
            assert i in (0, 8, 12, 16) or rect is not None, i  # a rectangle of changes, not the whole


def test_no_display_is_a_device_error(monkeypatch: pytest.MonkeyPatch, model: FaceModel) -> None:
    from lipsynch.common.errors import DeviceError

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DeviceError, match="cannot open a window"):
        FaceWindow(320, 240, model=model)


def test_a_call_window_shows_a_muted_peer_in_its_title(display: str) -> None:
    from lipsynch.client.call.sinks import WindowSink
    from lipsynch.common.muscles import rest_pose

    sink = WindowSink(width=160, height=120, title="lipsynch: r1")
    try:
        sink.prepare()
        sink.set_mark("microphone muted")
        window = sink.render(rest_pose())
        assert glfw.get_window_title(window._window) == "lipsynch: r1 - microphone muted"  # type: ignore[attr-defined]
        sink.set_mark(None)
        sink.render(rest_pose())
        assert glfw.get_window_title(window._window) == "lipsynch: r1"  # type: ignore[attr-defined]
    finally:
        sink.close()
