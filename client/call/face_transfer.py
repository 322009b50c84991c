"""The peer's face model as it arrives: chunks joined, checked, and turned into what the sink draws.

`FaceAssembler` is pure: `add(chunk)` returns the whole `.face` file's
bytes once every chunk of it is in, and raises `InvalidField` for chunks
that disagree (another total, a repeated index). `build_peer_face` checks
the file itself (version, checksum, fields) and builds the model and its
texture; a participant whose sink draws in a render process has it run
there (`render_process.ProcessSink.load_face`), where the default head's
mesh, fields and painted atlas are already built, and other sinks get it
from a worker process (`load_peer_face`). Any failure is one line in the
log, and the call goes on with the default head.
"""

from __future__ import annotations

import asyncio
import logging
import pickle
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lipsynch.common import wire
from lipsynch.common.errors import InvalidField, InvalidInput

if TYPE_CHECKING:
    from lipsynch.client.face.model import FaceModel

log = logging.getLogger("lipsynch.call")


class FaceAssembler:
    def __init__(self) -> None:
        self._total = 0
        self._count = 0
        self._parts: dict[int, bytes] = {}

    def add(self, chunk: wire.FaceChunk) -> bytes | None:
        if not self._parts:  # a model starts (chunks come in order over one connection, but need not)
            self._total, self._count, self._parts = chunk.total, chunk.count, {}
        if chunk.total != self._total or chunk.count != self._count:
            self._parts = {}
            raise InvalidField("face chunks of two different models were mixed")
        if chunk.index in self._parts:
            self._parts = {}
            raise InvalidField(f"face chunk {chunk.index} came twice")
        self._parts[chunk.index] = chunk.data
        if len(self._parts) < self._count:
            return None
        data = b"".join(self._parts[i] for i in range(self._count))
        self._parts = {}
        return data

    @property
    def empty(self) -> bool:
        """No model is part-way in (the next chunk starts one)."""
        return not self._parts

    def reset(self) -> None:
        self._parts = {}


@dataclass(frozen=True)
class PeerFace:
    """What the sink draws for the peer: its fitted model and texture atlas."""

    model: FaceModel
    texture: np.ndarray
    size: int  # bytes of the .face file


def build_peer_model(data: bytes) -> FaceModel | str:
    """The peer's fitted `FaceModel` from its `.face` bytes, or the one-line reason it cannot be used.

    Runs in a child process (`load_peer_face`): building the fitted mesh and
    its muscles is a second or two of numpy, parts of which hold the GIL for
    100-200 ms at a time, long enough to stall the event loop that receives
    the call's audio.
    """
    try:
        from lipsynch.client.face.photo import OwnFace

        return OwnFace.from_bytes(data, what="the peer's face model").model()
    except InvalidInput as exc:
        return str(exc)


def build_peer_face(data: bytes) -> PeerFace | str:
    """The peer's fitted model and texture from its `.face` bytes, or the one-line reason they cannot be
    used; in the process that draws them (the default head's caches are reused)."""
    try:
        from lipsynch.client.face.photo import OwnFace

        face = OwnFace.from_bytes(data, what="the peer's face model")
        return PeerFace(face.model(), face.texture(), len(data))
    except InvalidInput as exc:
        return str(exc)


def warm_face_builds() -> None:
    """Do once, ahead, what building any peer's face starts with (the image decoders, the default
    head's parts a fitted one reuses), in the process that will build it."""
    from PIL import Image, WebPImagePlugin  # noqa: F401 - the .face's texture is a WebP image

    from lipsynch.client.face import model_file  # noqa: F401 - imported ahead: what a build imports
    from lipsynch.client.face.model import warm_fitted_build
    from lipsynch.client.face.texture import face_texture, head_layers

    # What opening it loads: the common formats' plugins and WebP's (with WebP known, not all of
    # Pillow's forty, `Image.init`: 0.09-0.18 s more of imports on two busy cores)
    Image.preinit()
    face_texture()
    head_layers()
    warm_fitted_build()


def _texture(data: bytes) -> np.ndarray:
    from lipsynch.client.face.photo import OwnFace

    return OwnFace.from_bytes(data).texture()  # the painted atlas it starts from is already cached here


async def load_peer_face(data: bytes) -> PeerFace | None:
    """The peer's face: its model built in a child process of our own, its texture here in a thread;
    None (logged) when the file cannot be used.

    The child reads the file's bytes on stdin and writes the pickled result
    on stdout; the event loop (and, in a loopback, the relay) keeps running.
    """
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-c",
        "from lipsynch.client.call.face_transfer import worker_main; worker_main()",
        stdin=asyncio.subprocess.PIPE,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    try:
        out, err = await proc.communicate(data)
    except asyncio.CancelledError:
        proc.kill()
        await asyncio.shield(proc.communicate())  # reap it and close its pipes
        raise
    if proc.returncode != 0:
        lines = err.decode("utf-8", "replace").strip().splitlines()
        log.warning(
            "the peer's face model could not be built (%s); showing the default head",
            lines[-1] if lines else f"exit {proc.returncode}",
        )
        return None
    result = await asyncio.to_thread(pickle.loads, out)
    if isinstance(result, str):
        log.warning("%s; showing the default head", result)
        return None
    return PeerFace(result, await asyncio.to_thread(_texture, data), len(data))


def worker_main() -> None:
    """The child of `load_peer_face`: .face bytes on stdin, a pickled `FaceModel` or reason on stdout."""
    data = sys.stdin.buffer.read(wire.MAX_FACE_MODEL_BYTES + 1)
    sys.stdout.buffer.write(pickle.dumps(build_peer_model(data), protocol=pickle.HIGHEST_PROTOCOL))
    sys.stdout.buffer.flush()
