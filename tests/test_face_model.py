"""The face model without GL: muscles, jaw, lids, the combination rule, symmetry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lipsynch.client.face import FaceModel
from lipsynch.client.face import anatomy as A
from lipsynch.client.face.muscles import MuscleField, combine
from lipsynch.common.errors import InvalidInput
from lipsynch.common.fu import CLOSED_FUS, key_positions
from lipsynch.common.muscles import JAW, JAW_MAX, MUSCLES


@pytest.fixture(scope="module", params=["default", "fitted"])
def model(request: pytest.FixtureRequest) -> FaceModel:
    """The default head, and the head fitted to the test photo: every test runs on both."""
    if request.param == "default":
        return FaceModel()
    return request.getfixturevalue("fitted_face").model()  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def mirror(model: FaceModel) -> np.ndarray:
    """For each vertex, the index of its mirror image (x -> -x) in the rest mesh."""
    mesh = model.mesh
    # the lip parting line's copies share positions: tell them apart by their side
    extra = np.c_[mesh.part, np.round(mesh.lower * 1000), np.round(mesh.jaw_weight * 1000)]
    key = np.c_[np.round(model.rest_positions.astype(np.float64) * 1e4), extra].astype(np.int64)
    lookup = {}
    for i, k in enumerate(map(tuple, key)):
        lookup.setdefault(k, i)
    mirrored = key * np.array([-1, 1, 1, 1, 1, 1])
    return np.array([lookup.get(tuple(k), -1) for k in mirrored])


def displacement(model: FaceModel, pose: dict[str, float]) -> np.ndarray:
    return np.linalg.norm(model.deform(pose) - model.rest_positions, axis=1)


@pytest.mark.parametrize("muscle", MUSCLES)
def test_every_muscle_moves_some_vertices_and_none_absurdly(model: FaceModel, muscle: str) -> None:
    d = displacement(model, {muscle: 1.0})
    moved = np.count_nonzero(d > 1e-3)
    assert moved >= 20, f"{muscle} moves only {moved} vertices"
    assert d.max() > 0.01  # more than a millimetre (1 unit = 10 cm)
    # 1.5 cm on the default head, as much more on a larger face (a fitted face's pulls are sized to it)
    eyes = model.landmarks.eye_centres
    size = float(np.linalg.norm(eyes[1, :2] - eyes[0, :2])) / (2 * A.EYE_X)
    assert d.max() < 0.15 * size, (
        f"{muscle} moves a vertex {d.max() * 10:.1f} cm on a face {size:.2f} times as large"
    )


def test_jaw_moves_the_lower_face_only_and_not_absurdly(model: FaceModel) -> None:
    d = displacement(model, {JAW: JAW_MAX})
    y = model.rest_positions[:, 1]
    eyes = model.landmarks.eye_centres
    size = float(np.linalg.norm(eyes[1] - eyes[0])) / (2 * 0.315)  # a fitted face may be larger
    assert d.max() < 0.6 * max(size, 1.0)
    assert d[y > 0.0].max() < 1e-6  # nothing above the nose moves with the jaw
    assert d[model.landmarks.lower_lip_mid] > 0.1


def test_rest_and_bilabials_keep_the_lips_together(model: FaceModel) -> None:
    up, low = model.landmarks.upper_lip_mid, model.landmarks.lower_lip_mid
    for fu in CLOSED_FUS + ("rest",):
        positions = key_positions(fu).positions
        assert positions is not None
        p = model.deform(positions[0])
        assert np.linalg.norm(p[up] - p[low]) < 1e-6


def test_lip_gap_grows_with_the_jaw(model: FaceModel) -> None:
    up, low = model.landmarks.upper_lip_mid, model.landmarks.lower_lip_mid
    gaps = []
    for jaw in (90.0, 91.0, 92.5, 94.0, 96.0):
        p = model.deform({JAW: jaw})
        gaps.append(p[up, 1] - p[low, 1])
    assert gaps[0] == pytest.approx(0.0, abs=1e-6)
    assert all(b > a for a, b in zip(gaps, gaps[1:], strict=False))
    # proportional: equal steps in jaw angle give nearly equal steps in the gap
    per_degree = [g / (j - 90.0) for g, j in zip(gaps[1:], (91.0, 92.5, 94.0, 96.0), strict=True)]
    assert max(per_degree) / min(per_degree) < 1.2


def test_zygomatic_pulls_the_corners_out_and_up_incisivi_pull_them_in(model: FaceModel) -> None:
    left, right = model.landmarks.left_corner, model.landmarks.right_corner
    rest = model.rest_positions
    smile = model.deform({"ZMJ": 1.0})
    assert smile[left, 0] > rest[left, 0] + 0.01 and smile[right, 0] < rest[right, 0] - 0.01
    assert smile[left, 1] > rest[left, 1] + 0.01
    for muscle in ("ILS", "ILI"):
        pucker = model.deform({muscle: 1.0})
        assert pucker[left, 0] < rest[left, 0] - 0.01
        assert pucker[right, 0] > rest[right, 0] + 0.01
    both = model.deform({"ILS": 1.0, "ILI": 1.0})
    mid = model.landmarks.upper_lip_mid
    assert both[mid, 2] > rest[mid, 2]  # the pucker brings the lips forward


def test_symmetric_pose_deforms_symmetrically(model: FaceModel, mirror: np.ndarray) -> None:
    if model.shape is not None:
        pytest.skip("a fitted face has the photo's own asymmetry")
    assert np.count_nonzero(mirror < 0) == 0
    pose = {JAW: 94.0, "ZMJ": 0.7, "ILS": 0.4, "OO": 0.5, "CORR": 0.6, "FRONT_LAT": 0.5, "BLINK": 0.5}
    p = model.deform(pose).astype(np.float64)
    flipped = p[mirror] * np.array([-1.0, 1.0, 1.0])
    assert np.abs(p - flipped).max() < 1e-4


def test_blink_closes_the_upper_lids(model: FaceModel) -> None:
    lids = model.mesh.mask("upper_lid")
    eye = model.landmarks.eye_centres[0]
    rest = model.rest_positions
    over_pupil = lids & (rest[:, 2] > eye[2]) & (np.abs(rest[:, 0] - eye[0]) < 0.02)
    assert np.count_nonzero(over_pupil) >= 5
    open_lowest = model.deform({})[over_pupil, 1].min()
    closed_lowest = model.deform({"BLINK": 1.0})[over_pupil, 1].min()
    assert open_lowest > eye[1] + 0.03
    assert closed_lowest < eye[1] - 0.03


def test_contractions_saturate_and_bad_values_relax(model: FaceModel) -> None:
    np.testing.assert_array_equal(model.deform({"ZMJ": 1.7}), model.deform({"ZMJ": 1.0}))
    np.testing.assert_array_equal(model.deform({"ZMJ": math.nan}), model.rest_positions)
    np.testing.assert_array_equal(model.deform({JAW: 80.0}), model.rest_positions)
    with pytest.raises(InvalidInput, match="NOSE"):
        model.deform({"NOSE": 1.0})


def test_combination_rule_magnitude_is_the_largest_direction_the_sum() -> None:
    one = np.array([0])
    fields = [
        MuscleField("A", one, np.array([[0.1, 0.0, 0.0]], np.float32), np.array([0.1], np.float32)),
        MuscleField("B", one, np.array([[0.0, 0.05, 0.0]], np.float32), np.array([0.05], np.float32)),
        MuscleField("C", one, np.array([[-0.1, 0.0, 0.0]], np.float32), np.array([0.1], np.float32)),
    ]
    d = combine(fields, {"A": 1.0, "B": 1.0}, 1)[0]
    assert np.linalg.norm(d) == pytest.approx(0.1, rel=1e-5)  # max |m_i|, not the sum's length
    direction = np.array([0.1, 0.05, 0.0]) / np.linalg.norm([0.1, 0.05, 0.0])
    np.testing.assert_allclose(d / np.linalg.norm(d), direction, rtol=1e-5)
    # two equal and opposite pulls cancel: no direction, no motion
    np.testing.assert_allclose(combine(fields, {"A": 1.0, "C": 1.0}, 1)[0], 0.0, atol=1e-7)
    # a lone muscle moves by exactly its own vector, scaled by its contraction
    np.testing.assert_allclose(combine(fields, {"A": 0.5}, 1)[0], [0.05, 0.0, 0.0], rtol=1e-6)


def test_normals_are_unit_length_and_face_outward(model: FaceModel) -> None:
    p = model.deform({JAW: 95.0, "ZMJ": 1.0})
    n = model.normals(p)
    length = np.linalg.norm(n, axis=1)
    skin = model.mesh.mask("skin")
    assert np.abs(length[skin] - 1).max() < 1e-4
    front = skin & (model.rest_positions[:, 2] > 0.8) & (np.abs(model.rest_positions[:, 0]) < 0.3)
    assert np.mean(n[front, 2] > 0) > 0.9
