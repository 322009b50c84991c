"""The face's texture, painted procedurally: skin, lips, brows, hair, eyes, teeth.

One atlas: the head is a frontal planar projection of model (x, y) (see
`anatomy.head_uv`), painted by evaluating functions of those coordinates, so
the lips and brows fall exactly on the geometry. The right column holds
tiles for the eyes, teeth, tongue, eyelids, clothes and neck. Nothing is
loaded from disk; the same seed always gives the same face.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

from . import anatomy as A
from . import derived_cache

SIZE = 1024
SKIN = np.array([0.86, 0.66, 0.54], np.float32)
LIP = np.array([0.70, 0.36, 0.37], np.float32)
BROW = np.array([0.24, 0.16, 0.11], np.float32)
HAIR = np.array([0.21, 0.135, 0.085], np.float32)


def smooth_noise(
    shape: tuple[int, int], scale: float, rng: np.random.Generator, stretch: float = 1.0
) -> np.ndarray:
    """Zero-mean, unit-variance noise with features about `scale` pixels across (FFT low-pass).

    `stretch` > 1 draws the features out vertically into strands (hair).

    Mirror-symmetric left to right, like everything painted here: a symmetric
    pose must render a symmetric image.
    """
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    spectrum = np.fft.rfft2(white) * np.exp(-((fx**2 + (fy * stretch) ** 2) * (scale**2) * 4))
    out = np.fft.irfft2(spectrum, s=shape)
    out = out + out[:, ::-1]
    noise: npt.NDArray[np.float32] = ((out - out.mean()) / (out.std() + 1e-9)).astype(np.float32)
    return noise


def _soft(edge_distance: np.ndarray, width: float) -> np.ndarray:
    """1 inside (distance > 0), 0 outside, a smooth edge of `width`."""
    return A.smoothstep(-width, width, edge_distance).astype(np.float32)


def _mix(base: np.ndarray, colour: np.ndarray, amount: np.ndarray) -> np.ndarray:
    mixed: np.ndarray = base * (1 - amount[..., None]) + colour * amount[..., None]
    return mixed


def _paint_head(h: int, w: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The head region as layers: the skin (lips, brows), the hair's colour, and how much hair covers it.

    Kept apart so a fitted face can tint skin and hair each to the photo's
    own colours and mix them after (tinting the mixed painting whitens the
    hairline, where skin and hair share a pixel).
    """
    xs = A.HEAD_X_RANGE[0] + (np.arange(w) + 0.5) / w * (A.HEAD_X_RANGE[1] - A.HEAD_X_RANGE[0])
    ys = A.HEAD_Y_RANGE[1] - (np.arange(h) + 0.5) / h * (A.HEAD_Y_RANGE[1] - A.HEAD_Y_RANGE[0])
    X, Y = np.meshgrid(xs.astype(np.float32), ys.astype(np.float32))
    ax = np.abs(X)
    big = smooth_noise((h, w), 60, rng)
    fine = smooth_noise((h, w), 4, rng)
    img = np.broadcast_to(SKIN, (h, w, 3)).copy()
    img *= (1 + 0.025 * big + 0.012 * fine)[..., None]

    def g(x0: float, y0: float, sx: float, sy: float) -> np.ndarray:
        return np.exp(-((ax - x0) ** 2) / (2 * sx * sx) - ((Y - y0) ** 2) / (2 * sy * sy)).astype(np.float32)

    img = _mix(img, np.array([0.86, 0.54, 0.48], np.float32), 0.22 * g(0.36, -0.2, 0.12, 0.1))  # cheeks
    img = _mix(img, np.array([0.84, 0.56, 0.50], np.float32), 0.3 * g(0.0, -0.25, 0.05, 0.05))  # nose tip
    img = _mix(img, np.array([0.70, 0.52, 0.46], np.float32), 0.35 * g(A.EYE_X, A.EYE_Y - 0.02, 0.11, 0.07))
    img = _mix(img, np.array([0.78, 0.58, 0.5], np.float32), 0.25 * g(0.0, -0.86, 0.15, 0.1))  # chin
    # lips
    dy = Y - A.MOUTH_Y
    # painted a little past the corners, so an open mouth is framed by lip, not skin
    reach = (A.MOUTH_HALF_WIDTH + 0.014) / A.MOUTH_HALF_WIDTH
    up = A.upper_lip_outline(X / reach) + 0.006
    low = A.lower_lip_outline(X / reach) + 0.006
    inside_up = np.minimum(up - dy, dy + 0.004)
    inside_low = np.minimum(low + dy, 0.004 - dy)
    inside_up = np.minimum(inside_up, A.MOUTH_HALF_WIDTH * reach - ax)
    inside_low = np.minimum(inside_low, A.MOUTH_HALF_WIDTH * reach - ax)
    lips = np.maximum(_soft(inside_up, 0.005), _soft(inside_low, 0.005)) * (ax < A.MOUTH_HALF_WIDTH * reach)
    lip_colour = _mix(
        np.broadcast_to(LIP, (h, w, 3)).copy(),
        np.array([0.50, 0.22, 0.25], np.float32),
        np.exp(-np.abs(dy) / 0.012).astype(np.float32) * 0.45,
    )
    lip_colour *= (1 + 0.04 * fine)[..., None]
    img = _mix(img, lip_colour, lips)
    # brows: an arc over each eye, thick at the inner end
    s = np.clip((ax - 0.08) / 0.42, 0.0, 1.0)
    centre = A.BROW_Y + 0.035 + 0.035 * np.sin(np.pi * s * 0.9) - 0.02 * s
    thickness = 0.026 * (1 - 0.6 * s)
    strands = np.clip(0.85 + 0.3 * smooth_noise((h, w), 1.5, rng), 0.0, 1.0)
    brow = _soft(thickness - np.abs(Y - centre), 0.008) * ((ax > 0.07) & (ax < 0.52)) * strands
    img = _mix(img, BROW, brow * 0.92)
    # hair: above the hairline and over the sides, where the ears would be
    strands = 0.6 * smooth_noise((h, w), 1.5, rng, stretch=12.0) + 0.4 * smooth_noise(
        (h, w), 4, rng, stretch=6.0
    )
    wisps = smooth_noise((h, w), 14, rng)  # an uneven hairline
    sheen = np.exp(-((Y - 0.95) ** 2) / 0.02) * 0.25  # light catching the top of the head
    hair_colour = HAIR * (1 + 0.22 * strands + 0.06 * big + sheen)[..., None]
    return img, hair_colour, hair_cover(X, Y + 0.015 * wisps, strands)


