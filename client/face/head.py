"""The skin: a sculpted parametric head with lips that part.

The head is a surface of revolution about the y axis (rows by polar angle,
columns by azimuth), whose cross-sections follow width and depth profiles
of a real head, then sculpted with smooth bumps and hollows: eye sockets,
brow ridge, nose, cheeks, the dental arch, lips, chin. Rows and columns are
denser around the mouth and eyes, where the surface moves most.

The lips part along one row of the grid: between the lip corners that row is
duplicated, the upper copy belonging to the upper lip and the lower copy to
the lower lip, so the jaw and the lip muscles can pull them apart. At rest
the two copies coincide and the mouth is closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import anatomy as A
from .mesh import MeshPart, grid_triangles

Y_CENTRE, Y_RADIUS = 0.075, 1.175  # y = Y_CENTRE + Y_RADIUS cos(phi): top 1.25, bottom -1.10
COLUMNS = 112


@dataclass
class SkinSurface:
    part: MeshPart
    seam_row: int
    seam_columns: np.ndarray  # grid columns whose parting-line vertex is duplicated
    seam_copies: np.ndarray  # vertex index of each lower copy


def _profile(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half-width, front depth and back depth of the head's cross-section at height y."""
    ys = np.linspace(-1.10, 1.25, 800)
    e = np.clip((ys - 0.25) / 1.0, 0.0, 1.0)
    dome = np.sqrt(np.clip(1 - e**2, 0.0, 1.0))
    low_y = [-1.10, -1.06, -1.0, -0.92, -0.8, -0.6, -0.4, -0.2, 0.0, 0.25]
    width_pts = [0.0, 0.26, 0.41, 0.52, 0.605, 0.69, 0.74, 0.772, 0.79, 0.80]
    front_pts = [0.0, 0.40, 0.62, 0.77, 0.85, 0.89, 0.91, 0.92, 0.93, 0.93]
    back_pts = [0.0, 0.2, 0.32, 0.42, 0.52, 0.63, 0.74, 0.86, 0.97, 1.02]
    width = np.where(ys >= 0.25, 0.80 * dome, np.interp(ys, low_y, width_pts))
    front = np.where(ys >= 0.25, 0.93 * dome, np.interp(ys, low_y, front_pts))
    back = np.where(ys >= 0.25, 1.02 * dome, np.interp(ys, low_y, back_pts))
    kernel = np.hanning(41)
    kernel /= kernel.sum()
    out = []
    for prof in (width, front, back):
        padded = np.pad(prof, 20, mode="edge")
        smooth = np.convolve(padded, kernel, mode="valid")
        smooth[0] = smooth[-1] = 0.0
        out.append(np.interp(y, ys, smooth))
    return out[0], out[1], out[2]


def _gauss(x: np.ndarray, y: np.ndarray, x0: float, y0: float, sx: float, sy: float) -> np.ndarray:
    bump: np.ndarray = np.exp(-((x - x0) ** 2) / (2 * sx * sx) - ((y - y0) ** 2) / (2 * sy * sy))
    return bump


def _lip_profile(u: np.ndarray, fullness: float) -> np.ndarray:
    """Forward bulge of a lip across its height: u = 0 at the parting line, 1 at its outline.

    Rolled in at the parting line, fullest about a third of the way out.
    """
    u = np.maximum(u, 0.0)
    bulge: np.ndarray = fullness * (1 - np.exp(-u / 0.12)) * np.exp(-((u / 0.95) ** 2)) - 0.022 * np.exp(
        -u / 0.06
    )
    return bulge


