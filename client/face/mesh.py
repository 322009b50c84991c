"""Mesh parts and how they are put together into one vertex array.

The face is drawn in one call: every part (skin, eyes, lids, teeth, tongue,
mouth cavity, neck, torso) is a `MeshPart`, and `assemble` concatenates them
into a `FaceMesh`. Each vertex carries what the deformation needs: its jaw
weight (how much it follows the jaw's rotation), whether muscles may move it
(skin only), which side of the lip parting line it lies on, and, for the upper eyelids, the eye it
turns about when blinking.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: Part names, in drawing order; the index is the per-vertex part id.
PART_NAMES: tuple[str, ...] = (
    "skin",
    "eye",
    "upper_lid",
    "lower_lid",
    "upper_teeth",
    "lower_teeth",
    "tongue",
    "cavity",
    "neck",
    "torso",
    "ear",
)
PART_ID = {name: i for i, name in enumerate(PART_NAMES)}


@dataclass
class MeshPart:
    """One surface: vertices with uv and per-vertex attributes, and triangles."""

    name: str
    positions: np.ndarray  # (V, 3) float32
    uvs: np.ndarray  # (V, 2) float32 texture atlas coordinates
    triangles: np.ndarray  # (F, 3) int32, local indices
    jaw_weight: np.ndarray | None = None  # (V,) 0 = fixed to the skull, 1 = moves with the jaw
    lower: np.ndarray | None = None  # (V,) 0 above the lip parting line, 1 below (smooth off the mouth)
    occlusion: float = 1.0  # ambient light reaching the part: the mouth interior is in shadow
    closed: bool = True  # seen from outside only: drawn with back faces culled
    specular: float = 0.15
    eye_index: np.ndarray | None = None  # (V,) -1 or the eye a lid vertex turns about
    blink_turn: np.ndarray | None = None  # (V,) degrees an upper-lid vertex turns down at BLINK = 1


@dataclass
class FaceMesh:
    """Every part in one array set, ready for the GPU and the muscles."""

    positions: np.ndarray  # (V, 3) float32, rest pose
    uvs: np.ndarray  # (V, 2) float32
    triangles: np.ndarray  # (F, 3) int32
    part: np.ndarray  # (V,) int8 index into PART_NAMES
    jaw_weight: np.ndarray  # (V,) float32
    lower: np.ndarray  # (V,) float32, 1 below the lip parting line
    material: np.ndarray  # (V, 2) float32: occlusion, specular
    eye_index: np.ndarray  # (V,) int8
    blink_turn: np.ndarray  # (V,) float32 degrees
    part_ranges: dict[str, tuple[int, int]] = field(default_factory=dict)
    #: triangles of closed parts come first (drawn with back-face culling), open parts after
    closed_triangles: int = 0
    #: the closed triangles facing forward come first: the rest (rest normal z < BACK_FACING_Z)
    #: never shows to a camera within BACK_SKIP_DEGREES of straight ahead
    front_closed_triangles: int = 0

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    def mask(self, *names: str) -> np.ndarray:
        ids = [PART_ID[n] for n in names]
        return np.isin(self.part, ids)


#: Rest normals with z below this point backward...
BACK_FACING_Z = -0.5
#: ...and face away from any camera within this angle of the +z axis (60 degrees of cone,
#: less 10 for the perspective spread over the head at the default distance and 10 for motion).
BACK_SKIP_DEGREES = 10.0


def grid_triangles(rows: int, cols: int, wrap: bool, mirror_from: int | None = None) -> np.ndarray:
    """Two triangles per cell of a rows x cols vertex grid (row-major); `wrap` closes the columns.

    Cells from column `mirror_from` on are split along the other diagonal, so
    a grid symmetric about that column is triangulated symmetrically too.
    """
    r = np.arange(rows - 1)[:, None]
    c = np.arange(cols if wrap else cols - 1)[None, :]
    c1 = (c + 1) % cols
    a = np.broadcast_to(r * cols + c, (rows - 1, c.shape[1]))
    b = np.broadcast_to(r * cols + c1, a.shape)
    d = np.broadcast_to((r + 1) * cols + c, a.shape)
    e = np.broadcast_to((r + 1) * cols + c1, a.shape)
    first, second = np.stack([a, d, b], -1), np.stack([b, d, e], -1)
    if mirror_from is not None:
        flip = np.broadcast_to(c >= mirror_from, a.shape)[..., None]
        first = np.where(flip, np.stack([a, d, e], -1), first)
        second = np.where(flip, np.stack([a, e, b], -1), second)
    tris = np.stack([first, second], axis=2)
    return tris.reshape(-1, 3).astype(np.int32)


def assemble(parts: Sequence[MeshPart]) -> FaceMesh:
    """Concatenate parts into one `FaceMesh` (triangle indices rebased)."""
    positions, uvs, closed, open_, part, jaw, lower, material, eye, turn = ([] for _ in range(10))
    ranges: dict[str, tuple[int, int]] = {}
    base = 0
    for p in parts:
        n = p.positions.shape[0]
        positions.append(p.positions.astype(np.float32))
        uvs.append(p.uvs.astype(np.float32))
        if p.closed:
            closed.append(outward(p.positions, p.triangles.astype(np.int32)) + base)
        else:
            open_.append(p.triangles.astype(np.int32) + base)
        part.append(np.full(n, PART_ID[p.name], np.int8))
        jaw.append(np.zeros(n, np.float32) if p.jaw_weight is None else p.jaw_weight.astype(np.float32))
        lower.append(np.zeros(n, np.float32) if p.lower is None else p.lower.astype(np.float32))
        material.append(np.tile(np.array([[p.occlusion, p.specular]], np.float32), (n, 1)))
        eye.append(np.full(n, -1, np.int8) if p.eye_index is None else p.eye_index.astype(np.int8))
        turn.append(np.zeros(n, np.float32) if p.blink_turn is None else p.blink_turn.astype(np.float32))
        ranges[p.name] = (base, base + n) if p.name not in ranges else (ranges[p.name][0], base + n)
        base += n
    closed_all = np.concatenate(closed)
    all_positions = np.concatenate(positions)
    facing_back = _normal_z(all_positions, closed_all) < BACK_FACING_Z
    closed_all = np.concatenate([closed_all[~facing_back], closed_all[facing_back]])
    return FaceMesh(
        positions=all_positions,
        uvs=np.concatenate(uvs),
        triangles=np.concatenate([closed_all] + open_),
        part=np.concatenate(part),
        jaw_weight=np.concatenate(jaw),
        lower=np.concatenate(lower),
        material=np.concatenate(material),
        eye_index=np.concatenate(eye),
        blink_turn=np.concatenate(turn),
        part_ranges=ranges,
        closed_triangles=int(closed_all.shape[0]),
        front_closed_triangles=int(np.count_nonzero(~facing_back)),
    )


def _normal_z(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    p0, p1, p2 = (positions[triangles[:, k]] for k in range(3))
    n = np.cross(p1 - p0, p2 - p0)
    normal_z: np.ndarray = n[:, 2] / np.maximum(np.linalg.norm(n, axis=1), 1e-12)
    return normal_z


def outward(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The triangles wound counter-clockwise seen from outside (most face away from the centroid)."""
    p0, p1, p2 = (positions[triangles[:, k]] for k in range(3))
    normal = np.cross(p1 - p0, p2 - p0)
    centre = (p0 + p1 + p2) / 3 - positions.mean(axis=0)
    if float(np.einsum("ij,ij->", normal, centre)) < 0:
        return triangles[:, ::-1].copy()
    return triangles


def vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit length; zero-area fans get +z)."""
    p0 = positions[triangles[:, 0]]
    p1 = positions[triangles[:, 1]]
    p2 = positions[triangles[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)
    n = positions.shape[0]
    flat = triangles.reshape(-1)
    # np.bincount over the corners: much faster than np.add.at
    out = np.empty((n, 3), np.float32)
    for k in range(3):
        w = np.repeat(fn[:, k], 3)
        out[:, k] = np.bincount(flat, weights=w, minlength=n)
    length = np.sqrt((out * out).sum(axis=1, keepdims=True))
    bad = length[:, 0] < 1e-12
    out[bad] = (0.0, 0.0, 1.0)
    length[bad] = 1.0
    out /= length
    return out
