"""The face for the browser: the model, its muscles, texture, camera and shaders as static files.

`lipsynch face --export-web DIR` writes what `face.js` (beside it in
`server/web/static/face/`) loads to draw the same face with WebGL2:

- ``face.json``: counts, pose limits, the jaw's curve, the muscles' names
  and sizes, the eyes' centres, the camera, the key light, the GLSL shaders
  (the package's own files, their version line turned into GLSL ES 3.00),
  and the layout of the binary;
- ``face.bin``: one zlib stream of arrays (rest positions and normals, uvs,
  material, triangles, each muscle's sparse field per unit contraction, jaw
  weights, the upper lids' turns). Floats are stored as byte planes (every
  value's first byte, then every second byte...) and integers as deltas,
  which deflate compresses to a third of their size; the browser inflates
  it with its own `DecompressionStream`;
- ``face.webp``: the texture atlas, lossless.

Beside them, what `fitted.js` needs to build a peer's fitted head from its `.face` file as
`FaceModel(shape)` and `fit.compose_atlas` do, loaded only when one arrives:

- ``fitted.json``: the warp's sources, the muscles before they are warped, the painted head's
  colours, and the layout of
- ``fitted.bin``: per vertex, its part and its side of the lips' parting line;
- ``head_hair.webp``: the painted hair's brightness (its colour is `texture.HAIR` times it) and
  cover, 8 bits each, lossless. With them the painted skin is the atlas's head less its hair.

Everything is taken from `FaceModel` and the renderer's defaults, so a
change to the model shows up in the next export; a test checks that the
committed files equal a fresh export.
"""

from __future__ import annotations

import io
import json
import math
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lipsynch.common.muscles import (
    ARTICULATORS,
    CONTRACTION_MAX,
    JAW,
    JAW_CLOSED,
    JAW_MAX,
    MUSCLES,
    PARAMETERS,
)

from . import anatomy as A
from . import fit, shape, warp
from .camera import Camera
from .head_turn import NECK_FROM_JAW, head_pivot, head_weights
from .mesh import BACK_SKIP_DEGREES, PART_NAMES
from .model import FaceModel
from .muscles import LinearMuscle, Muscle, SheetMuscle
from .musculature import face_muscles
from .scene import KEY_LIGHT_DIR, load_shader
from .texture import HAIR, SKIN, face_texture, head_layers

FORMAT = "lipsynch-face"
VERSION = 1
JSON_NAME, BINARY_NAME, TEXTURE_NAME = "face.json", "face.bin", "face.webp"
FITTED_JSON_NAME, FITTED_BINARY_NAME, HAIR_LAYER_NAME = "fitted.json", "fitted.bin", "head_hair.webp"
#: The hair layer's brightness (the painted hair's colour over `texture.HAIR`, 0.29..1.72) is stored
#: as a share of this.
HAIR_LEVEL_MAX = 2.0
#: Spacing of the sampled jaw curve (paper degrees): its knots fall on this grid, so linear
#: interpolation between samples reproduces it exactly.
JAW_CURVE_STEP = 0.25
SHADERS = ("face.vert.glsl", "face.frag.glsl", "background.vert.glsl", "background.frag.glsl")
#: The default place of the exported files in the repository (package data of lipsynch.server).
STATIC_FACE = Path(__file__).resolve().parents[2] / "server" / "web" / "static" / "face"


@dataclass(frozen=True)
class WebFace:
    """One export in memory: the JSON description, the uncompressed binary, the texture."""

    description: dict[str, Any]
    binary: bytes  # before compression
    texture: np.ndarray  # (H, W, 3) uint8, row 0 at v = 0
    fitted: dict[str, Any]  # fitted.json
    fitted_binary: bytes  # fitted.bin before compression
    hair: np.ndarray  # (H, HEAD_WIDTH, 3) uint8: the painted hair's brightness, its cover, 0


def _planes(values: np.ndarray) -> bytes:
    """The array's bytes regrouped by byte position within each value (little-endian)."""
    flat = np.ascontiguousarray(values).reshape(-1)
    as_bytes = flat.view(np.uint8).reshape(flat.size, flat.dtype.itemsize)
    return as_bytes.T.tobytes()


def _unplanes(data: bytes, dtype: np.dtype[Any], count: int) -> np.ndarray:
    as_bytes = np.frombuffer(data, np.uint8).reshape(dtype.itemsize, count)
    return np.ascontiguousarray(as_bytes.T).view(dtype).reshape(-1)


def to_es300(source: str) -> str:
    """A desktop GLSL 330 shader as GLSL ES 3.00 (WebGL2): the same code, the ES header."""
    lines = source.splitlines()
    if not lines or not lines[0].startswith("#version 330"):
        raise ValueError("expected a shader starting with '#version 330'")
    return "\n".join(["#version 300 es", "precision highp float;", *lines[1:]]) + "\n"


