"""The trained recogniser for the browser: the bundled weights, the decoder's settings, the classes.

``python -m lipsynch.client.training.web_model --out server/web/static/recogniser`` writes
what `server/web/static/js/recogniser.js` loads to run the same recogniser as
`NetAnalyzer` in the page:

- ``recogniser.json``: the network's meta entry (classes, channels, dilations,
  lookahead, bands, kernel), the features' constants (`features`), the
  decoder's settings (`DecoderSettings()`) and its pose distances (from the
  FU tables: the page need not hold them), each class's FU, which FUs are
  the closure and which is rest, and the layout of the binary (each array's
  name, shape and offset in floats);
- ``weights.bin``: every array as little-endian float32, one after another,
  stored as byte planes (every value's first byte, then every second
  byte...) in one zlib stream, as the face's binary (`face.web_export`):
  deflate shrinks the planes by a sixth, the raw floats by a twelfth. The
  browser inflates it with its own `DecompressionStream`.

The arrays are the weights file's own (no conversion: the page multiplies
the same float32 numbers) and `log_prior`, the decoder's input as
`PhoneNet.log_prior` computes it (numpy's float32 log: the page need not
reproduce it). Sizes are read from the weights' meta entry, never assumed;
a test checks that the committed files equal a fresh export of the
bundled weights.
"""

from __future__ import annotations

import argparse
import json
import sys
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lipsynch.client.analysis import features
from lipsynch.client.analysis.fu_decoder import CLOSURE, DecoderSettings, FixedLagDecoder, pose_distances
from lipsynch.client.analysis.phone_net import BUNDLED, KERNEL, PhoneNet, load
from lipsynch.client.audio.blocks import RATE
from lipsynch.common.errors import LipsynchError
from lipsynch.common.fu import CLOSED_FUS, REST, fu_from_arpabet

FORMAT = "lipsynch-web-recogniser"
VERSION = 1
JSON_NAME = "recogniser.json"
BINARY_NAME = "weights.bin"
STATIC_RECOGNISER = Path(__file__).resolve().parents[2] / "server" / "web" / "static" / "recogniser"


@dataclass(frozen=True)
class WebRecogniser:
    description: dict[str, Any]
    binary: bytes  # the float32 arrays, little-endian, one after another (before the byte planes)


def array_names(net: PhoneNet) -> list[str]:
    """The arrays the page needs, in the binary's order."""
    names = ["mean", "std", "log_prior", "in_w", "in_b"]
    for i in range(len(net.meta.dilations)):
        names += [f"b{i}_w", f"b{i}_b", f"b{i}_pw", f"b{i}_pb"]
    return names + ["out_w", "out_b"]


def build(
    net: PhoneNet | None = None, settings: DecoderSettings | None = None, source: str = "bundled"
) -> WebRecogniser:
    """The export of `net` (the bundled weights by default) with the decoder's `settings`."""
    net = net or load(BUNDLED)
    settings = settings or DecoderSettings()
    m = net.meta
    layout = []
    chunks = []
    offset = 0
    for name in array_names(net):
        values = net.log_prior if name == "log_prior" else net.w[name]
        values = np.ascontiguousarray(values, dtype="<f4")
        layout.append({"name": name, "shape": list(values.shape), "offset": offset})
        chunks.append(values.tobytes())
        offset += values.size
    fus = [fu_from_arpabet(c) for c in m.classes]
    states = FixedLagDecoder(m.classes, net.log_prior, settings).states
    description: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "source": source,
        "net": {
            "classes": list(m.classes),
            "channels": m.channels,
            "dilations": list(m.dilations),
            "lookahead": m.lookahead,
            "bands": m.bands,
            "kernel": KERNEL,
        },
        "features": {
            "rate": RATE,
            "hop": features.HOP,
            "window": features.WINDOW,
            "fft": features.FFT,
            "bands": features.BANDS,
            "low_hz": features.LOW_HZ,
            "high_hz": features.HIGH_HZ,
            "floor": features.FLOOR,
        },
        "decoder": asdict(settings),
        # (classes, states): what each state's mouth is from each phone's, for `pose_weight`
        "pose_distances": {"states": list(states), "values": pose_distances(states, fus).T.tolist()},
        "fus": fus,
        "closure": {"state": CLOSURE, "fus": list(CLOSED_FUS)},
        "rest": REST,
        "binary": {
            "file": BINARY_NAME,
            "dtype": "float32",
            "order": "little",
            "coding": "byte planes",
            "compression": "zlib",
            "floats": offset,
            "arrays": layout,
        },
    }
    return WebRecogniser(description, b"".join(chunks))


def _planes(data: bytes) -> bytes:
    return np.frombuffer(data, np.uint8).reshape(-1, 4).T.tobytes()


def _unplanes(data: bytes) -> bytes:
    return np.frombuffer(data, np.uint8).reshape(4, -1).T.tobytes()


def write(directory: Path, export: WebRecogniser) -> list[Path]:
    """Write recogniser.json and weights.bin into `directory` (made if missing)."""
    if directory.exists() and not directory.is_dir():
        raise LipsynchError(f"{directory} is not a directory")
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / JSON_NAME, directory / BINARY_NAME]
    paths[0].write_text(json.dumps(export.description, separators=(",", ":")) + "\n", encoding="utf-8")
    paths[1].write_bytes(zlib.compress(_planes(export.binary), 9))
    return paths


def read(directory: Path) -> WebRecogniser:
    """Load an export back (to check it against a fresh one)."""
    description = json.loads((directory / JSON_NAME).read_text(encoding="utf-8"))
    binary = _unplanes(zlib.decompress((directory / description["binary"]["file"]).read_bytes()))
    return WebRecogniser(description, binary)


def array(export: WebRecogniser, name: str) -> np.ndarray:
    """One array of an export, decoded as the browser decodes it."""
    spec = next(a for a in export.description["binary"]["arrays"] if a["name"] == name)
    count = int(np.prod(spec["shape"]))
    values = np.frombuffer(export.binary, "<f4", count=count, offset=4 * spec["offset"])
    return values.reshape(spec["shape"])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lipsynch.client.training.web_model",
        description="Export the trained recogniser (weights, decoder settings, classes) for the web page.",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=STATIC_RECOGNISER,
        help="folder to write recogniser.json and weights.bin into "
        "(default: the page's server/web/static/recogniser)",
    )
    parser.add_argument(
        "--weights", type=Path, default=None, help="a weights file (.npz) instead of the bundled one"
    )
    args = parser.parse_args(argv)
    try:
        net = load(args.weights) if args.weights is not None else load(BUNDLED)
        export = build(net, source="bundled" if args.weights is None else args.weights.name)
        paths = write(args.out, export)
    except (LipsynchError, OSError) as exc:
        print(f"web_model: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(f"{path}  {path.stat().st_size / 1024:.0f} KiB")
    print(
        f"{export.description['binary']['floats']} floats, {net.parameters} parameters, "
        f"{len(net.meta.classes)} classes"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