def sculpt(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Forward displacement of the face's front at model (x, y)."""
    ax = np.abs(x)
    dz = np.zeros_like(x)
    dz -= 0.105 * _gauss(ax, y, A.EYE_X, A.EYE_Y - 0.005, 0.115, 0.072)  # eye sockets
    brow_ridge = np.exp(-((y - A.BROW_Y) ** 2) / (2 * 0.045**2)) * np.exp(-(x**2) / (2 * 0.32**2))
    dz += 0.05 * brow_ridge
    dz -= 0.02 * _gauss(ax, y, 0.0, A.BROW_Y - 0.03, 0.04, 0.04)  # glabella dip
    dz -= 0.035 * _gauss(ax, y, 0.62, 0.32, 0.1, 0.15)  # temples
    # the nose: a ridge growing from the bridge to the tip, then the wings
    ny = [-0.40, -0.34, -0.30, -0.26, -0.22, -0.12, 0.0, 0.1, 0.18, 0.26]
    height = np.interp(y, ny, [0.0, 0.05, 0.17, 0.255, 0.27, 0.22, 0.15, 0.095, 0.06, 0.0])
    width = np.interp(y, ny, [0.06, 0.07, 0.085, 0.08, 0.07, 0.058, 0.05, 0.048, 0.05, 0.06])
    dz += height * np.exp(-(x**2) / (2 * width**2))
    dz += 0.04 * _gauss(x, y, 0.0, -0.235, 0.05, 0.04)  # tip
    dz += 0.075 * _gauss(ax, y, 0.085, -0.285, 0.04, 0.035)  # wings (alae)
    dz += 0.055 * _gauss(ax, y, 0.40, -0.10, 0.12, 0.10)  # cheekbones
    dz += 0.02 * _gauss(ax, y, 0.28, -0.34, 0.1, 0.1)  # cheeks
    dz += 0.10 * _gauss(x, y, 0.0, A.MOUTH_Y, 0.21, 0.16)  # dental arch
    dz -= (
        0.012
        * np.exp(-(x**2) / (2 * 0.014**2))
        * A.smoothstep(A.MOUTH_Y + 0.06, A.MOUTH_Y + 0.11, y)
        * (1 - A.smoothstep(-0.36, -0.32, y))
    )  # philtrum
    # the lips
    taper = np.clip(1 - (ax / (A.MOUTH_HALF_WIDTH * 1.04)) ** 4, 0.0, 1.0)
    above = y >= A.MOUTH_Y
    u_up = (y - A.MOUTH_Y) / np.maximum(A.upper_lip_outline(x), 0.02)
    u_low = (A.MOUTH_Y - y) / np.maximum(A.lower_lip_outline(x), 0.02)
    dz += np.where(above, _lip_profile(u_up, 0.055), _lip_profile(u_low, 0.07)) * taper
    dz -= 0.03 * _gauss(x, y, 0.0, A.MOUTH_Y - 0.175, 0.13, 0.03)  # fold under the lower lip
    dz += 0.075 * _gauss(x, y, 0.0, -0.86, 0.12, 0.085)  # chin
    return dz


def _rows() -> tuple[np.ndarray, int]:
    """Polar angles of the grid rows, denser over the face, with the parting line as an exact row."""
    phi_m = float(np.arccos((A.MOUTH_Y - Y_CENTRE) / Y_RADIUS))
    fine = 0.017
    below = int(round(0.42 / fine))
    above = int(round(0.78 / fine))
    band = phi_m + fine * np.arange(-above, below + 1)
    top = np.linspace(0.0, band[0], 18, endpoint=False)
    bottom = np.linspace(band[-1], np.pi, 10)[1:]
    return np.concatenate([top, band, bottom]), 18 + above


def _columns() -> np.ndarray:
    s = np.linspace(-1.0, 1.0, COLUMNS + 1)[:-1]
    return np.pi * (0.3 * s + 0.7 * s**3)


def build_skin() -> SkinSurface:
    phi, seam_row = _rows()
    theta = _columns()
    P, T = np.meshgrid(phi, theta, indexing="ij")
    y = Y_CENTRE + Y_RADIUS * np.cos(P)
    w, zf, zb = _profile(y)
    sin_t, cos_t = np.sin(T), np.cos(T)
    x = w * sin_t
    z = np.where(cos_t > 0, zf * cos_t * (1 + 0.16 * sin_t**2), zb * cos_t)
    front = A.smoothstep(0.15, 0.55, cos_t)
    z = z + sculpt(x, y) * front
    # hair stands out from the scalp; the back of the head is all hair down to the nape
    back = A.smoothstep(-0.05, -0.2, cos_t) * A.smoothstep(-0.5, -0.3, y)
    hair = np.maximum(A.hair_amount(x, y) * (cos_t > -0.05), back)
    radial = np.stack([x, (y - 0.1) * 0.8, z], -1)
    radial /= np.maximum(np.linalg.norm(radial, axis=-1, keepdims=True), 1e-9)
    x, y, z = (c + 0.045 * hair * radial[..., k] for k, c in enumerate((x, y, z)))
    rows, cols = P.shape
    positions = np.stack([x, y, z], -1).reshape(-1, 3).astype(np.float32)
    uvs = A.head_uv(positions[:, 0], positions[:, 1])
    # the back maps onto the painted hair above the forehead
    back_uv = A.head_uv(0.8 * positions[:, 0], 1.0 + 0.12 * (positions[:, 1] / 1.3))
    nape_uv = A.head_uv(0.5 * positions[:, 0], np.full(positions.shape[0], -1.12, np.float32))
    behind = (cos_t < -0.05).reshape(-1)
    nape = behind & (positions[:, 1] < -0.4)
    uvs = np.where((behind & ~nape)[:, None], back_uv, np.where(nape[:, None], nape_uv, uvs))
    triangles = grid_triangles(rows, cols, wrap=True, mirror_from=cols // 2)

    # the parting line: duplicate the row between the corners, lower triangles use the copies
    seam_x = x[seam_row]
    seam_columns = np.nonzero((np.abs(seam_x) < A.MOUTH_HALF_WIDTH) & (cos_t[seam_row] > 0))[0]
    originals = seam_row * cols + seam_columns
    copies = positions.shape[0] + np.arange(seam_columns.size)
    remap = np.arange(positions.shape[0] + copies.size)
    remap[originals] = copies
    block = slice(seam_row * cols * 2, (seam_row + 1) * cols * 2)
    triangles[block] = remap[triangles[block]]
    positions = np.concatenate([positions, positions[originals]])
    uvs = np.concatenate([uvs, uvs[originals]])

    # which side of the parting line: sharp between the corners, a smooth band beyond them
    d = A.MOUTH_Y - positions[:, 1]
    d[originals] = -0.01
    d[copies] = 0.01
    lateral = A.smoothstep(0.55 * A.MOUTH_HALF_WIDTH, 1.6 * A.MOUTH_HALF_WIDTH, np.abs(positions[:, 0]))
    band = 1e-3 + 0.12 * lateral
    lower = A.smoothstep(-band, band, d)
    # along the parting line the lips part like an ellipse: fully in the middle, not at all at the corners
    open_share = np.clip(1 - (positions[originals, 0] / A.MOUTH_HALF_WIDTH) ** 2, 0.0, 1.0) ** 0.6
    lower[copies] = 0.5 + 0.5 * open_share
    lower[originals] = 0.5 - 0.5 * open_share
    ahead_of_joint = A.smoothstep(-0.15, 0.35, positions[:, 2])  # the back of the head stays put
    jaw = lower * ahead_of_joint
    part = MeshPart("skin", positions, uvs, triangles, jaw_weight=jaw, lower=lower, specular=0.12)
    return SkinSurface(part, seam_row, seam_columns, copies)


def surface_z(skin: MeshPart, x: float, y: float, radius: float = 0.02) -> float:
    """The skin's front depth near model (x, y), for placing parts on it."""
    p = skin.positions
    near = (np.abs(p[:, 0] - x) < radius) & (np.abs(p[:, 1] - y) < radius) & (p[:, 2] > 0)
    if not near.any():
        raise ValueError(f"no skin near ({x}, {y})")
    return float(p[near, 2].max())
