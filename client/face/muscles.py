"""Muscles after Waters (1987): linear (fan), sheet and sphincter.

Each muscle turns its contraction into a displacement of the skin vertices
in its zone of influence. The field is computed once on the rest surface
(per unit contraction) and scaled at run time, so posing costs one
multiply-add per muscle over the vertices it touches.

- `LinearMuscle`: attached to bone at A, inserted in the skin at I. A vertex
  at distance D from A, at angle alpha from the muscle's axis A->I, moves
  toward A by ``k * cos(alpha / omega * pi/2) * R(D)`` where the radial
  fall-off R rises as ``cos((1 - D/Rs) pi/2)`` up to Rs and falls as
  ``cos((D - Rs)/(Rf - Rs) pi/2)`` from Rs to Rf (Waters' eqs.; Rs and Rf
  are given as fractions of the muscle's length, so the insertion sits
  between them).
- `SheetMuscle`: a rectangular zone; vertices move along the sheet's
  direction, fading across its width and along its length.
- `SphincterMuscle` (orbicularis oris): an elliptical zone around a centre;
  vertices are drawn toward the centre and pushed forward (the pucker).

A muscle may act on one side of the lip parting line only (the upper lip's
muscles do not drag the lower lip): its field is then weighted by the
vertex's smooth "below the line" weight, or its complement.

Overlapping muscles combine as in the paper: a vertex moves by
``min{sum |m_i|, max |m_i|}`` in the direction of ``sum m_i``. Since
``sum |m_i| >= max |m_i|`` always holds, the magnitude is ``max |m_i|``; the
rule keeps co-operating muscles from adding up to an absurd stretch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

Side = Literal["both", "upper", "lower"]


@dataclass(frozen=True)
class LinearMuscle:
    name: str  # the pose key that drives it
    attachment: tuple[float, float, float]  # on the bone: where it pulls toward
    insertion: tuple[float, float, float]  # in the skin
    omega_deg: float  # half-angle of the fan
    rs: float  # radial fall-off starts, as a fraction of the muscle's length |I - A|
    rf: float  # radial fall-off ends, as a fraction of the muscle's length
    strength: float  # largest displacement at contraction 1 (model units)
    side: Side = "both"
    bulge: float = 0.0  # outward bulge per unit of sliding (volume kept, see `build_fields`)

    def field(self, rest: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        a = np.asarray(self.attachment, np.float64)
        axis = np.asarray(self.insertion, np.float64) - a
        length = float(np.linalg.norm(axis))
        axis /= length
        rs, rf = self.rs * length, self.rf * length
        rel = rest - a
        dist = np.linalg.norm(rel, axis=1)
        safe = np.maximum(dist, 1e-9)
        cos_alpha = np.clip((rel @ axis) / safe, -1.0, 1.0)
        alpha = np.arccos(cos_alpha)
        omega = np.radians(self.omega_deg)
        angular = np.where(alpha < omega, np.cos(alpha / omega * np.pi / 2), 0.0)
        radial = np.where(
            dist <= rs,
            np.cos((1 - dist / rs) * np.pi / 2),
            np.where(dist <= rf, np.cos((dist - rs) / (rf - rs) * np.pi / 2), 0.0),
        )
        toward = -rel / safe[:, None]
        pull: npt.NDArray[np.float64] = toward * (self.strength * angular * radial)[:, None]
        return pull


@dataclass(frozen=True)
class SheetMuscle:
    name: str
    origin: tuple[float, float, float]  # middle of the attachment edge
    insertion: tuple[float, float, float]  # middle of the insertion edge (where motion is largest)
    half_width: float
    strength: float
    side: Side = "both"
    bulge: float = 0.0

    def field(self, rest: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        o = np.asarray(self.origin, np.float64)
        axis = np.asarray(self.insertion, np.float64) - o
        length = float(np.linalg.norm(axis))
        axis /= length
        across_dir = np.cross(axis, (0.0, 0.0, 1.0))
        across_dir /= np.linalg.norm(across_dir)
        rel = rest - o
        along = (rel @ axis) / length  # 0 at the attachment, 1 at the insertion
        across = np.abs(rel @ across_dir) / self.half_width
        depth_ok = rest[:, 2] > 0.2
        along_w = np.where(
            along <= 1.0,
            np.sin(np.clip(along, 0.0, 1.0) * np.pi / 2),
            np.cos(np.clip((along - 1.0) / 0.5, 0.0, 1.0) * np.pi / 2),
        )
        across_w = np.where(across < 1.0, np.cos(across * np.pi / 2), 0.0)
        w = self.strength * along_w * across_w * depth_ok
        return -axis[None, :] * w[:, None]


@dataclass(frozen=True)
class SphincterMuscle:
    name: str
    centre: tuple[float, float, float]
    semi_axes: tuple[float, float]  # in x and y
    strength: float  # inward pull at contraction 1
    forward: float  # forward push (pucker) at contraction 1
    side: Side = "both"
    bulge: float = 0.0

    def field(self, rest: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        c = np.asarray(self.centre, np.float64)
        dx = (rest[:, 0] - c[0]) / self.semi_axes[0]
        dy = (rest[:, 1] - c[1]) / self.semi_axes[1]
        rho = np.sqrt(dx * dx + dy * dy)
        inside = (rho < 1.0) & (rest[:, 2] > c[2] - 0.25)
        fall = np.where(inside, np.sin(np.pi * np.clip(rho, 0.0, 1.0)) ** 0.8, 0.0)
        fall_z = np.where(inside, np.cos(np.clip(rho, 0.0, 1.0) * np.pi / 2), 0.0)
        toward = np.zeros_like(rest)
        toward[:, 0] = -(rest[:, 0] - c[0])
        toward[:, 1] = -(rest[:, 1] - c[1]) * 0.35
        norm = np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-9)
        out: npt.NDArray[np.float64] = toward / norm * (self.strength * fall)[:, None]
        out[:, 2] += self.forward * fall_z
        return out


Muscle = LinearMuscle | SheetMuscle | SphincterMuscle


def mirrored(muscle: Muscle) -> Muscle:
    """The same muscle on the other side of the face (x -> -x)."""
    from dataclasses import replace

    def flip(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (-p[0], p[1], p[2])

    if isinstance(muscle, LinearMuscle):
        return replace(muscle, attachment=flip(muscle.attachment), insertion=flip(muscle.insertion))
    if isinstance(muscle, SheetMuscle):
        return replace(muscle, origin=flip(muscle.origin), insertion=flip(muscle.insertion))
    return replace(muscle, centre=flip(muscle.centre))


@dataclass
class MuscleField:
    """One muscle's displacement per unit contraction, on the vertices it moves."""

    name: str
    indices: np.ndarray  # (K,) int
    vectors: np.ndarray  # (K, 3) float32
    magnitudes: np.ndarray  # (K,) float32


