"""The parts besides the skin: eyes and lids, teeth, tongue, mouth cavity, neck, torso."""

from __future__ import annotations

import numpy as np

from . import anatomy as A
from .mesh import MeshPart, grid_triangles

UPPER_LID_OPEN_DEG = 26.0  # elevation of the upper lid's edge over the pupil, open
LOWER_LID_EDGE_DEG = -24.0  # and of the lower lid's
LID_CORNER_DEG = -2.0  # where both edges meet at the eye's corners (an almond, not a slot)
LID_SPAN_DEG = 70.0  # azimuth of the corners


def lid_edge_deg(azimuth_deg: np.ndarray, upper: bool) -> np.ndarray:
    """Elevation of a lid's edge across the eye: arched in the middle, meeting at the corners."""
    s = np.clip(np.abs(azimuth_deg) / LID_SPAN_DEG, 0.0, 1.0)
    middle = UPPER_LID_OPEN_DEG if upper else LOWER_LID_EDGE_DEG
    edge: np.ndarray = LID_CORNER_DEG + (middle - LID_CORNER_DEG) * (1 - s**2) ** 0.7
    return edge


def _shell(centre: np.ndarray, radius: float, elevations: np.ndarray, azimuths: np.ndarray) -> np.ndarray:
    """Points of a sphere patch: elevation about the x axis (0 = facing +z), azimuth about y."""
    E, Z = np.meshgrid(elevations, azimuths, indexing="ij")
    d = np.stack([np.cos(E) * np.sin(Z), np.sin(E), np.cos(E) * np.cos(Z)], -1)
    points: np.ndarray = (centre + radius * d).reshape(-1, 3)
    return points


def eye_centres(skin_z_at_eye: float) -> np.ndarray:
    z = skin_z_at_eye + A.EYE_PROTRUSION - A.EYE_RADIUS
    return np.array([[-A.EYE_X, A.EYE_Y, z], [A.EYE_X, A.EYE_Y, z]], np.float32)


def eyeball(centre: np.ndarray) -> MeshPart:
    """A sphere whose front carries the iris and pupil (tile "eye", centred on +z)."""
    el = np.linspace(-np.pi / 2, np.pi / 2, 22)
    az = np.linspace(-np.pi, np.pi, 30)
    pos = _shell(centre, A.EYE_RADIUS, el, az)
    d = (pos - centre) / A.EYE_RADIUS
    # planar map of the front hemisphere; the back never shows
    uv = A.tile_uv("eye", 0.5 + 0.5 * d[:, 0], 0.5 - 0.5 * d[:, 1])
    tris = grid_triangles(el.size, az.size, wrap=False)
    return MeshPart("eye", pos, uv, tris, specular=0.9)


def eyelid(centre: np.ndarray, eye: int, upper: bool) -> MeshPart:
    """A shell just outside the eyeball, its edge arched; the upper lid turns down about the eye to blink.

    To close, each column of the upper lid turns until its edge reaches the
    lower lid's edge: the lids meet along the whole eye, not just the middle.
    """
    az_deg = np.linspace(-86, 86, 30)
    rows = 18 if upper else 14
    t = np.linspace(0.0, 1.0, rows)[:, None]
    edge = lid_edge_deg(az_deg, upper)[None, :]
    far = 100.0 if upper else -100.0
    el_deg = edge + (far - edge) * t  # (rows, columns): edge row first
    radius = A.EYE_RADIUS * (1.07 if upper else 1.045)
    E, Z = np.radians(el_deg), np.radians(np.broadcast_to(az_deg, el_deg.shape))
    d = np.stack([np.cos(E) * np.sin(Z), np.sin(E), np.cos(E) * np.cos(Z)], -1).reshape(-1, 3)
    pos = centre + radius * d
    S = np.broadcast_to((az_deg - az_deg[0]) / (az_deg[-1] - az_deg[0]), el_deg.shape)
    uv = A.tile_uv("lid", S.reshape(-1), np.broadcast_to(t, el_deg.shape).reshape(-1))
    tris = grid_triangles(rows, az_deg.size, wrap=False)
    name = "upper_lid" if upper else "lower_lid"
    turn = None
    if upper:
        closing = lid_edge_deg(az_deg, True) - (lid_edge_deg(az_deg, False) - 2.0)
        turn = np.broadcast_to(closing[None, :], el_deg.shape).reshape(-1)
    return MeshPart(
        name,
        pos,
        uv,
        tris,
        specular=0.2,
        eye_index=np.full(pos.shape[0], eye, np.int8),
        closed=False,
        blink_turn=turn,
    )


