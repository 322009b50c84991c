"""`PhoneNet`: the trained recogniser's network, run with numpy alone.

A causal temporal convolution network over log-mel frames (`features`):
an input convolution, residual blocks of dilated causal convolutions
(kernel 3) with a 1x1 projection each, and a 1x1 output layer giving
per-frame log-posteriors over the phone classes. Batch normalisation is
folded into the convolutions when the weights are exported, so run time
is matrix products, additions and ReLUs. The output for frame t is the
posterior of frame t - `lookahead`: the network has heard that many
frames past the one it labels, and no more.

`PhoneNet.forward` runs a whole recording; `PhoneNet.stream()` returns a
`NetStream` that keeps each layer's last inputs (its receptive field), so
a new 10 ms frame costs one column of each layer instead of the whole
window again. Both give the same numbers (tests check it).

Weights are an `.npz` (no pickles) with a JSON `meta` entry; `load` checks
every array's name, shape and finiteness and refuses anything else with a
`ModelError` that says what is wrong.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsynch.common.errors import ModelError

FORMAT = "lipsynch-phone-net"
VERSION = 1
KERNEL = 3


@dataclass(frozen=True)
class NetMeta:
    classes: tuple[str, ...]  # phone names, in output order
    channels: int
    dilations: tuple[int, ...]
    lookahead: int  # frames
    bands: int

    @property
    def receptive_field(self) -> int:
        """Frames of input one output depends on."""
        return 1 + (KERNEL - 1) * (1 + sum(self.dilations))


def _expected_shapes(m: NetMeta) -> dict[str, tuple[int, ...]]:
    c, k = m.channels, len(m.classes)
    shapes: dict[str, tuple[int, ...]] = {
        "mean": (m.bands,),
        "std": (m.bands,),
        "prior": (k,),
        "in_w": (KERNEL, m.bands, c),
        "in_b": (c,),
        "out_w": (c, k),
        "out_b": (k,),
    }
    for i in range(len(m.dilations)):
        shapes[f"b{i}_w"] = (KERNEL, c, c)
        shapes[f"b{i}_b"] = (c,)
        shapes[f"b{i}_pw"] = (c, c)
        shapes[f"b{i}_pb"] = (c,)
    return shapes


def _causal_conv(
    x: np.ndarray, w: np.ndarray, b: np.ndarray, dilation: int, history: np.ndarray
) -> np.ndarray:
    """y[t] = b + sum_j x[t - j*d] @ w[j], with `history` the (K-1)*d inputs before x."""
    full = np.concatenate([history, x]) if len(history) else x
    n = len(x)
    span = (KERNEL - 1) * dilation
    y = np.broadcast_to(b, (n, w.shape[2])).copy()
    for j in range(KERNEL):
        start = span - j * dilation
        y += full[start : start + n] @ w[j]
    return y


class PhoneNet:
    """The network's weights and its forward pass; see the module docstring."""

    def __init__(self, meta: NetMeta, weights: dict[str, np.ndarray]) -> None:
        self.meta = meta
        self.w = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in weights.items()}

    @property
    def parameters(self) -> int:
        return int(sum(v.size for k, v in self.w.items() if k not in ("mean", "std", "prior")))

    @property
    def log_prior(self) -> np.ndarray:
        """Log of each class's share of the training frames (the decoder divides it out)."""
        return np.log(np.maximum(self.w["prior"], 1e-6)).astype(np.float32)

    def _layers(self) -> list[tuple[str, int]]:
        return [("in", 1)] + [(f"b{i}", d) for i, d in enumerate(self.meta.dilations)]

    def _run(self, feats: np.ndarray, state: list[np.ndarray] | None) -> tuple[np.ndarray, list[np.ndarray]]:
        w = self.w
        x = ((feats - w["mean"]) / w["std"]).astype(np.float32)
        new_state: list[np.ndarray] = []
        for i, (name, d) in enumerate(self._layers()):
            span = (KERNEL - 1) * d
            hist = state[i] if state is not None else np.zeros((span, x.shape[1]), dtype=np.float32)
            joined = np.concatenate([hist, x])
            new_state.append(joined[len(joined) - span :])
            h = np.maximum(_causal_conv(x, w[f"{name}_w"], w[f"{name}_b"], d, hist), 0.0)
            x = h if name == "in" else x + h @ w[f"{name}_pw"] + w[f"{name}_pb"]
        logits = np.maximum(x, 0.0) @ w["out_w"] + w["out_b"]
        logits = logits - logits.max(axis=1, keepdims=True)
        logp = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
        return logp.astype(np.float32), new_state

    def forward(self, feats: np.ndarray) -> np.ndarray:
        """(T, classes) log-posteriors; row t is about frame t - lookahead (rows before it: the start)."""
        return self._run(np.asarray(feats, dtype=np.float32), None)[0]

    def stream(self) -> NetStream:
        return NetStream(self)

    def save(self, path: str | Path) -> None:
        m = self.meta
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "classes": list(m.classes),
            "channels": m.channels,
            "dilations": list(m.dilations),
            "lookahead": m.lookahead,
            "bands": m.bands,
        }
        arrays = dict(self.w)
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
        with open(path, "wb") as f:
            # the stubs check each keyword array against allow_pickle (a bool) too
            np.savez_compressed(f, **arrays)  # type: ignore[arg-type]  # not allow_pickle