class SurfaceSmoother:
    """Averages a per-vertex field with its neighbours on the mesh (Jacobi passes).

    A fan muscle converges on its attachment, which creases the skin there;
    a few passes of neighbour averaging spread the pull over the surface the
    way real tissue does. The lips' parting line is two rows of vertices
    that are not neighbours, so nothing leaks from one lip to the other.
    """

    def __init__(self, triangles: np.ndarray, movable: np.ndarray) -> None:
        edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
        edges = edges[movable[edges[:, 0]] & movable[edges[:, 1]]]
        edges = np.unique(np.sort(edges, axis=1), axis=0)
        self.a = np.concatenate([edges[:, 0], edges[:, 1]])
        self.b = np.concatenate([edges[:, 1], edges[:, 0]])
        self.n = movable.shape[0]
        self.degree = np.maximum(np.bincount(self.a, minlength=self.n), 1).astype(np.float64)

    def smooth(self, field: np.ndarray, passes: int = 3) -> np.ndarray:
        """`passes` Jacobi passes over a (V, C) field (float64).

        Only where the field can reach in `passes` passes (where it is not zero, grown by a ring of
        neighbours a pass) is computed: a muscle's field covers a few hundred of the mesh's vertices,
        and everywhere else stays exactly zero. There each vertex's neighbours are added in the order
        a `bincount` over the whole mesh adds them, so the result is the same to the last bit.
        """
        out = np.array(field, np.float64)
        if out.ndim != 2 or out.shape[0] != self.n:
            raise ValueError(f"a field to smooth is ({self.n}, C), got {out.shape}")
        reach = np.any(out != 0.0, axis=1)
        for _ in range(passes):
            grown = reach.copy()
            grown[self.a[reach[self.b]]] = True
            reach = grown
        rows = np.nonzero(reach)[0]
        if rows.size == 0:
            return out
        local = np.full(self.n, -1, np.int64)
        local[rows] = np.arange(rows.size)
        near = reach[self.a]  # the edges into the region, in their order
        a, b = local[self.a[near]], self.b[near]
        columns = out.shape[1]
        bins = (a[:, None] * columns + np.arange(columns)).ravel()
        degree = self.degree[rows, None]
        for _ in range(passes):
            sums = np.bincount(bins, weights=out[b].ravel(), minlength=rows.size * columns)
            out[rows] = 0.5 * out[rows] + 0.5 * sums.reshape(rows.size, columns) / degree
        return out


