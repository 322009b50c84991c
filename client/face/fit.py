"""`fit_photo`: a frontal photo becomes a fitted shape and the texture of the fitted head.

1. The detector (`landmarks.detect`) finds 468 points on the photo.
2. **The photo's mouth is closed.** An open mouth or a smile's teeth must not
   survive as paint: below the upper lip's inner line, the photo is pulled
   up by the gap between the inner lip lines, the pull fading to nothing at
   the chin. The lips meet at the upper inner line, which becomes the
   model's parting line; the model's own teeth, tongue and cavity show when
   its jaw opens.
3. **A similarity** takes the (closed) photo into model units, the eyes'
   midpoint and the mouth's centre landing exactly on the default head's,
   so the fitted face sits where the default one does and fills the frame
   as it does.
4. **The shape** is where the warp points land (`shape.WARP_POINTS`); the
   mesh follows them (`shape.warp_mesh`).
5. **The texture**: each texel of the head's atlas region belongs to a rest
   vertex position (the atlas is a planar projection of the generic head),
   which the warp takes to the fitted face, which the similarity and the
   mouth closing take back into the photo: lips land on lips, brows on
   brows. The photo is used inside its face outline and faded out toward
   it; beyond, the painted head is tinted to the photo's skin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from PIL import Image, ImageDraw, ImageFilter

from lipsynch.common.errors import InvalidInput

from . import anatomy as A
from . import landmarks as L
from .camera import Camera
from .shape import PARTING_POINTS, generic_landmarks, warp_points
from .texture import HAIR, SIZE, SKIN, face_texture, head_layers

#: The atlas's head region and the part of it a fit replaces (atlas pixels, x0, y0, x1, y1).
HEAD_WIDTH = int(A.HEAD_U_SPAN * SIZE)
#: The photo's share of the atlas is stored at this fraction of the atlas's resolution.
CROP_SCALE = 0.5
MIN_PHOTO_SIDE = 64


@dataclass(frozen=True)
class FaceFit:
    """What a fit makes: the shape, the skin tone, and the photo's part of the atlas.

    `crop` is RGBA at `CROP_SCALE` of the atlas's resolution, covering atlas
    pixels `box` (x0, y0, x1, y1); alpha says how much of the photo to use.
    """

    shape: np.ndarray  # (WARP_POINT_COUNT, 2) float32 model (x, y)
    tone: tuple[float, float, float]  # the photo's skin colour, 0..1 RGB
    hair: tuple[float, float, float]  # the colour above the forehead, 0..1 RGB
    box: tuple[int, int, int, int]
    crop: np.ndarray  # (h, w, 4) uint8

    def atlas(self) -> np.ndarray:
        """The full texture atlas: the painted one, tinted to the tone, with the photo laid in."""
        return compose_atlas(self.tone, self.hair, self.box, self.crop)


def compose_atlas(
    tone: tuple[float, float, float],
    hair_tone: tuple[float, float, float],
    box: tuple[int, int, int, int],
    crop: np.ndarray,
) -> np.ndarray:
    base = face_texture()
    skin, hair_colour, hair = head_layers()
    gain = np.asarray(tone, np.float32) / SKIN
    gain *= min(1.0, 1.6 / float(gain.max()))
    hair_gain = np.asarray(hair_tone, np.float32) / HAIR
    hair_gain *= min(1.0, 3.0 / float(hair_gain.max()))  # the painted hair is dark: brighten it, keep its hue
    x0, y0, x1, y1 = box
    layer = (
        np.asarray(
            Image.fromarray(crop, "RGBA").resize((x1 - x0, y1 - y0), Image.Resampling.BILINEAR), np.float32
        )
        / 255.0
    )
    alpha = layer[..., 3:4]
    placed = np.zeros(hair.shape, np.float32)
    placed[y0:y1, x0:x1] = alpha[..., 0]
    cover = np.maximum(hair, _hair_above(placed, tone, hair_tone))
    head = skin * gain * (1 - cover[..., None]) + hair_colour * hair_gain * cover[..., None]
    head[y0:y1, x0:x1] = head[y0:y1, x0:x1] * (1 - alpha) + layer[..., :3] * alpha
    # Only the head and the skin's tiles change (they lie apart: the tiles are in the right column); the
    # rest of the painted atlas is its own bytes (what scaling it to 0..1 and back would give).
    pixels = base.copy()
    pixels[:, :HEAD_WIDTH] = _bytes(head)
    for tile in ("lid", "neck"):  # the lids, neck and ears are skin too
        u0, v0, u1, v1 = A.TILES[tile]
        rows, cols = slice(int(v0 * SIZE), int(v1 * SIZE)), slice(int(u0 * SIZE), int(u1 * SIZE))
        pixels[rows, cols] = _bytes(base[rows, cols].astype(np.float32) / 255.0 * gain)
    return pixels


def _bytes(colour: np.ndarray) -> npt.NDArray[np.uint8]:
    """0..1 colours as 0..255 bytes, rounded."""
    out: npt.NDArray[np.uint8] = (np.clip(colour, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    return out


#: Rows (atlas pixels) over which the hair above the photo's forehead fades in.
HAIR_FADE_ROWS = 40


def _hair_above(
    alpha: np.ndarray, tone: tuple[float, float, float], hair_tone: tuple[float, float, float]
) -> np.ndarray:
    """Hair over the painted forehead above the photo's face, where the photo has hair there.

    The photo's face ends near its hairline; above it the painted head would
    show a band of bare forehead between the photo's fringe and the painted
    hairline. Where the colour above the photo's forehead is not skin, that
    band is hair, fading in over `HAIR_FADE_ROWS` above the photo's top.
    """
    difference = float(np.abs(np.asarray(hair_tone) - np.asarray(tone)).max())
    strength = float(A.smoothstep(0.06, 0.16, np.array(difference)))
    if strength <= 0.0:
        return np.zeros_like(alpha)
    covered = alpha > 0.5
    has = covered.any(axis=0)
    top = np.where(has, np.argmax(covered, axis=0), alpha.shape[0]).astype(np.float32)
    rows = np.arange(alpha.shape[0], dtype=np.float32)[:, None]
    above = A.smoothstep(top + 0.5 * HAIR_FADE_ROWS, top - 0.5 * HAIR_FADE_ROWS, rows)
    columns = A.smoothstep(0.5, 0.9, alpha.max(axis=0))[None, :]  # no hard edge where the photo ends
    hair: npt.NDArray[np.float32] = (strength * above * columns).astype(np.float32)
    return hair


def _head_grid(step: int) -> tuple[np.ndarray, np.ndarray]:
    """Model (x, y) of every `step`-th texel centre of the atlas's head region."""
    xs = A.HEAD_X_RANGE[0] + (np.arange(0, HEAD_WIDTH, step) + 0.5 * step) / HEAD_WIDTH * (
        A.HEAD_X_RANGE[1] - A.HEAD_X_RANGE[0]
    )
    ys = A.HEAD_Y_RANGE[1] - (np.arange(0, SIZE, step) + 0.5 * step) / SIZE * (
        A.HEAD_Y_RANGE[1] - A.HEAD_Y_RANGE[0]
    )
    X, Y = np.meshgrid(xs.astype(np.float32), ys.astype(np.float32))
    return X, Y