def hair_cover(x: np.ndarray, y: np.ndarray, strands: np.ndarray) -> np.ndarray:
    """How opaque the painted hair is: full over the scalp, thinning out strand by strand at its edge.

    The edge is a band about 3 cm wide rather than a line: near it only the
    darker strands stay, so the hairline and the sideburns fade into the skin.
    """
    ax = np.abs(x)
    inside = np.maximum(y - A.hairline(x), ax - (0.67 - 0.25 * np.clip(y, 0.0, 0.5)))
    inside = np.minimum(inside, y + 0.07)  # the sideburns end above the ears' middle
    return A.smoothstep(-0.045, 0.05, inside + 0.03 * np.clip(strands, -1.5, 1.5)).astype(np.float32)


def head_layers(seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The painted head's skin, hair colour and hair cover (float32, the atlas's head region).

    Painted once per seed however it is asked for (`head_layers()` and `head_layers(7)` are one
    painting: half a second of FFTs that a fitted face's texture would otherwise repeat)."""
    return _head_layers(seed)


#: The seed whose painting is kept on disk (`derived_cache`): the default head's.
CACHED_SEED = 7
_LAYER_NAMES = ("skin", "hair_colour", "hair_cover")


def _read_layers(arrays: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    skin, colour, cover = (arrays[name] for name in _LAYER_NAMES)
    shape = (SIZE, int(A.HEAD_U_SPAN * SIZE))
    if skin.shape != (*shape, 3) or colour.shape != (*shape, 3) or cover.shape != shape:
        raise ValueError("the painted head's layers are not of the atlas's head region")
    return skin, colour, cover


@lru_cache(maxsize=1)
def _head_layers(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    def paint() -> dict[str, np.ndarray]:
        painted = _paint_head(SIZE, int(A.HEAD_U_SPAN * SIZE), np.random.default_rng(seed))
        return dict(zip(_LAYER_NAMES, painted, strict=True))

    if seed == CACHED_SEED:
        layers = derived_cache.cached("head_layers", paint, _read_layers)
    else:
        layers = _read_layers(paint())
    for layer in layers:
        layer.setflags(write=False)
    return layers


def _tile_grid(tile: str) -> tuple[slice, slice, np.ndarray, np.ndarray]:
    u0, v0, u1, v1 = A.TILES[tile]
    cols = slice(int(u0 * SIZE), int(u1 * SIZE))
    rows = slice(int(v0 * SIZE), int(v1 * SIZE))
    n_rows, n_cols = rows.stop - rows.start, cols.stop - cols.start
    s = (np.arange(n_cols) + 0.5) / n_cols
    t = (np.arange(n_rows) + 0.5) / n_rows
    margin = 0.02
    S, T = np.meshgrid((s - margin) / (1 - 2 * margin), (t - margin) / (1 - 2 * margin))
    return rows, cols, S.astype(np.float32), T.astype(np.float32)


def _paint_eye(S: np.ndarray, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    dx, dy = S - 0.5, T - 0.5
    r = np.sqrt(dx * dx + dy * dy)
    angle = np.arctan2(dy, np.abs(dx))  # both eyes share this tile: keep it symmetric
    img = np.broadcast_to(np.array([0.92, 0.90, 0.87], np.float32), S.shape + (3,)).copy()
    img = _mix(img, np.array([0.85, 0.62, 0.6], np.float32), A.smoothstep(0.32, 0.5, r) * 0.6)
    iris_r = 0.5 * A.IRIS_RADIUS / A.EYE_RADIUS
    striae = 0.8 + 0.2 * np.sin(angle * 37) * np.sin(angle * 11 + 1.0)
    iris = np.array([0.36, 0.25, 0.13], np.float32) * striae[..., None]
    inner = A.smoothstep(iris_r * 0.75, iris_r * 0.4, r) * 0.5
    iris = _mix(iris, np.array([0.55, 0.45, 0.25], np.float32), inner)
    iris = _mix(iris, np.array([0.12, 0.08, 0.05], np.float32), A.smoothstep(iris_r * 0.8, iris_r, r))
    img = _mix(img, iris, _soft(iris_r - r, 0.006))
    return _mix(img, np.array([0.02, 0.02, 0.02], np.float32), _soft(iris_r * 0.42 - r, 0.004))


def _paint_teeth(S: np.ndarray, T: np.ndarray) -> np.ndarray:
    img = np.broadcast_to(np.array([0.93, 0.90, 0.82], np.float32), S.shape + (3,)).copy()
    # Tooth widths along the arch from the middle out, as shares of the band (the band runs molar to
    # molar): central incisors widest, then laterals, canines and premolars, as in a real dentition
    # (about 8.5, 6.5, 7.5 and 7 mm). Narrower teeth read as a comb.
    edges = 0.5 + np.array([0.0, 0.12, 0.215, 0.325, 0.425])
    edges = np.concatenate([edges, 1 - edges[1:]])
    gap = np.min(np.abs(S[..., None] - edges), axis=-1)
    width = np.interp(np.abs(S - 0.5), [0.0, 0.12, 0.215, 0.325, 0.5], [0.12, 0.095, 0.11, 0.1, 0.1])
    rounded = 0.9 + 0.1 * A.smoothstep(0.0, 0.35, gap / width)  # each tooth's face curves away at its sides
    img *= (rounded * (0.7 + 0.3 * A.smoothstep(0.0, 0.008, gap)))[..., None]
    gum_up = A.smoothstep(0.12, 0.08, T)
    gum_low = A.smoothstep(0.88, 0.92, T)
    img = _mix(img, np.array([0.74, 0.40, 0.42], np.float32), np.maximum(gum_up, gum_low))
    darker_sides = A.smoothstep(0.3, 0.0, np.minimum(S, 1 - S))
    shaded: np.ndarray = img * (1 - 0.35 * darker_sides)[..., None]
    return shaded


def _paint_tongue(S: np.ndarray, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    img = np.broadcast_to(np.array([0.72, 0.33, 0.34], np.float32), S.shape + (3,)).copy()
    img *= (1 + 0.05 * smooth_noise(S.shape, 3, rng))[..., None]
    return _mix(img, np.array([0.40, 0.09, 0.10], np.float32), A.smoothstep(0.85, 0.92, T))


def _paint_lid(S: np.ndarray, T: np.ndarray) -> np.ndarray:
    img = np.broadcast_to(SKIN * 0.93, S.shape + (3,)).copy()
    img = _mix(img, np.array([0.78, 0.52, 0.48], np.float32), A.smoothstep(0.2, 0.06, T) * 0.6)
    img = _mix(img, np.array([0.63, 0.47, 0.40], np.float32), np.exp(-((T - 0.45) ** 2) / 0.004) * 0.35)
    return _mix(img, np.array([0.07, 0.05, 0.04], np.float32), A.smoothstep(0.09, 0.03, T))


def _paint_cloth(S: np.ndarray, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    knit = 0.9 + 0.1 * np.sin(S * 900) * np.sin(T * 300)
    base = np.array([0.18, 0.27, 0.40], np.float32) * (knit + 0.05 * smooth_noise(S.shape, 6, rng))[..., None]
    return _mix(base, np.array([0.12, 0.18, 0.28], np.float32), A.smoothstep(0.06, 0.0, T))


def _read_atlas(arrays: dict[str, np.ndarray]) -> np.ndarray:
    atlas = arrays["atlas"]
    if atlas.shape != (SIZE, SIZE, 3) or atlas.dtype != np.uint8:
        raise ValueError("the atlas is not (SIZE, SIZE, 3) bytes")
    return atlas


@lru_cache(maxsize=1)
def face_texture(seed: int = 7) -> np.ndarray:
    """The atlas as (SIZE, SIZE, 3) uint8 RGB, row 0 at v = 0 (the default seed's painted once per
    version of this code, then loaded: `derived_cache`)."""
    if seed == CACHED_SEED:
        return derived_cache.cached("atlas", lambda: {"atlas": _paint_atlas(seed)}, _read_atlas)
    return _paint_atlas(seed)


def _paint_atlas(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 1000)  # the tiles' own stream (the head has `seed`'s)
    atlas = np.zeros((SIZE, SIZE, 3), np.float32)
    head_w = int(A.HEAD_U_SPAN * SIZE)
    skin, hair_colour, hair = head_layers(seed)
    atlas[:, :head_w] = _mix(skin, hair_colour, hair)
    for tile in ("eye", "teeth", "tongue", "lid", "cloth", "neck"):
        rows, cols, S, T = _tile_grid(tile)
        if tile == "eye":
            atlas[rows, cols] = _paint_eye(S, T, rng)
        elif tile == "teeth":
            atlas[rows, cols] = _paint_teeth(S, T)
        elif tile == "tongue":
            atlas[rows, cols] = _paint_tongue(S, T, rng)
        elif tile == "lid":
            atlas[rows, cols] = _paint_lid(S, T)
        elif tile == "cloth":
            atlas[rows, cols] = _paint_cloth(S, T, rng)
        else:  # the neck; its top, inside the head, shows only through an open mouth: dark
            neck = SKIN * 0.95 * (1 + 0.02 * smooth_noise(S.shape, 20, rng))[..., None]
            inside = A.smoothstep(0.22, 0.16, T)
            atlas[rows, cols] = _mix(neck, np.array([0.16, 0.04, 0.05], np.float32), inside)
    return (np.clip(atlas, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
