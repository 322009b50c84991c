"""The tongue and the lower lip's tuck: what the paper's muscle tables leave to "the tongue and teeth".

Two fields, built once on the default head like the muscles' and scaled by
the pose's `TONGUE` and `LIPTUCK` (0..1, see `lipsynch.common.muscles.ARTICULATORS`):

- **TONGUE** (TH, DH): the tongue's tip slides forward and up until it lies
  between the upper incisors' edge and the lower lip, in front of both rows
  of teeth, and narrows; the lips give way a little around it.
- **LIPTUCK** (f, v): the lower lip is drawn back and down until its top
  lies behind and under the upper incisors' edge; the upper lip lifts a
  little, so the incisors show resting on the lower lip.

They are added after the muscles' combination (they move tissue no muscle
of the model reaches, and f and v keep their table's ILI/ILS/MENT pulls),
before the jaw turns: the tucked lip and the tongue ride on the jaw. The
tuck is sized with f's and v's own lip pulls in place (see the tests).
"""

from __future__ import annotations

import numpy as np

from . import anatomy as A
from .mesh import FaceMesh
from .muscles import MuscleField

#: Where the upper incisors' front face and edge are, relative to the lips (see `model._build`).
TEETH_BEHIND_LIPS = 0.06
UPPER_TEETH_EDGE = A.MOUTH_Y - 0.03
#: The tongue's rest shape: centre below and behind the teeth, and its semi-axes.
TONGUE_CENTRE_BELOW, TONGUE_CENTRE_BEHIND = 0.085, 0.25
TONGUE_RADII = (0.155, 0.055, 0.2)


def _field(name: str, displacement: np.ndarray, threshold: float = 1e-5) -> MuscleField:
    mag = np.linalg.norm(displacement, axis=1)
    idx = np.nonzero(mag > threshold)[0]
    return MuscleField(name, idx, displacement[idx].astype(np.float32), mag[idx].astype(np.float32))


def _lateral(x: np.ndarray, half_width: float) -> np.ndarray:
    """1 at the middle of the mouth, 0 from `half_width` out (smooth)."""
    weight: np.ndarray = np.clip(1.0 - (x / half_width) ** 2, 0.0, 1.0) ** 1.5
    return weight


def tongue_field(mesh: FaceMesh) -> MuscleField:
    p = mesh.positions.astype(np.float64)
    d = np.zeros_like(p)
    tongue = mesh.mask("tongue")
    tip_z = float(p[tongue, 2].max())
    rel = (tip_z - p[tongue, 2]) / (2 * TONGUE_RADII[2])  # 0 at the tip, 0.5 at the middle
    w = A.smoothstep(0.55, 0.0, rel)
    d[tongue, 0] = -0.35 * w * p[tongue, 0]  # the tip narrows
    d[tongue, 1] = 0.07 * w
    d[tongue, 2] = 0.095 * w
    # the lips give way around it: a little up above, down below, between the middle teeth
    skin = mesh.mask("skin") & (p[:, 2] > 0.3)
    near = np.exp(-(((p[:, 1] - A.MOUTH_Y) / 0.07) ** 2)) * _lateral(p[:, 0], 0.7 * A.MOUTH_HALF_WIDTH)
    near *= skin
    d[:, 1] += near * (0.018 * (1 - mesh.lower) - 0.03 * mesh.lower)
    d[:, 2] += near * 0.006
    return _field("TONGUE", d)


def tuck_field(mesh: FaceMesh) -> MuscleField:
    p = mesh.positions.astype(np.float64)
    d = np.zeros_like(p)
    skin = mesh.mask("skin") & (p[:, 2] > 0.3)
    lateral = _lateral(p[:, 0], 1.05 * A.MOUTH_HALF_WIDTH) * skin
    below = (A.MOUTH_Y - p[:, 1]) / A.LOWER_LIP_HEIGHT  # 0 at the parting line, 1 at the outline
    lower = mesh.lower * A.smoothstep(2.4, 0.4, below) * lateral
    d[:, 1] -= 0.034 * lower
    d[:, 2] -= 0.080 * lower * A.smoothstep(1.6, 0.2, below)
    above = (p[:, 1] - A.MOUTH_Y) / A.UPPER_LIP_HEIGHT
    upper = (1 - mesh.lower) * A.smoothstep(2.2, 0.0, above) * lateral
    d[:, 1] += 0.014 * upper
    return _field("LIPTUCK", d)


def articulator_fields(mesh: FaceMesh, scale: float = 1.0) -> list[MuscleField]:
    """The TONGUE and LIPTUCK fields of the default `mesh`; `scale` sizes them across for a fitted face
    (the fit is a warp of the face's plane: depths stay the default head's)."""
    fields = [tongue_field(mesh), tuck_field(mesh)]
    for f in fields:
        f.vectors[:, :2] *= np.float32(scale)
        f.magnitudes[:] = np.linalg.norm(f.vectors, axis=1)
        for array in (f.indices, f.vectors, f.magnitudes):
            array.setflags(write=False)
    return fields


def add_articulators(out: np.ndarray, fields: list[MuscleField], pose: dict[str, float]) -> None:
    """out += sum of each field times its pose value (in place)."""
    for f in fields:
        c = pose.get(f.name, 0.0)
        if c > 0.0:
            out[f.indices] += np.float32(c) * f.vectors
