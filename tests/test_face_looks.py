"""How the mouth and the fitted skin look, from geometry and from pixels, on the default and a fitted head.

The mouth's parts are told apart in the pixels by rendering with an
identifying atlas: the same renderer and model, the upper teeth painted red,
the lower teeth blue and the tongue green.
"""

from __future__ import annotations

import numpy as np
import pytest

from lipsynch.client.face import FaceModel, FaceRenderer
from lipsynch.client.face import anatomy as A
from lipsynch.client.face.photo import OwnFace, load_photo
from lipsynch.client.face.sheet import SHEET_CAMERA
from lipsynch.client.face.texture import SIZE, face_texture
from lipsynch.common.fu import key_positions

HEADS = ["default", "fitted"]


def fu_pose(fu: str) -> dict[str, float]:
    positions = key_positions(fu).positions
    assert positions is not None
    return dict(positions[0])


def head(name: str, fitted_face: OwnFace) -> tuple[FaceModel, np.ndarray]:
    if name == "default":
        return FaceModel(), face_texture()
    return fitted_face.model(), fitted_face.texture()


def identifying(texture: np.ndarray) -> np.ndarray:
    out = texture.copy()
    u0, v0, u1, v1 = A.TILES["teeth"]
    cols = slice(int(u0 * SIZE), int(u1 * SIZE))
    middle = int((v0 + v1) / 2 * SIZE)
    out[int(v0 * SIZE) : middle, cols] = (255, 0, 0)
    out[middle : int(v1 * SIZE), cols] = (0, 0, 255)
    u0, v0, u1, v1 = A.TILES["tongue"]  # the tongue's own rows (the cavity uses the tile's bottom)
    out[int(v0 * SIZE) : int((v0 + 0.6 * (v1 - v0)) * SIZE), int(u0 * SIZE) : int(u1 * SIZE)] = (0, 255, 0)
    return out


def counts(rgb: np.ndarray) -> dict[str, int]:
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return {
        "upper": int(((r > 40) & (r > 4 * g) & (r > 4 * b)).sum()),
        "lower": int(((b > 40) & (b > 4 * r) & (b > 4 * g)).sum()),
        "tongue": int(((g > 40) & (g > 4 * r) & (g > 4 * b)).sum()),
    }


@pytest.fixture(scope="module")
def parts_seen(fitted_face: OwnFace) -> dict[tuple[str, str], dict[str, int]]:
    """Pixels of each mouth part seen at each FU's key position, per head (close camera, 320x320)."""
    out = {}
    for name in HEADS:
        model, texture = head(name, fitted_face)
        with FaceRenderer(320, 320, camera=SHEET_CAMERA, model=model, texture=identifying(texture)) as r:
            for fu in ("rest", "p", "AA", "d", "TH", "DH", "f", "v"):
                out[(name, fu)] = counts(r.render(fu_pose(fu)))
    return out


@pytest.mark.parametrize("name", HEADS)
def test_two_rows_of_teeth_show_for_aa(name: str, parts_seen: dict) -> None:
    seen = parts_seen[(name, "AA")]
    assert seen["upper"] > 150 and seen["lower"] > 150, seen
    for fu in ("rest", "p"):  # and nothing of the mouth's inside when it is closed
        assert sum(parts_seen[(name, fu)].values()) == 0, (fu, parts_seen[(name, fu)])


@pytest.mark.parametrize("name", HEADS)
@pytest.mark.parametrize("fu", ["TH", "DH"])
def test_the_tongue_tip_shows_between_the_teeth_for_th_and_dh(
    name: str, fu: str, parts_seen: dict, fitted_face: OwnFace
) -> None:
    """From pixels: the tongue shows, where d (the same jaw, Table 1) shows none; from geometry: its tip
    is in front of both rows of teeth and under the upper incisors' edge."""
    assert parts_seen[(name, fu)]["tongue"] > 120, parts_seen[(name, fu)]
    assert parts_seen[(name, "d")]["tongue"] < 10
    assert parts_seen[(name, fu)]["upper"] > 30  # the incisors' edge above it
    model, _ = head(name, fitted_face)
    p = model.deform(fu_pose(fu))
    tongue, upper, lower = (model.mesh.mask(n) for n in ("tongue", "upper_teeth", "lower_teeth"))
    tip = p[tongue][np.argmax(p[tongue, 2])]
    assert tip[2] > p[upper, 2].max() + 0.01 and tip[2] > p[lower, 2].max()
    assert tip[1] < p[upper, 1].min()