def teeth(front_z: float, upper: bool) -> MeshPart:
    """A curved band of teeth following the dental arch, facing forward."""
    half_width = 0.2 if upper else 0.18
    depth = 0.2 if upper else 0.19
    psi = np.linspace(-1.35, 1.35, 40)
    if upper:
        ys = np.linspace(A.MOUTH_Y + 0.10, A.MOUTH_Y - 0.03, 10)
    else:  # their edges rise behind the upper ones (the overbite): they show over the lower lip
        ys = np.linspace(A.MOUTH_Y + 0.008, A.MOUTH_Y - 0.11, 10)
    z0 = front_z - (0.0 if upper else 0.03)
    Y, PSI = np.meshgrid(ys, psi, indexing="ij")
    X = half_width * np.sin(PSI)
    Z = z0 - depth * (1 - np.cos(PSI))
    pos = np.stack([X, Y, Z], -1).reshape(-1, 3)
    s = (PSI.reshape(-1) - psi[0]) / (psi[-1] - psi[0])
    t = np.linspace(0.0, 1.0, ys.size)
    T = np.broadcast_to(t[:, None], Y.shape).reshape(-1)
    # the tile: upper gum, upper edge | lower edge, lower gum; rows run from the top down
    uv = A.tile_uv("teeth", s, 0.5 * T if upper else 0.5 + 0.5 * T)
    tris = grid_triangles(ys.size, psi.size, wrap=False)
    jaw = None if upper else np.ones(pos.shape[0], np.float32)
    name = "upper_teeth" if upper else "lower_teeth"
    return MeshPart(name, pos, uv, tris, jaw_weight=jaw, occlusion=0.75, specular=0.35, closed=False)


def tongue(front_z: float) -> MeshPart:
    centre = np.array([0.0, A.MOUTH_Y - 0.085, front_z - 0.25])
    el = np.linspace(0.0, np.pi / 2, 12)
    az = np.linspace(-np.pi / 2, np.pi / 2, 28)
    E, Z = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.sin(Z), np.sin(E), np.cos(E) * np.cos(Z)], -1).reshape(-1, 3)
    pos = centre + d * np.array([0.155, 0.055, 0.2])
    uv = A.tile_uv("tongue", 0.5 + 0.5 * d[:, 0], 0.5 - 0.5 * d[:, 2])
    tris = grid_triangles(el.size, az.size, wrap=False)
    return MeshPart(
        "tongue", pos, uv, tris, jaw_weight=np.ones(pos.shape[0], np.float32), occlusion=0.45, closed=False
    )


def cavity(front_z: float) -> MeshPart:
    """The back half of an ellipsoid behind the lips: what shows through an open mouth."""
    centre = np.array([0.0, A.MOUTH_Y - 0.03, front_z - 0.05])
    el = np.linspace(-np.pi / 2, np.pi / 2, 20)
    az = np.linspace(np.pi / 2, 3 * np.pi / 2, 28)
    E, Z = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.sin(Z), np.sin(E), np.cos(E) * np.cos(Z)], -1).reshape(-1, 3)
    pos = centre + d * np.array([0.27, 0.19, 0.45])
    uv = A.tile_uv("tongue", 0.5 + 0.3 * d[:, 0], 0.97 - 0.02 * d[:, 1])
    # the back wall stretches between the skull (top) and the jaw (bottom)
    jaw = A.smoothstep(0.12, -0.16, pos[:, 1] - centre[1]).astype(np.float32)
    tris = grid_triangles(el.size, az.size, wrap=False)
    return MeshPart("cavity", pos, uv, tris, jaw_weight=jaw, occlusion=0.3, specular=0.0, closed=False)


