"""Real rendering through EGL on Mesa: pixel measures of the mouth, symmetry, the texture."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from lipsynch.client.face import Camera, FaceRenderer
from lipsynch.client.measurement.mouth_pixels import LIP_Z, mouth_opening_px, mouth_width_px, mouth_window
from lipsynch.common.errors import InvalidInput
from lipsynch.common.fu import CLOSED_FUS, key_positions
from lipsynch.common.muscles import JAW


@pytest.fixture(scope="module", params=["default", "fitted"])
def renderer(request: pytest.FixtureRequest) -> Iterator[FaceRenderer]:
    """The default head, and the head fitted to the test photo: every test runs on both."""
    if request.param == "default":
        with FaceRenderer(640, 480) as r:
            yield r
        return
    face = request.getfixturevalue("fitted_face")
    with FaceRenderer(640, 480, model=face.model(), texture=face.texture()) as r:
        yield r


def painted_only(renderer: FaceRenderer) -> None:
    """Skip a test of the painted head's own look (symmetry, painted lips) for a fitted face."""
    if renderer.model.shape is not None:
        pytest.skip("about the painted default head: a photo is neither symmetric nor painted")


def fu_frame(renderer: FaceRenderer, fu: str, position: int = 0) -> np.ndarray:
    positions = key_positions(fu).positions
    assert positions is not None
    return renderer.render(positions[position])


def test_frame_is_rgb_top_row_first(renderer: FaceRenderer) -> None:
    img = renderer.render({})
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    top, bottom = img[:40, 300:340].astype(int), img[-15:, 180:240].astype(int)
    assert top.mean() < 110  # hair at the top of the frame
    assert (bottom[..., 2] - bottom[..., 0]).mean() > 20  # the blue sweater at the bottom


def test_mouth_opening_grows_with_the_jaw(renderer: FaceRenderer) -> None:
    jaws = [90.0, 91.0, 92.0, 93.0, 94.0, 95.0, 96.0]
    openings = [mouth_opening_px(renderer.render({JAW: j})) for j in jaws]
    assert openings[0] == 0.0
    assert all(b > a for a, b in zip(openings[1:], openings[2:], strict=False)), openings
    assert openings[-1] >= 20  # a wide vowel parts the lips by ~2 cm: 20+ pixels at 640x480
    # in proportion to the jaw angle
    assert np.corrcoef(jaws, openings)[0, 1] > 0.97


@pytest.mark.parametrize("fu", CLOSED_FUS + ("rest",))
def test_lips_are_closed_for_bilabials_and_rest(renderer: FaceRenderer, fu: str) -> None:
    assert mouth_opening_px(fu_frame(renderer, fu)) == 0.0


@pytest.mark.parametrize("fu", ["AA", "AH", "AX", "AO", "l", "w"])
def test_open_vowels_show_the_inside_of_the_mouth(renderer: FaceRenderer, fu: str) -> None:
    assert mouth_opening_px(fu_frame(renderer, fu)) >= 15


def lip_width(renderer: FaceRenderer, pose: dict[str, float]) -> float:
    """The mouth's width in pixels: from the lip colour on the painted head; on a fitted face, whose
    photo's pale lip corners fade into the skin, from the lip-corner vertices projected."""
    if renderer.model.shape is None:
        return mouth_width_px(renderer.render(pose))
    lm = renderer.model.landmarks
    corners = renderer.model.deform(pose)[[lm.left_corner, lm.right_corner]]
    (x1, _), (x2, _) = renderer.camera.project(corners, renderer.width, renderer.height)
    return float(x1 - x2)


def test_lip_corners_move_out_for_zmj_and_in_for_the_incisivi(renderer: FaceRenderer) -> None:
    rest = lip_width(renderer, {})
    assert 60 < rest < 130
    assert lip_width(renderer, {"ZMJ": 1.0}) > rest + 6
    assert lip_width(renderer, {"ILS": 1.0}) < rest - 4
    assert lip_width(renderer, {"ILI": 1.0}) < rest - 4


def test_rounded_lips_for_uw_spread_for_iy(renderer: FaceRenderer) -> None:
    rest = lip_width(renderer, {})
    positions = {fu: key_positions(fu).positions for fu in ("UW", "IY")}
    assert positions["UW"] is not None and positions["IY"] is not None
    assert lip_width(renderer, dict(positions["UW"][0])) < rest - 6
    assert lip_width(renderer, dict(positions["IY"][0])) > rest + 5


