"""Fitting the head to a photo: proportions kept, lips from the photo, mouth interior from the model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lipsynch.client.cli import main
from lipsynch.client.face import Camera, FaceModel, FaceRenderer
from lipsynch.client.face import anatomy as A
from lipsynch.client.face.fit import fit_photo, measure_generic_landmarks
from lipsynch.client.face.photo import OwnFace, load_photo
from lipsynch.client.face.proportions import PROPORTIONS, check_fit
from lipsynch.client.face.shape import build_warp, generic_landmarks, generic_points
from lipsynch.client.face.warp import LandmarkWarp
from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
from lipsynch.common.expressions import expression_pose
from lipsynch.common.fu import CLOSED_FUS, key_positions
from lipsynch.common.muscles import full_pose
from lipsynch.common.wire import MAX_FACE_MODEL_BYTES


def render(
    face: OwnFace | None,
    pose: dict[str, float],
    size: tuple[int, int] = (640, 480),
    camera: Camera | None = None,
) -> np.ndarray:
    kwargs = {} if face is None else {"model": face.model(), "texture": face.texture()}
    with FaceRenderer(*size, camera=camera, **kwargs) as r:  # type: ignore[arg-type]
        return r.render(pose)


def fu_pose(fu: str) -> dict[str, float]:
    positions = key_positions(fu).positions
    assert positions is not None
    return dict(positions[0])


@pytest.fixture(scope="module")
def default_photos() -> dict[str, np.ndarray]:
    """The default head as photos: a neutral closed mouth, and a mouth open on its teeth."""
    return {"closed": render(None, {}, (1280, 960)), "open": render(None, {"jaw": 94.0}, (1280, 960))}


def test_the_fit_keeps_the_photos_proportions(fitted_face: OwnFace, photo_path: Path) -> None:
    """A second detector (MediaPipe's attention mesh) measures the photo and the fitted render."""
    check = check_fit(load_photo(photo_path), render(fitted_face, {}), render(None, {}))
    errors = check.errors()
    assert set(errors) == set(PROPORTIONS)
    assert max(abs(e) for e in errors.values()) < 0.10, errors
    # the fit changed the head: the default one is off by more than 10 % somewhere
    assert max(abs(check.default_head[k] / check.photo[k] - 1) for k in PROPORTIONS) > 0.15
    # and the face fills the frame as the default head does
    assert 0.85 < check.eye_distance_px / check.default_eye_distance_px < 1.2


@pytest.mark.parametrize("photo", ["astronaut", "closed", "open"])
def test_lips_close_for_p_b_m_and_rest_and_open_for_aa(
    photo: str, fitted_face: OwnFace, default_photos: dict[str, np.ndarray]
) -> None:
    """A smiling photo with teeth, a closed mouth, a mouth wide open: the photo's mouth never stays."""
    if photo == "astronaut":
        face = fitted_face
    else:
        from lipsynch.client.face import model_file

        face = OwnFace.from_bytes(model_file.encode(fit_photo(default_photos[photo])))
    kwargs = {"model": face.model(), "texture": face.texture()}
    with FaceRenderer(640, 480, **kwargs) as r:  # type: ignore[arg-type]
        for fu in CLOSED_FUS + ("rest",):
            assert mouth_opening_px(r.render(fu_pose(fu))) == 0.0, fu
        assert mouth_opening_px(r.render(fu_pose("AA"))) >= 12


def test_the_fitted_face_is_the_photos_not_the_painted_one(fitted_face: OwnFace, photo_path: Path) -> None:
    fitted, default = render(fitted_face, {}), render(None, {})
    ((x, y),) = Camera().project(np.array([[0.3, -0.1, 0.85]]), 640, 480)  # the left cheek
    cheek = fitted[int(y) - 3 : int(y) + 4, int(x) - 3 : int(x) + 4].reshape(-1, 3).mean(axis=0)
    painted = default[int(y) - 3 : int(y) + 4, int(x) - 3 : int(x) + 4].reshape(-1, 3).mean(axis=0)
    assert np.abs(cheek - painted).max() > 12  # a paler skin than the painted head's
    assert np.abs(fitted.astype(int) - default).mean() > 8


def moved_by(model: FaceModel, expression: str, vertices: list[int]) -> float:
    """How far `vertices` move in the picture's plane at the full expression, in the head's eye distances."""
    moved = model.deform(full_pose(expression_pose(expression, 1.0))) - model.rest_positions
    eyes = model.landmarks.eye_centres
    return float(
        np.linalg.norm(moved[vertices, :2], axis=1).mean() / np.linalg.norm(eyes[1, :2] - eyes[0, :2])
    )


def test_the_fitted_face_moves_as_far_as_the_default_one_for_its_size(fitted_face: OwnFace) -> None:
    """A smile moves the fitted lip corners, a frown the inner brows, about as far for the face's size
    as the default head's (the same vertices: a fitted mesh is the default one bent). Before the
    muscles' pull was sized by the warp, the test photo's corners moved 0.76 of the default's."""
    default, fitted = FaceModel(), fitted_face.model()
    corners = [default.landmarks.left_corner, default.landmarks.right_corner]
    rest = default.rest_positions
    front = np.nonzero(default.mesh.mask("skin") & (rest[:, 2] > 0.5))[0]
    brows = [
        int(front[np.argmin(np.hypot(rest[front, 0] - x, rest[front, 1] - A.BROW_Y))]) for x in (-0.12, 0.12)
    ]
    for expression, vertices in (("smile", corners), ("frown", brows)):
        share = moved_by(fitted, expression, vertices) / moved_by(default, expression, vertices)
        assert 0.85 < share < 1.35, (expression, share)


def test_the_warps_local_scale_is_its_jacobians() -> None:
    """`LandmarkWarp.jacobian` against finite differences, on a warp that bends the face unevenly."""
    rng = np.random.default_rng(3)
    sources = rng.uniform(-0.8, 0.8, (40, 2))
    warp = LandmarkWarp(sources, sources * (1.1, 0.95) + rng.normal(0, 0.02, sources.shape))
    points, h = rng.uniform(-0.6, 0.6, (5, 2)), 1e-6
    numeric = np.stack([(warp(points + d) - warp(points - d)) / (2 * h) for d in ((h, 0), (0, h))], axis=2)
    np.testing.assert_allclose(warp.jacobian(points), numeric, atol=1e-6)
    assert warp.local_scale(tuple(points[0])) == pytest.approx(
        np.sqrt(abs(np.linalg.det(numeric[0]))), abs=1e-6
    )
    assert build_warp(generic_points()).local_scale((0.2, -0.5)) == pytest.approx(1.0, abs=1e-9)


def test_the_stored_landmarks_of_the_default_head_are_current() -> None:
    """Remade by scripts/make_generic_landmarks.py whenever the default head changes."""
    fresh = measure_generic_landmarks()
    assert np.abs(fresh - generic_landmarks()).max() < 0.01


def test_model_command_writes_a_small_file_that_face_renders(
    tmp_path: Path, photo_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "me.face"
    assert main(["model", "--photo", str(photo_path), "--out", str(out)]) == 0
    assert 5_000 < out.stat().st_size <= MAX_FACE_MODEL_BYTES <= 60_000
    png = tmp_path / "me.png"
    assert main(["face", "--model", str(out), "--fu", "AA", "--out", str(png)]) == 0
    with Image.open(png) as img:
        assert img.size == (640, 480)
        assert mouth_opening_px(np.asarray(img.convert("RGB"))) >= 12
    assert main(["face", "--photo", str(photo_path), "--out", str(png)]) == 0


@pytest.mark.parametrize(
    "case, message",
    [
        ("text", "not an image"),
        ("tiny", "too small"),
        ("blank", "no face found"),
        ("two", "2 faces found"),
        ("cut", "cut off"),
        ("turned", "turned away"),
    ],
)
def test_photos_the_fit_cannot_use_get_one_line(
    case: str, message: str, tmp_path: Path, photo_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    photo = np.asarray(Image.open(photo_path).convert("RGB"))
    path = tmp_path / "photo.png"
    if case == "text":
        path.write_text("this is not a picture\n")
    elif case == "tiny":
        Image.fromarray(photo[::6, ::6]).save(path)
    elif case == "blank":
        Image.new("RGB", (320, 320), (128, 130, 135)).save(path)
    elif case == "two":
        Image.fromarray(np.hstack([photo, photo])).save(path)
    elif case == "cut":
        Image.fromarray(photo[:, :185]).save(path)  # the right cheek and jaw outside the picture
    else:
        Image.fromarray(render(None, {}, (1280, 960), Camera(yaw_deg=55.0))).save(path)
    assert main(["model", "--photo", str(path), "--out", str(tmp_path / "x.face")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("fitting") and message in err[1], err
    assert "Traceback" not in "\n".join(err)