class NetStream:
    """Frames in, as many log-posterior rows out, the convolutions' inputs cached between calls."""

    def __init__(self, net: PhoneNet) -> None:
        self.net = net
        self._state: list[np.ndarray] | None = None
        self.frames = 0

    def feed(self, feats: np.ndarray) -> np.ndarray:
        if len(feats) == 0:
            return np.zeros((0, len(self.net.meta.classes)), dtype=np.float32)
        out, self._state = self.net._run(np.asarray(feats, dtype=np.float32), self._state)
        self.frames += len(feats)
        return out


def load(path: str | Path) -> PhoneNet:
    """Read and check a weights file; `ModelError` says what is wrong with a bad one."""
    p = Path(path)
    try:
        with open(p, "rb") as f, np.load(f, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ModelError(f"{p}: no such weights file") from None
    except (OSError, ValueError, EOFError, KeyError) as exc:
        raise ModelError(f"{p}: not a readable weights file ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # zipfile.BadZipFile and friends from a truncated or corrupt file
        raise ModelError(f"{p}: corrupt weights file ({type(exc).__name__}: {exc})") from None
    if "meta" not in arrays:
        raise ModelError(f"{p}: not a {FORMAT} file (no meta entry)")
    try:
        meta_doc = json.loads(arrays.pop("meta").tobytes().decode("utf-8"))
        if meta_doc.get("format") != FORMAT:
            raise ModelError(f"{p}: not a {FORMAT} file (format {meta_doc.get('format')!r})")
        if meta_doc.get("version") != VERSION:
            raise ModelError(
                f"{p}: version {meta_doc.get('version')} of the format; this build reads version {VERSION}"
            )
        meta = NetMeta(
            tuple(str(c) for c in meta_doc["classes"]),
            int(meta_doc["channels"]),
            tuple(int(d) for d in meta_doc["dilations"]),
            int(meta_doc["lookahead"]),
            int(meta_doc["bands"]),
        )
    except ModelError:
        raise
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, AttributeError) as exc:
        raise ModelError(f"{p}: its meta entry is not valid ({type(exc).__name__}: {exc})") from None
    if meta.channels < 1 or meta.lookahead < 0 or not meta.classes or any(d < 1 for d in meta.dilations):
        raise ModelError(f"{p}: impossible architecture in its meta entry")
    expected = _expected_shapes(meta)
    missing = sorted(set(expected) - set(arrays))
    extra = sorted(set(arrays) - set(expected))
    if missing or extra:
        raise ModelError(
            f"{p}: weights do not match the architecture (missing {missing}, unexpected {extra})"
        )
    for name, shape in expected.items():
        a = arrays[name]
        if a.shape != shape:
            raise ModelError(f"{p}: {name} has shape {a.shape}, expected {shape}")
        if not np.issubdtype(a.dtype, np.floating) or not np.all(np.isfinite(a)):
            raise ModelError(f"{p}: {name} is not finite floating-point numbers")
    if np.any(arrays["std"] <= 0) or np.any(arrays["prior"] < 0):
        raise ModelError(f"{p}: std must be positive and priors not negative")
    return PhoneNet(meta, arrays)


#: The weights the project ships (see MODEL_CARD.md beside them).
BUNDLED = Path(__file__).resolve().parent / "model" / "phone_net.npz"