def _jaw_curve() -> list[float]:
    steps = int(round((JAW_MAX - JAW_CLOSED) / JAW_CURVE_STEP))
    return [round(A.model_jaw_degrees(JAW_CLOSED + i * JAW_CURVE_STEP), 9) for i in range(steps + 1)]


def build(model: FaceModel | None = None, texture: np.ndarray | None = None) -> WebFace:
    """Everything the browser needs to draw `model` (the default face) with `texture`."""
    model = model or FaceModel()
    texture = face_texture() if texture is None else np.ascontiguousarray(texture, np.uint8)
    mesh = model.mesh
    rest = model.rest_positions
    lids = np.nonzero(mesh.mask("upper_lid"))[0]
    # the muscles' fields, combined by the paper's rule, then the articulators', added after them
    fields = list(model.fields) + list(model.articulators)
    arrays: list[tuple[str, np.ndarray, str]] = [
        ("positions", rest.astype("<f4"), "planes"),
        ("normals", model.normals(rest).astype("<f4"), "planes"),
        ("uvs", mesh.uvs.astype("<f4"), "planes"),
        ("material", mesh.material.astype("<f4"), "planes"),
        ("triangles", model.triangles.astype("<i4"), "delta"),
        ("field_indices", np.concatenate([f.indices for f in fields]).astype("<i4"), "delta"),
        ("field_vectors", np.concatenate([f.vectors for f in fields]).astype("<f4"), "planes"),
        ("field_magnitudes", np.concatenate([f.magnitudes for f in fields]).astype("<f4"), "planes"),
        ("jaw_weights", mesh.jaw_weight.astype("<f4"), "planes"),
        ("lid_indices", lids.astype("<i4"), "delta"),
        ("lid_eyes", mesh.eye_index[lids].astype("<i4"), "delta"),
        ("lid_turns", np.radians(mesh.blink_turn[lids]).astype("<f4"), "planes"),
        ("head_weights", head_weights(mesh, rest).astype("<f4"), "planes"),
    ]
    layout, binary = _pack(arrays)
    camera = Camera()
    # a fitted face turns its jaw about its own joint (FaceModel.jaw_pivot where the model has one)
    pivot = getattr(model, "jaw_pivot", A.JAW_PIVOT)
    description: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "vertices": int(mesh.vertex_count),
        "triangles": int(model.triangles.shape[0]),
        "draw": {
            "closed_triangles": int(mesh.closed_triangles),
            "front_closed_triangles": int(mesh.front_closed_triangles),
            "back_skip_degrees": BACK_SKIP_DEGREES,
        },
        "pose": {
            "parameters": list(PARAMETERS),
            "muscles": list(MUSCLES + ARTICULATORS),
            "jaw": JAW,
            "jaw_closed": JAW_CLOSED,
            "jaw_max": JAW_MAX,
            "contraction_max": CONTRACTION_MAX,
        },
        "jaw": {
            "pivot": [float(v) for v in pivot],
            "min_weight": 1e-4,
            "curve_from": JAW_CLOSED,
            "curve_step": JAW_CURVE_STEP,
            "curve_degrees": _jaw_curve(),
        },
        "fields": [
            {"name": f.name, "count": int(f.indices.size), "additive": f.name in ARTICULATORS} for f in fields
        ],
        "head": {"pivot": [float(v) for v in head_pivot(pivot)]},
        "eye_centres": [[float(v) for v in c] for c in model.landmarks.eye_centres],
        "camera": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(camera).items()},
        "light": {"key_dir": list(KEY_LIGHT_DIR)},
        "shaders": {name.removesuffix(".glsl"): to_es300(load_shader(name)) for name in SHADERS},
        "texture": {"file": TEXTURE_NAME, "width": int(texture.shape[1]), "height": int(texture.shape[0])},
        "binary": {"file": BINARY_NAME, "compression": "zlib", "bytes": len(binary), "arrays": layout},
    }
    fitted_layout, fitted_binary = _pack(
        [("part", mesh.part.astype("<i4"), "delta"), ("lower", mesh.lower.astype("<f4"), "planes")]
    )
    fitted = _fitted_description(model)
    fitted["binary"] = {
        "file": FITTED_BINARY_NAME,
        "compression": "zlib",
        "bytes": len(fitted_binary),
        "arrays": fitted_layout,
    }
    return WebFace(description, binary, texture, fitted, fitted_binary, _hair_layer())


def _pack(arrays: list[tuple[str, np.ndarray, str]]) -> tuple[dict[str, Any], bytes]:
    """The arrays' layout and bytes: floats as byte planes, integers as deltas."""
    layout: dict[str, Any] = {}
    chunks: list[bytes] = []
    offset = 0
    for name, values, coding in arrays:
        stored = np.diff(values.reshape(-1), prepend=0).astype("<i4") if coding == "delta" else values
        data = _planes(stored)
        layout[name] = {
            "dtype": str(values.dtype.name),
            "shape": list(values.shape),
            "offset": offset,
            "bytes": len(data),
            "coding": coding,
        }
        chunks.append(data)
        offset += len(data)
    return layout, b"".join(chunks)