def build_fields(
    muscles: Sequence[Muscle],
    rest: np.ndarray,
    movable: np.ndarray,
    lower: np.ndarray,
    smoother: SurfaceSmoother | None = None,
    normals: np.ndarray | None = None,
    threshold: float = 1e-5,
) -> list[MuscleField]:
    """Precompute every muscle's sparse field over the movable (skin) vertices.

    With the rest `normals`, the skin slides over the tissue beneath instead
    of sinking toward a deep attachment: the inward part of each pull is
    dropped, and a muscle with a `bulge` pushes the skin out in proportion to
    how far it slides (the paper's volume-conserving bulge).
    """
    fields = []
    rest64 = rest.astype(np.float64)
    n = None if normals is None else normals.astype(np.float64)
    raw = []
    for m in muscles:
        f = m.field(rest64)
        f *= movable[:, None]
        if n is not None:
            along = (f * n).sum(axis=1)
            f -= np.minimum(along, 0.0)[:, None] * n
            if m.bulge:
                f += m.bulge * np.linalg.norm(f, axis=1)[:, None] * n
        raw.append(f)
    if smoother is not None:
        raw = [smoother.smooth(f, passes=6) * movable[:, None] for f in raw]
    for m, f in zip(muscles, raw, strict=True):
        if m.side == "upper":
            f *= (1.0 - lower)[:, None]
        elif m.side == "lower":
            f *= lower[:, None]
        mag = np.linalg.norm(f, axis=1)
        idx = np.nonzero(mag > threshold)[0]
        fields.append(MuscleField(m.name, idx, f[idx].astype(np.float32), mag[idx].astype(np.float32)))
    return fields


def combine(
    fields: Sequence[MuscleField], contractions: Mapping[str, float], vertex_count: int
) -> np.ndarray:
    """Displacement of every vertex: |d| = min{sum |m_i|, max |m_i|}, direction of sum m_i."""
    total = np.zeros((vertex_count, 3), np.float32)
    total_mag = np.zeros(vertex_count, np.float32)
    largest = np.zeros(vertex_count, np.float32)
    for f in fields:
        c = float(contractions.get(f.name, 0.0))
        if c == 0.0 or f.indices.size == 0:
            continue
        total[f.indices] += c * f.vectors
        mags = abs(c) * f.magnitudes
        total_mag[f.indices] += mags
        _max_into(largest, f.indices, mags)
    length = np.sqrt((total * total).sum(axis=1))
    moved = length > 1e-12
    scale = np.zeros(vertex_count, np.float32)
    scale[moved] = np.minimum(total_mag[moved], largest[moved]) / length[moved]
    return total * scale[:, None]


def _max_into(target: np.ndarray, indices: np.ndarray, values: np.ndarray) -> None:
    """target[indices] = max(target[indices], values); indices are unique within one field."""
    target[indices] = np.maximum(target[indices], values)