def neck() -> MeshPart:
    ys = np.linspace(-0.55, -1.85, 10)
    az = np.linspace(-np.pi, np.pi, 32, endpoint=False)
    Y, Z = np.meshgrid(ys, az, indexing="ij")
    flare = 1 + 0.3 * A.smoothstep(-1.3, -1.75, Y)
    x = 0.5 * flare * np.sin(Z)
    z = -0.1 + 0.46 * flare * np.cos(Z)
    pos = np.stack([x, Y, z], -1).reshape(-1, 3)
    uv = A.tile_uv("neck", (Z.reshape(-1) + np.pi) / (2 * np.pi), (Y.reshape(-1) + 0.55) / -1.3)
    tris = grid_triangles(ys.size, az.size, wrap=True)
    return MeshPart("neck", pos, uv, tris, specular=0.08)


def torso() -> MeshPart:
    """Shoulders and chest in a sweater, with a round neckline."""
    ys = np.linspace(-1.28, -3.2, 18)
    az = np.linspace(-np.pi, np.pi, 40, endpoint=False)
    Y, Z = np.meshgrid(ys, az, indexing="ij")
    spread = A.smoothstep(-1.28, -1.78, Y)
    rx = 0.6 + 1.3 * np.sqrt(spread)
    rz = 0.55 + 0.12 * spread
    drop = 0.25 * (1 - spread) * (np.sin(Z) ** 2)  # the neckline dips toward the shoulders
    x = rx * np.sign(np.sin(Z)) * np.abs(np.sin(Z)) ** 0.8
    z = -0.1 + rz * np.cos(Z)
    pos = np.stack([x, Y - drop, z], -1).reshape(-1, 3)
    uv = A.tile_uv("cloth", (Z.reshape(-1) + np.pi) / (2 * np.pi), (Y.reshape(-1) + 1.28) / -1.92)
    tris = grid_triangles(ys.size, az.size, wrap=True)
    return MeshPart("torso", pos, uv, tris, specular=0.05)


def ear_relief(u: np.ndarray, v: np.ndarray, r: np.ndarray) -> np.ndarray:
    """How far the ear's surface stands out at local (u forward, v up; r = 1 on its outline).

    The rolled rim of the helix, the groove inside it, the antihelix's ridge
    and the bowl of the concha in front of it; no rim round the lobe.
    """
    lobe = A.smoothstep(-0.10, -0.18, v)  # the lobe: soft, no rim
    back = 0.5 - 0.5 * u / 0.15  # the ear stands off the head more at its back
    h: np.ndarray = 0.012 + 0.045 * back * np.clip(r, 0.0, 1.0)
    h += 0.026 * np.exp(-(((r - 0.86) / 0.07) ** 2)) * (1 - lobe)  # helix
    h -= 0.012 * np.exp(-(((r - 0.70) / 0.05) ** 2)) * (1 - lobe)  # scapha
    h += 0.014 * np.exp(-(((r - 0.52) / 0.07) ** 2)) * A.smoothstep(-0.1, 0.05, v)  # antihelix
    h -= 0.032 * np.exp(-(((u - 0.03) / 0.055) ** 2) - ((v + 0.02) / 0.075) ** 2)  # concha
    return h


def ear(side: int) -> MeshPart:
    """An ear on the side of the head (side = +1 left, -1 right): rim, ridges and bowl in relief."""
    rings = np.linspace(0.0, 1.0, 14)
    angles = np.linspace(-np.pi, np.pi, 36, endpoint=False)
    R, T = np.meshgrid(rings, angles, indexing="ij")
    u = 0.15 * R * np.cos(T)
    v = 0.28 * R * np.sin(T)
    u = np.where(v < 0, u * (1 - 0.25 * (-v / 0.28)), u)  # the lobe is narrower
    out = ear_relief(u, v, R)
    local = np.stack([out.reshape(-1), v.reshape(-1), u.reshape(-1)], -1)
    tilt = np.radians(12.0)  # ears lean back a little
    y = local[:, 1] * np.cos(tilt) - local[:, 2] * np.sin(tilt)
    z = local[:, 1] * np.sin(tilt) + local[:, 2] * np.cos(tilt)
    pos = np.stack([side * (0.825 + local[:, 0]), -0.06 + y, -0.07 + z], -1)
    s, t = 0.5 + 0.4 * u.reshape(-1) / 0.15, 0.55 + 0.35 * (0.5 - 0.5 * v.reshape(-1) / 0.28)
    uv = A.tile_uv("neck", s, t)
    tris = grid_triangles(rings.size, angles.size, wrap=True)
    return MeshPart("ear", pos, uv, tris, specular=0.1, closed=False)