# ------------------------------------------------------------------ the mouth


#: An opening between the inner lip lines up to this share of the eye distance is the lips parting
#: (a smile, speech); beyond it the jaw has dropped too.
LIPS_ONLY_GAP = 0.18
#: The chin drops by this share of the opening beyond `LIPS_ONLY_GAP` (measured on the model's
#: own renders with the jaw open, through the same detector).
CHIN_PER_GAP = 0.5
#: Below the lower lip, the lips' pull fades out over this share of the eye distance.
LIP_MARGIN = 0.15
#: Either side of the parting line, this share of the eye distance is taken from the lips beyond.
PARTING_BAND = 0.045


@dataclass(frozen=True)
class MouthClosing:
    """Closes the photo's mouth: the lower lip up to the upper, the jaw up if it had dropped.

    Below the upper inner lip line the photo is pulled up by `jaw` (the
    jaw's drop, the same for chin and lower lip, fading out sideways toward
    the jaw's angles) plus the lips' own gap, which moves the lower lip
    whole and fades out over `LIP_MARGIN` below it. A thin band either side
    of the line is not taken from the photo at all but from the lips just
    beyond it: the photo's own parting line, and any tooth the detector's
    line left at the lip's edge, do not survive. Photo y grows downward.
    """

    xs: np.ndarray  # columns (photo x) where the lip lines are known, increasing
    upper: np.ndarray  # upper inner lip line's y at xs
    gap: np.ndarray  # the lips' own gap at xs (the jaw's share taken out), >= 0
    lip_outer: np.ndarray  # the lower lip's outline (original photo y) at xs
    centre_x: float
    jaw: float  # the jaw's drop at the middle, pixels
    jaw_half_width: float
    margin: float  # pixels below the lower lip over which its pull fades out
    band: float  # pixels either side of the parting line taken from the lips beyond

    @classmethod
    def from_landmarks(cls, pts: np.ndarray) -> MouthClosing:
        right, left = L.eye_centres(pts)
        eye_distance = float(np.linalg.norm(left - right))
        up = pts[list(L.UPPER_LIP_INNER)]
        order = np.argsort(up[:, 0])
        xs = np.maximum.accumulate(up[order, 0])
        upper = up[order, 1]
        lower = np.interp(xs, *_increasing(pts[list(L.LOWER_LIP_INNER)]))
        outer = np.interp(xs, *_increasing(pts[list(L.LOWER_LIP_OUTER + L.MOUTH_CORNERS)]))
        centre_x = float(pts[list(L.MOUTH_CORNERS), 0].mean())
        middle_gap = float(np.interp(centre_x, xs, np.maximum(lower - upper, 0.0)))
        jaw = CHIN_PER_GAP * max(0.0, middle_gap - LIPS_ONLY_GAP * eye_distance)
        jaw_half_width = max(float(abs(pts[397, 0] - pts[172, 0])) / 2, 1.0)
        closing = cls(
            xs,
            upper,
            np.zeros_like(xs),
            outer,
            centre_x,
            jaw,
            jaw_half_width,
            LIP_MARGIN * eye_distance,
            PARTING_BAND * eye_distance,
        )
        gap = np.maximum(lower - upper - closing.jaw_at(xs), 0.0)
        gap[0] = gap[-1] = 0.0  # the corners
        return cls(
            xs,
            upper,
            gap,
            np.maximum(outer, lower),
            centre_x,
            jaw,
            jaw_half_width,
            closing.margin,
            closing.band,
        )

    def jaw_at(self, x: np.ndarray) -> np.ndarray:
        """The jaw's drop at columns x (pixels)."""
        taper = np.clip(1.0 - ((x - self.centre_x) / self.jaw_half_width) ** 2, 0.0, 1.0)
        drop: np.ndarray = self.jaw * taper
        return drop

    def _lines(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """At columns x: the split line, the lips' gap, the jaw's drop, the lower lip's closed outline,
        and the height over which the jaw's drop grows in below the line (0 between the corners:
        the lips part there; beyond them the cheek stretches)."""
        upper = np.interp(x, self.xs, self.upper)  # beyond the corners: the corners' height
        gap = np.interp(x, self.xs, self.gap, left=0.0, right=0.0)
        jaw = self.jaw_at(x)
        outer = np.maximum(np.interp(x, self.xs, self.lip_outer) - jaw - gap, upper)
        beyond = np.maximum(self.xs[0] - x, 0.0) + np.maximum(x - self.xs[-1], 0.0)
        ramp = 4 * self.margin * A.smoothstep(0.0, 2 * self.margin, beyond)
        return upper, gap, jaw, outer, ramp

    def _shifted(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        upper, gap, jaw, outer, ramp = self._lines(x)
        margin = np.maximum(self.margin, 2 * gap)  # a fade no steeper than 1/2: the map never folds
        fade = np.clip((outer + margin - y) / margin, 0.0, 1.0)
        grow = np.clip((y - upper) / np.maximum(ramp, 1e-9), 0.0, 1.0)
        grow = np.where(ramp > 0, grow * grow * (3 - 2 * grow), 1.0)
        return np.where(y > upper, y + jaw * grow + gap * fade, y)

    def source(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Original photo y of closed-photo points (x, y)."""
        upper = np.interp(x, self.xs, self.upper)
        within = (x > self.xs[0]) & (x < self.xs[-1])
        y = np.where(within & (y > upper - self.band) & (y <= upper), upper - self.band, y)
        y = np.where(within & (y > upper) & (y < upper + self.band), upper + self.band, y)
        return self._shifted(x, y)

    def close(self, points: np.ndarray) -> np.ndarray:
        """Closed-photo positions of original photo points: `source` (bands aside) inverted by bisection.

        The map is monotonic down each column; a point in the removed gap lands on the split line.
        """
        p = np.array(points, np.float64)
        x, y = p[:, 0], p[:, 1]
        lo = y - self.jaw - float(self.gap.max(initial=0.0)) - 1.0
        hi = y.copy()
        for _ in range(48):
            mid = (lo + hi) / 2
            above = self._shifted(x, mid) > y
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        p[:, 1] = (lo + hi) / 2
        return p


def _increasing(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(points[:, 0])
    return np.maximum.accumulate(points[order, 0]), points[order, 1]


# ------------------------------------------------------------ photo <-> model


def _complex(points: np.ndarray) -> np.ndarray:
    z: np.ndarray = points[:, 0] + 1j * points[:, 1]
    return z


@dataclass(frozen=True)
class Similarity:
    """model = a * photo + b in complex numbers, with the photo's y axis flipped (it grows down)."""

    a: complex
    b: complex

    @classmethod
    def through(
        cls, photo: tuple[np.ndarray, np.ndarray], model: tuple[np.ndarray, np.ndarray]
    ) -> Similarity:
        q1, q2 = (complex(p[0], -p[1]) for p in photo)
        m1, m2 = (complex(p[0], p[1]) for p in model)
        a = (m2 - m1) / (q2 - q1)
        return cls(a, m1 - a * q1)

    def to_model(self, points: np.ndarray) -> np.ndarray:
        z = self.a * (points[:, 0] - 1j * points[:, 1]) + self.b
        xy: np.ndarray = np.c_[z.real, z.imag]
        return xy

    def to_photo(self, points: np.ndarray) -> np.ndarray:
        q = (_complex(points) - self.b) / self.a
        xy: np.ndarray = np.c_[q.real, -q.imag]
        return xy


def _anchors(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The eyes' midpoint and the mouth's centre (between its corners)."""
    right, left = L.eye_centres(pts)
    return (right + left) / 2, pts[list(L.MOUTH_CORNERS)].mean(axis=0)


# ------------------------------------------------------------------ the fit


def check_photo(photo: np.ndarray) -> np.ndarray:
    img = np.asarray(photo)
    if img.ndim != 3 or img.shape[2] < 3:
        raise InvalidInput("the photo must be a colour or grey image")
    h, w = img.shape[:2]
    if min(h, w) < MIN_PHOTO_SIDE:
        raise InvalidInput(
            f"the photo is too small ({w}x{h}); use at least "
            f"{MIN_PHOTO_SIDE}x{MIN_PHOTO_SIDE} "
            "pixels with the face filling much of it"
        )
    return np.ascontiguousarray(img[..., :3], dtype=np.uint8)


def fit_photo(photo: np.ndarray, what: str = "the photo") -> FaceFit:
    """Fit the generic head to the one face in `photo` ((H, W, 3) uint8 RGB)."""
    img = check_photo(photo)
    pts = L.detect(img, what=what)
    return fit_landmarks(img, pts)


def fit_landmarks(img: np.ndarray, pts: np.ndarray) -> FaceFit:
    """The fit from the photo and its detected landmarks (468, 2) pixels."""
    closing = MouthClosing.from_landmarks(pts)
    closed = closing.close(pts)
    # a dropped jaw pulls the lip corners down by about half its drop: lift them back
    corners = list(L.MOUTH_CORNERS + (L.UPPER_LIP_INNER[0], L.UPPER_LIP_INNER[-1]))
    closed[corners, 1] -= 0.5 * closing.jaw_at(closed[corners, 0])
    closed[list(L.LOWER_LIP_INNER)] = closed[list(L.UPPER_LIP_INNER)]
    generic = generic_landmarks()
    sim = Similarity.through(_anchors(closed), _anchors(generic))
    in_model = sim.to_model(closed)
    parting = in_model[list(PARTING_POINTS)]
    shape = warp_points(in_model, parting).astype(np.float32)
    from .shape import build_warp

    warp = build_warp(shape)
    tone = _skin_tone(img, pts)
    hair = _hair_tone(img, pts)
    # the texture: atlas texel -> rest (x, y) -> fitted (x, y) -> closed photo -> photo
    step = 4
    X, Y = _head_grid(step)
    fitted = warp(np.c_[X.reshape(-1), Y.reshape(-1)])
    closed_px = sim.to_photo(fitted)
    src_y = closing.source(closed_px[:, 0], closed_px[:, 1])
    src = np.c_[closed_px[:, 0], src_y].reshape(X.shape + (2,))
    mask_img = _face_mask(closed, img.shape[1], img.shape[0])
    full = (SIZE, HEAD_WIDTH)
    sx = _upsample(src[..., 0], full)
    sy = _upsample(src[..., 1], full)
    colour = _bilinear(img.astype(np.float32) / 255.0, sx, sy)
    closed_y = _upsample(closed_px[:, 1].reshape(X.shape), full)
    alpha = _bilinear(mask_img[..., None], sx, closed_y)[..., 0]
    inside = (sx >= 0) & (sx <= img.shape[1] - 1) & (sy >= 0) & (sy <= img.shape[0] - 1)
    alpha *= inside
    colour = delight(colour, alpha, tone)
    rows = np.nonzero(alpha.max(axis=1) > 1e-3)[0]
    cols = np.nonzero(alpha.max(axis=0) > 1e-3)[0]
    if rows.size == 0 or cols.size == 0:
        raise InvalidInput("the face in the photo could not be mapped onto the model")
    x0, x1 = int(cols[0]) & ~1, min(HEAD_WIDTH, (int(cols[-1]) + 2) & ~1)
    y0, y1 = int(rows[0]) & ~1, min(SIZE, (int(rows[-1]) + 2) & ~1)
    rgba = np.concatenate([colour, alpha[..., None]], axis=-1)[y0:y1, x0:x1]
    rgba8 = (np.clip(rgba, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    small = (max(1, round((x1 - x0) * CROP_SCALE)), max(1, round((y1 - y0) * CROP_SCALE)))
    crop = np.asarray(Image.fromarray(rgba8, "RGBA").resize(small, Image.Resampling.LANCZOS))
    return FaceFit(shape, tone, hair, (x0, y0, x1, y1), crop)


#: The photo's light is taken out over this scale (atlas pixels; the eyes are about 290 apart).
DELIGHT_SIGMA = 36.0
#: And by at most this factor either way: broad highlights and shadows, not the features.
DELIGHT_LIMIT = 1.3
#: The share of the skin's broad colour cast moved to the tone's.
CAST_REMOVED = 0.8


def delight(colour: np.ndarray, alpha: np.ndarray, tone: tuple[float, float, float]) -> np.ndarray:
    """The photo's skin with its own broad lighting evened out: the renderer lights the face again.

    A photo's highlight on a cheek, lit once more by the renderer's key and
    fill lights, burns out into a pale patch. The brightness of the skin
    (pixels whose hue is the skin tone's) is smoothed over `DELIGHT_SIGMA`
    and every pixel scaled so that smooth brightness becomes the tone's:
    features (brows, lips, eyes, hair) keep their contrast to the skin
    around them.
    """
    rgb = np.asarray(colour, np.float32)
    luminance = rgb.mean(axis=-1)
    target = float(np.mean(tone))
    chroma = rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)
    tone_chroma = np.asarray(tone, np.float32) / max(float(np.sum(tone)), 1e-6)
    skin_like = np.exp(-(((chroma - tone_chroma) ** 2).sum(axis=-1)) / (2 * 0.02**2))
    skin_like *= A.smoothstep(0.5 * target, 0.8 * target, luminance)  # not the brows, eyes, nostrils
    weight = alpha * skin_like
    step = 8
    shade = _blur(luminance[::step, ::step] * weight[::step, ::step], DELIGHT_SIGMA / step)
    norm = _blur(weight[::step, ::step], DELIGHT_SIGMA / step)
    smooth = np.where(norm > 1e-3, shade / np.maximum(norm, 1e-3), target)
    gain = np.clip(target / np.maximum(smooth, 1e-3), 1 / DELIGHT_LIMIT, DELIGHT_LIMIT)
    gain = _upsample(gain, luminance.shape)
    # the broad colour cast too (a highlight's white, a shadow's blue): the local mean hue of the
    # skin is moved to the tone's, the hue's finer variations (lips, cheeks' blush) kept
    loose = alpha * np.exp(-(((chroma - tone_chroma) ** 2).sum(axis=-1)) / (2 * 0.06**2))
    loose = loose * A.smoothstep(0.5 * target, 0.8 * target, luminance)
    w = _blur(loose[::step, ::step], DELIGHT_SIGMA / step)
    cast = (
        np.stack(
            [_blur((chroma[..., k] * loose)[::step, ::step], DELIGHT_SIGMA / step) for k in range(3)], axis=-1
        )
        / np.maximum(w, 1e-3)[..., None]
    )
    cast = np.where((w > 1e-3)[..., None], cast, tone_chroma)
    shift = np.stack([_upsample(tone_chroma[k] - cast[..., k], luminance.shape) for k in range(3)], axis=-1)
    rgb = rgb + (CAST_REMOVED * shift * alpha[..., None]) * rgb.sum(axis=-1, keepdims=True)
    delit: np.ndarray = np.maximum(rgb, 0.0) * gain[..., None].astype(np.float32)
    return delit


def _blur(values: np.ndarray, sigma: float) -> np.ndarray:
    """A separable Gaussian blur, edges padded by reflection."""
    radius = max(1, int(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    out = np.pad(values, radius, mode="reflect")
    out = np.apply_along_axis(lambda r: np.convolve(r, kernel, mode="valid"), 1, out)
    return np.apply_along_axis(lambda c: np.convolve(c, kernel, mode="valid"), 0, out)


def _face_mask(closed: np.ndarray, width: int, height: int) -> np.ndarray:
    """1 inside the face's outline (pulled in a little), fading to 0 over its edge; float32."""
    oval = closed[list(L.FACE_OVAL)]
    right, left = L.eye_centres(closed)
    eye_distance = float(np.linalg.norm(left - right))
    centre = oval.mean(axis=0)
    shrunk = centre + (oval - centre) * 0.95
    img = Image.new("L", (width, height), 0)
    ImageDraw.Draw(img).polygon([(float(x), float(y)) for x, y in shrunk], fill=255)
    img = img.filter(ImageFilter.GaussianBlur(radius=max(1.0, 0.09 * eye_distance)))
    return np.asarray(img, np.float32) / 255.0


def _skin_tone(img: np.ndarray, pts: np.ndarray) -> tuple[float, float, float]:
    """The median colour of the cheeks and the forehead."""
    right, left = L.eye_centres(pts)
    r = max(2, int(0.08 * np.linalg.norm(left - right)))
    samples = []
    for index in (50, 280, 151):  # cheeks under the eyes, the forehead
        x, y = (int(round(v)) for v in pts[index])
        patch = img[max(0, y - r) : y + r, max(0, x - r) : x + r].reshape(-1, 3)
        samples.append(patch)
    tone = np.median(np.concatenate(samples), axis=0) / 255.0
    return (float(tone[0]), float(tone[1]), float(tone[2]))


def _hair_tone(img: np.ndarray, pts: np.ndarray) -> tuple[float, float, float]:
    """The median colour just above the forehead's top (the hair, or the background if bald)."""
    right, left = L.eye_centres(pts)
    eye_distance = float(np.linalg.norm(left - right))
    up = pts[10] - pts[168]
    up /= max(float(np.linalg.norm(up)), 1e-9)
    x, y = (int(round(v)) for v in pts[10] + up * 0.3 * eye_distance)
    r = max(2, int(0.1 * eye_distance))
    patch = img[max(0, y - r) : max(1, y + r), max(0, x - r) : max(1, x + r)].reshape(-1, 3)
    if patch.size == 0:
        return (float(HAIR[0]), float(HAIR[1]), float(HAIR[2]))
    colour = np.median(patch, axis=0) / 255.0
    return (float(colour[0]), float(colour[1]), float(colour[2]))


def _upsample(values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resampling of a coarse grid of texel-centre values to `shape` (rows, cols)."""
    h, w = values.shape
    rows, cols = shape
    ys = np.clip((np.arange(rows) + 0.5) / rows * h - 0.5, 0, h - 1)
    xs = np.clip((np.arange(cols) + 0.5) / cols * w - 0.5, 0, w - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    top = values[y0][:, x0] * (1 - fx) + values[y0][:, x1] * fx
    bottom = values[y1][:, x0] * (1 - fx) + values[y1][:, x1] * fx
    resampled: np.ndarray = top * (1 - fy) + bottom * fy
    return resampled


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    xi = np.clip(x, 0, w - 1)
    yi = np.clip(y, 0, h - 1)
    x0, y0 = np.floor(xi).astype(int), np.floor(yi).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (xi - x0)[..., None], (yi - y0)[..., None]
    sampled: np.ndarray = (
        img[y0, x0] * (1 - fx) * (1 - fy)
        + img[y0, x1] * fx * (1 - fy)
        + img[y1, x0] * (1 - fx) * fy
        + img[y1, x1] * fx * fy
    )
    return sampled


# ------------------------------------------------- the default head's landmarks


def landmarks_in_model(
    pixels: np.ndarray, positions: np.ndarray, skin: np.ndarray, camera: Camera, width: int, height: int
) -> np.ndarray:
    """Model (x, y) of the skin seen at each pixel: the nearest front-facing skin vertices."""
    front = skin & (positions[:, 2] > 0.2)
    pts = positions[front]
    projected = camera.project(pts, width, height)
    out = np.empty((len(pixels), 2))
    for i, p in enumerate(np.asarray(pixels, np.float64)):
        d2 = ((projected - p) ** 2).sum(axis=1)
        near = np.argsort(d2)[:12]
        depth = pts[near, 2]
        near = near[depth >= depth.max() - 0.08]  # the visible surface, not one behind it
        w = 1.0 / (np.sqrt(d2[near]) + 0.3)
        out[i] = (pts[near, :2] * w[:, None]).sum(axis=0) / w.sum()
    return out


def measure_generic_landmarks(width: int = 1280, height: int = 960) -> np.ndarray:
    """Detect the landmarks on a render of the default head: (468, 2) model (x, y)."""
    from .model import FaceModel
    from .renderer import FaceRenderer

    model = FaceModel()
    with FaceRenderer(width, height, model=model) as renderer:
        rgb = renderer.render({})
    pixels = L.detect(rgb, what="the default head")
    return landmarks_in_model(
        pixels, model.rest_positions, model.mesh.mask("skin"), renderer.camera, width, height
    )