@pytest.mark.parametrize("name", HEADS)
@pytest.mark.parametrize("fu", ["f", "v"])
def test_f_and_v_put_the_lower_lip_under_the_upper_incisors(
    name: str, fu: str, parts_seen: dict, fitted_face: OwnFace
) -> None:
    """The lower lip's top lies behind the upper incisors' front and under their edge, in front of the
    lower teeth; in the pixels the upper incisors show resting on the lip, the lower teeth do not."""
    model, _ = head(name, fitted_face)
    p = model.deform(fu_pose(fu))
    upper, lower = model.mesh.mask("upper_teeth"), model.mesh.mask("lower_teeth")
    middle = np.abs(p[:, 0] - p[model.landmarks.lower_lip_mid, 0]) < 0.03
    lip_top = p[model.landmarks.lower_lip_mid]
    assert lip_top[2] < p[upper & middle, 2].max(), "the lower lip is not behind the incisors' front"
    assert lip_top[1] < p[upper & middle, 1].min(), "the lower lip is not under the incisors' edge"
    assert lip_top[2] > p[lower & middle, 2].max(), "the lower lip went into the lower teeth"
    seen = parts_seen[(name, fu)]
    # v's jaw (90.75) opens a little, but the tuck holds the lip up against the incisors (measured on the
    # default head: 72 lower-teeth pixels against 494 upper; before the hold 312)
    assert seen["upper"] > 300 and seen["lower"] < (0.1 if fu == "f" else 0.25) * seen["upper"], seen


def cheek_patches(rgb: np.ndarray, model: FaceModel, size: tuple[int, int]) -> list[np.ndarray]:
    """The pixels of both cheeks (under the eyes, beside the nose) in a frontal render."""
    from lipsynch.client.face import Camera

    rest = model.rest_positions
    skin = model.mesh.mask("skin") & (rest[:, 2] > 0.3)
    out = []
    for x in (-0.34, 0.34):
        for y in (-0.12, -0.26):
            near = skin & (np.hypot(rest[:, 0] - x, rest[:, 1] - y) < 0.05)
            ((px, py),) = Camera().project(rest[near].mean(axis=0, keepdims=True), *size)
            out.append(rgb[int(py) - 6 : int(py) + 7, int(px) - 6 : int(px) + 7].reshape(-1, 3).astype(float))
    return out


def test_no_pale_patches_on_the_fitted_cheeks(fitted_face: OwnFace, photo_path) -> None:
    """Each cheek patch's brightness stays near the others' and near the photo's skin, not burnt out.

    Measured before the photo's light was evened out: the brightest patch 1.165 times the photo's skin,
    0.156 of it between patches, saturation down to 0.20; after: 1.027, 0.110, 0.256."""
    from lipsynch.client.face import landmarks as L

    photo = load_photo(photo_path)
    pts = L.detect(photo)
    skin = np.concatenate(
        [
            photo[int(y) - 3 : int(y) + 4, int(x) - 3 : int(x) + 4].reshape(-1, 3)
            for x, y in pts[[50, 280, 205, 425]]
        ]
    ).astype(float)
    photo_luma = float(np.median(skin.mean(axis=1)))
    model, texture = fitted_face.model(), fitted_face.texture()
    with FaceRenderer(640, 480, model=model, texture=texture) as r:
        rgb = r.render({})
    lumas = [float(np.median(p.mean(axis=1))) for p in cheek_patches(rgb, model, (640, 480))]
    assert max(lumas) - min(lumas) < 0.14 * photo_luma, (lumas, photo_luma)
    assert max(lumas) < 1.10 * photo_luma, (lumas, photo_luma)
    for patch in cheek_patches(rgb, model, (640, 480)):
        saturation = (patch.max(axis=1) - patch.min(axis=1)) / np.maximum(patch.max(axis=1), 1)
        assert float(np.median(saturation)) > 0.23  # skin, not a whitish or grey patch


def test_no_bare_band_between_the_fitted_fringe_and_the_hair(fitted_face: OwnFace) -> None:
    """Down the middle of the forehead: hair, then skin, once (no painted forehead above the fringe)."""
    fit = fitted_face.fit
    model, texture = fitted_face.model(), fitted_face.texture()
    with FaceRenderer(640, 480, model=model, texture=texture) as r:
        rgb = r.render({}).astype(float)
    from lipsynch.client.face import Camera

    cam = Camera()
    ((cx, top),) = cam.project(np.array([[0.0, 1.2, 0.3]]), 640, 480)
    ((_, brows),) = cam.project(np.array([[0.0, A.BROW_Y, 0.9]]), 640, 480)
    rows = rgb[int(top) + 4 : int(brows), int(cx) - 25 : int(cx) + 26].mean(axis=1)
    hair_like = np.abs(rows / 255 - fit.hair).sum(axis=1) < np.abs(rows / 255 - fit.tone).sum(axis=1)
    changes = int(np.count_nonzero(np.diff(hair_like.astype(int))))
    assert hair_like[0] and changes <= 1, hair_like.astype(int)
    assert rows.max() < 250  # no white rim at the hairline