def test_symmetric_pose_renders_a_mirror_symmetric_image(renderer: FaceRenderer) -> None:
    painted_only(renderer)
    img = renderer.render({JAW: 94.0, "ZMJ": 0.6, "CORR": 0.5, "BLINK": 0.4}).astype(int)
    diff = np.abs(img - img[:, ::-1])
    assert diff.mean() < 1.0
    assert np.percentile(diff, 99.5) < 40


def test_asymmetric_camera_breaks_the_symmetry(renderer: FaceRenderer) -> None:
    """The symmetry test can fail: a turned head is not symmetric."""
    with FaceRenderer(320, 240, camera=Camera(yaw_deg=25.0)) as turned:
        img = turned.render({}).astype(int)
    assert np.abs(img - img[:, ::-1]).mean() > 5


def test_texture_is_visible(renderer: FaceRenderer) -> None:
    painted_only(renderer)
    textured = renderer.render({})
    win = mouth_window(640, 480)
    lips = textured[win.y0 : win.y1, win.x0 : win.x1].astype(int)
    red = (lips[..., 0] - lips[..., 1] > 55).mean()
    assert red > 0.08  # the painted lips
    ((bx, by),) = Camera().project(np.array([[0.25, 0.31, 0.9]]), 640, 480)
    column = textured[int(by) - 20 : int(by) + 20, int(bx) - 3 : int(bx) + 4].astype(int).mean(axis=(1, 2))
    forehead = textured[int(by) - 45 : int(by) - 30, int(bx) - 3 : int(bx) + 4].astype(int).mean()
    assert column.min() < forehead - 60  # dark painted brows on pale skin
    try:
        renderer.set_texture(np.full((64, 64, 3), 128, np.uint8))
        flat = renderer.render({})
    finally:
        from lipsynch.client.face.texture import face_texture

        renderer.set_texture(face_texture())
    flat_lips = flat[win.y0 : win.y1, win.x0 : win.x1].astype(int)
    assert (flat_lips[..., 0] - flat_lips[..., 1] > 55).mean() < 0.01
    assert np.abs(flat.astype(int) - textured.astype(int)).mean() > 10


def test_blink_covers_the_eyes(renderer: FaceRenderer) -> None:
    from lipsynch.client.face.anatomy import EYE_RADIUS

    pupil = renderer.model.landmarks.eye_centres[1] + np.array([0.0, 0.0, EYE_RADIUS])
    ((ex, ey),) = Camera().project(pupil[None, :], 640, 480)
    box = (slice(int(ey) - 3, int(ey) + 4), slice(int(ex) - 3, int(ex) + 4))
    open_eye = renderer.render({})[box].astype(int).mean()
    closed = renderer.render({"BLINK": 1.0})[box].astype(int).mean()
    assert open_eye < 90  # the iris and pupil
    assert closed > open_eye + 60  # skin of the lid


def test_lip_depth_constant_matches_the_model(renderer: FaceRenderer) -> None:
    assert renderer.model.landmarks.lip_z == pytest.approx(LIP_Z, abs=0.02)


def test_bad_frame_size_is_a_clear_error() -> None:
    with pytest.raises(InvalidInput, match="frame size"):
        FaceRenderer(4, 4)


def test_skipping_the_hidden_back_changes_no_pixel(renderer: FaceRenderer) -> None:
    pose = {JAW: 93.0, "ZMJ": 0.5}
    skipped = renderer.render(pose)
    renderer.scene.skip_hidden_back = False
    try:
        full = renderer.render(pose)
    finally:
        renderer.scene.skip_hidden_back = True
    np.testing.assert_array_equal(skipped, full)


def test_renders_from_another_thread(renderer: FaceRenderer) -> None:
    """The call renders in a worker thread: the renderer makes its context current where it draws."""
    import threading

    here = renderer.render({JAW: 93.0})
    there: dict[str, np.ndarray] = {}

    def work() -> None:
        there["frame"] = renderer.render({JAW: 93.0, "ZMJ": 0.0})

    worker = threading.Thread(target=work)
    worker.start()
    worker.join(timeout=30)
    np.testing.assert_array_equal(there["frame"], here)


