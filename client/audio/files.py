"""Reading recordings: any format FFmpeg (PyAV) decodes, converted to 16 kHz mono int16.

Every way a file can be wrong (missing, unreadable, empty, truncated, not
audio, no audio stream) becomes one `AudioFormatError` whose message names
the file and the problem.
"""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np

from lipsynch.common.errors import AudioFormatError

from .blocks import RATE


def _read_plain_wav(path: Path) -> np.ndarray | None:
    """16 kHz mono 16-bit PCM WAV, the common case, without FFmpeg; None for anything else."""
    try:
        with wave.open(str(path), "rb") as w:
            layout = (w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getcomptype())
            if layout != (1, 2, RATE, "NONE"):
                return None
            frames = w.getnframes()
            data = w.readframes(frames)
    except (wave.Error, EOFError, OSError):
        return None
    if len(data) != frames * 2:  # truncated: let FFmpeg decode what is there
        return None
    return np.frombuffer(data, dtype="<i2").astype(np.int16)


def _decode_with_av(path: Path) -> np.ndarray:
    import av

    try:
        container = av.open(str(path))
    except av.FFmpegError as exc:
        raise AudioFormatError(f"{path}: not a readable audio file ({exc.strerror or exc})") from None
    with container:
        streams = container.streams.audio
        if not streams:
            raise AudioFormatError(f"{path}: has no audio stream")
        resampler = av.AudioResampler(format="s16", layout="mono", rate=RATE)
        chunks: list[np.ndarray] = []
        try:
            for frame in container.decode(streams[0]):
                for out in resampler.resample(frame):
                    chunks.append(out.to_ndarray().reshape(-1))
            for out in resampler.resample(None):
                chunks.append(out.to_ndarray().reshape(-1))
        except av.FFmpegError as exc:
            if not chunks:
                raise AudioFormatError(f"{path}: cannot decode its audio ({exc.strerror or exc})") from None
        except ValueError as exc:  # a sample format or layout the resampler refuses
            raise AudioFormatError(f"{path}: unsupported audio format ({exc})") from None
    if not chunks:
        raise AudioFormatError(f"{path}: contains no audio samples")
    return np.concatenate(chunks).astype(np.int16, copy=False)


def read_audio_file(path: str | Path) -> np.ndarray:
    """The recording at `path` as 16 kHz mono int16 samples (other rates, channels, formats converted)."""
    p = Path(path)
    if not p.exists():
        raise AudioFormatError(f"{p}: no such file")
    if p.is_dir():
        raise AudioFormatError(f"{p}: is a folder, not an audio file")
    try:
        size = p.stat().st_size
        with p.open("rb"):
            pass
    except OSError as exc:
        raise AudioFormatError(f"{p}: cannot read it ({exc.strerror or exc})") from None
    if size == 0:
        raise AudioFormatError(f"{p}: is empty")
    samples = _read_plain_wav(p)
    if samples is None:
        samples = _decode_with_av(p)
    if len(samples) == 0:
        raise AudioFormatError(f"{p}: contains no audio samples")
    return samples