def _muscle(m: Muscle) -> dict[str, Any]:
    if isinstance(m, LinearMuscle):
        kind = "linear"
    elif isinstance(m, SheetMuscle):
        kind = "sheet"
    else:
        kind = "sphincter"
    out: dict[str, Any] = {"kind": kind}
    for key, value in asdict(m).items():
        out[key] = [float(v) for v in value] if isinstance(value, tuple) else value
    return out


def _fitted_description(model: FaceModel) -> dict[str, Any]:
    """What the page needs beside the default head to build a fitted one (`fitted.js`)."""
    return {
        "format": "lipsynch-fitted-face",
        "version": 1,
        "parts": list(PART_NAMES),
        "warp": {
            "sigma": warp.SIGMA,
            "ridge": warp.RIDGE,
            "points": shape.WARP_POINT_COUNT,
            "sources": [[float(x), float(y)] for x, y in shape.generic_points()],
        },
        "anatomy": {
            "mouth_y": A.MOUTH_Y,
            "mouth_half_width": A.MOUTH_HALF_WIDTH,
            "jaw_pivot": [float(v) for v in A.JAW_PIVOT],
            "neck_from_jaw": [float(v) for v in NECK_FROM_JAW],  # the head turns about its own neck
        },
        # the default head's muscles before any warp (a fitted model's are warped: not these)
        "muscles": [_muscle(m) for m in face_muscles(float(model.landmarks.lip_z))],
        "texture": {
            "hair_layer": HAIR_LAYER_NAME,
            "head_width": fit.HEAD_WIDTH,
            "hair_level_max": HAIR_LEVEL_MAX,
            "skin": [float(v) for v in SKIN],
            "hair": [float(v) for v in HAIR],
            "tiles": {t: [float(v) for v in A.TILES[t]] for t in ("lid", "neck")},
            "crop_scale": fit.CROP_SCALE,
            "hair_fade_rows": fit.HAIR_FADE_ROWS,
        },
    }


def _hair_layer() -> np.ndarray:
    """The painted hair's brightness (its colour over `HAIR`, a share of `HAIR_LEVEL_MAX`) and cover."""
    _, hair_colour, cover = head_layers()

    def byte(values: np.ndarray) -> np.ndarray:
        out: np.ndarray = (np.clip(values, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
        return out

    level = hair_colour[..., 0] / HAIR[0] / HAIR_LEVEL_MAX
    return np.stack([byte(level), byte(cover), np.zeros_like(cover, np.uint8)], -1)


def encode_texture(texture: np.ndarray) -> bytes:  # RGB, lossless
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(texture, "RGB").save(out, format="WEBP", lossless=True, quality=100, method=4)
    return out.getvalue()


def write(directory: Path, face: WebFace) -> list[Path]:
    """Write face.json, face.bin, face.webp and the fitted head's files into `directory` (made if missing)."""
    directory.mkdir(parents=True, exist_ok=True)
    names = (JSON_NAME, BINARY_NAME, TEXTURE_NAME, FITTED_JSON_NAME, FITTED_BINARY_NAME, HAIR_LAYER_NAME)
    paths = [directory / n for n in names]
    paths[0].write_text(json.dumps(face.description, indent=1) + "\n", encoding="utf-8")
    paths[1].write_bytes(zlib.compress(face.binary, 9))
    paths[2].write_bytes(encode_texture(face.texture))
    paths[3].write_text(json.dumps(face.fitted, separators=(",", ":")) + "\n", encoding="utf-8")
    paths[4].write_bytes(zlib.compress(face.fitted_binary, 9))
    paths[5].write_bytes(encode_texture(face.hair))
    return paths


def read(directory: Path) -> WebFace:
    """Load an export back (to check it against a fresh one)."""
    from PIL import Image

    description = json.loads((directory / JSON_NAME).read_text(encoding="utf-8"))
    binary = zlib.decompress((directory / BINARY_NAME).read_bytes())
    images = []
    for name in (TEXTURE_NAME, HAIR_LAYER_NAME):
        with Image.open(directory / name) as image:
            images.append(np.asarray(image.convert("RGB")))
    fitted = json.loads((directory / FITTED_JSON_NAME).read_text(encoding="utf-8"))
    fitted_binary = zlib.decompress((directory / FITTED_BINARY_NAME).read_bytes())
    return WebFace(description, binary, images[0], fitted, fitted_binary, images[1])


def array(face: WebFace, name: str) -> np.ndarray:
    """One array of an export, decoded as the browser decodes it."""
    spec = face.description["binary"]["arrays"][name]
    dtype = np.dtype(spec["dtype"]).newbyteorder("<")
    count = math.prod(spec["shape"])
    data = face.binary[spec["offset"] : spec["offset"] + spec["bytes"]]
    values = _unplanes(data, np.dtype("<i4") if spec["coding"] == "delta" else dtype, count)
    if spec["coding"] == "delta":
        values = np.cumsum(values, dtype=np.int64).astype(dtype)
    return values.reshape(spec["shape"])