def test_mouth_measures_scale_with_the_frame_size(renderer: FaceRenderer) -> None:
    pose = {JAW: 95.0}
    with FaceRenderer(320, 240, model=renderer.model) as small:
        half = mouth_opening_px(small.render(pose))
        assert mouth_opening_px(small.render({})) == 0.0
    full = mouth_opening_px(renderer.render(pose))
    assert full >= 20
    assert abs(half - full / 2) <= 2.0


@pytest.mark.parametrize("scale", [0.8, 0.64, 0.5])
def test_a_face_drawn_smaller_and_stretched_looks_like_the_full_size_one(
    renderer: FaceRenderer, scale: float
) -> None:
    full = {fu: fu_frame(renderer, fu) for fu in ("AA", "m")}
    renderer.set_scale(scale)
    try:
        for fu, image in full.items():
            stretched = fu_frame(renderer, fu)
            assert stretched.shape == image.shape
            assert np.abs(stretched.astype(int) - image.astype(int)).mean() < 3.0, fu
            opening = mouth_opening_px(image)  # the stretch blurs the lips' edges by a pixel or two
            assert abs(mouth_opening_px(stretched) - opening) <= max(2.0, 0.4 * (1 - scale) * opening), fu
        positions = key_positions("AA").positions
        assert positions is not None
        drawn = renderer.render(positions[0], stretch=False)  # for a writer that scales as it encodes
        assert drawn.shape == (round(480 * scale), round(640 * scale), 3)
        assert mouth_opening_px(drawn) == pytest.approx(scale * mouth_opening_px(full["AA"]), abs=2.0)
    finally:
        renderer.set_scale(1.0)
    assert np.array_equal(fu_frame(renderer, "AA"), full["AA"])  # full size again: the same pixels


@pytest.mark.parametrize("samples", [0, 4])
def test_drawing_only_what_changed_gives_the_whole_frame(samples: int) -> None:
    """The renderer keeps its last frame and a new pose draws only the rectangle it changes
    (`face.redraw`): along a spoken phrase with a smile and blinks, a turned head, a held head turned,
    an inset shown and hidden, a smaller size and back, another camera and another texture, every frame
    equals the same pose drawn whole, pixel for pixel; a talking face with its head still draws well
    under all of it."""
    from lipsynch.client.face.texture import face_texture
    from lipsynch.client.measurement.render_benchmark import benchmark_poses

    spoken = benchmark_poses(40)
    turned = [{**pose, "head_yaw": 12.0, "head_pitch": -4.0} for pose in spoken[20:26]]
    steps: list[tuple[dict[str, float], str]] = [(dict(p), "") for p in spoken[:20]]
    steps += [(p, "") for p in turned] + [(p, "inset") for p in spoken[26:30]]
    steps += [(p, "") for p in spoken[30:33]] + [(spoken[33], "small"), (spoken[34], "")]
    steps += [(spoken[35], "camera"), (spoken[36], ""), (spoken[37], "texture"), (spoken[38], "")]
    darker = (face_texture() * 0.8).astype(np.uint8)
    shares = []
    with FaceRenderer(320, 240, samples=samples) as kept, FaceRenderer(320, 240, samples=samples) as whole:
        for pose, what in steps:
            for r in (kept, whole):
                r.set_scale(0.8 if what == "small" else 1.0)
                if what == "camera":
                    r.camera = Camera(yaw_deg=6.0)
                if what == "texture":
                    r.set_texture(darker)
            frame = kept.render(pose, inset=pose if what == "inset" else None)
            whole._kept.forget()
            expected = whole.render(pose, inset=pose if what == "inset" else None)
            assert np.array_equal(frame, expected), (len(shares), what)
            rect = kept._kept.last
            shares.append(1.0 if rect is None else rect[2] * rect[3] / (kept.width * kept.height))
    assert sum(s < 1.0 for s in shares) >= 25, shares  # most frames were drawn as a rectangle of changes
    assert float(np.mean(shares[1:20])) < 0.4, shares  # talking, the head still: the mouth's part
    assert shares[20] == shares[26] == shares[34] == shares[35] == shares[37] == 1.0, shares  # drawn whole
