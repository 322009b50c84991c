"""Opus audio on the wire: 20 ms mono frames at 16 kHz through PyAV's libopus.

The encoder takes 320-sample int16 blocks and returns one packet each. The
decoder returns 320 samples per packet; a lost packet (`None`) is concealed
by libopus's packet-loss concealment, which FFmpeg only reaches through a
packet of one byte (the table-of-contents byte of the last good packet:
libopus treats a frame of length <= 1 as lost). Before any packet has been
decoded there is nothing to conceal from, and a loss decodes as silence.

FFmpeg's libopus decoder always delivers 48 kHz; we decimate by 3 with a
short windowed-sinc low-pass whose state carries across frames, so every
call returns exactly one frame with a fixed delay (`DECIMATOR_DELAY_SAMPLES`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from lipsynch.common.errors import AudioFormatError, InvalidInput

SAMPLE_RATE = 16000
FRAME_SAMPLES = 320
FRAME_DURATION = FRAME_SAMPLES / SAMPLE_RATE
_DECODE_RATE = 48000
_TAPS = 47

Int16Array = npt.NDArray[np.int16]


def _lowpass_taps() -> npt.NDArray[np.float64]:
    """Windowed-sinc low-pass at 7.6 kHz for 48 kHz input (Opus wideband stops at 8 kHz)."""
    n = np.arange(_TAPS) - (_TAPS - 1) / 2
    cutoff = 7600.0 / _DECODE_RATE
    taps = 2 * cutoff * np.sinc(2 * cutoff * n) * np.blackman(_TAPS)
    return np.asarray(taps / taps.sum(), dtype=np.float64)


#: Delay the decimator adds, in 16 kHz samples (group delay of the FIR).
DECIMATOR_DELAY_SAMPLES = (_TAPS - 1) // 2 // 3


class OpusEncoder:
    """One Opus encoder for one stream: `encode(block)` -> one packet per 20 ms block."""

    def __init__(self, rate: int = SAMPLE_RATE, bitrate: int = 20000, frame_samples: int = FRAME_SAMPLES):
        import av

        if rate not in (8000, 12000, 16000, 24000, 48000):
            raise InvalidInput(f"Opus cannot encode at {rate} Hz (8000, 12000, 16000, 24000 or 48000)")
        if frame_samples * 1000 % rate or frame_samples * 1000 // rate not in (10, 20, 40, 60):
            raise InvalidInput(f"Opus frames must be 10, 20, 40 or 60 ms, got {frame_samples} samples")
        if not 6000 <= bitrate <= 510000:
            raise InvalidInput(f"Opus bitrate must be within 6000-510000 bit/s, got {bitrate}")
        self.rate = rate
        self.bitrate = bitrate
        self.frame_samples = frame_samples
        ctx = av.CodecContext.create("libopus", "w")
        ctx.sample_rate = rate
        ctx.layout = "mono"
        ctx.format = "s16"
        ctx.bit_rate = bitrate
        ctx.options = {"frame_duration": str(frame_samples * 1000 // rate), "application": "voip"}
        ctx.open()
        self._ctx = ctx
        self._pts = 0

    def encode(self, block: npt.ArrayLike) -> bytes:
        """Encode one block of `frame_samples` int16 samples into one Opus packet."""
        import av

        samples = np.asarray(block)
        if samples.shape != (self.frame_samples,):
            raise AudioFormatError(
                f"an Opus block must hold {self.frame_samples} mono samples, got shape {samples.shape}"
            )
        if samples.dtype != np.int16:
            raise AudioFormatError(f"an Opus block must be int16 samples, got {samples.dtype}")
        frame = av.AudioFrame.from_ndarray(samples.reshape(1, -1), format="s16", layout="mono")
        frame.sample_rate = self.rate
        frame.pts = self._pts
        self._pts += self.frame_samples
        packets = self._ctx.encode(frame)
        if len(packets) != 1:
            raise AudioFormatError(f"the Opus encoder returned {len(packets)} packets for one frame")
        return bytes(packets[0])


class OpusDecoder:
    """One Opus decoder for one stream: `decode(packet or None)` -> 320 int16 samples."""

    def __init__(self, rate: int = SAMPLE_RATE, frame_samples: int = FRAME_SAMPLES):
        import av

        if _DECODE_RATE % rate:
            raise InvalidInput(f"the decoder can deliver 8000, 16000, 24000 or 48000 Hz, not {rate}")
        self.rate = rate
        self.frame_samples = frame_samples
        self._factor = _DECODE_RATE // rate
        ctx = av.CodecContext.create("libopus", "r")
        ctx.layout = "mono"
        ctx.open()
        self._ctx = ctx
        self._av = av
        self._toc: int | None = None
        self._taps = _lowpass_taps() if self._factor > 1 else np.ones(1)
        self._history = np.zeros(len(self._taps) - 1)
        self._phase = 0
        self.concealed = 0
        self.decoded = 0

    def decode(self, packet: bytes | None) -> Int16Array:
        """The 20 ms of audio in `packet`; `None` (lost) is concealed, or silence at the start."""
        if packet is not None and len(packet) < 1:
            raise AudioFormatError("an empty Opus packet")
        if packet is None:
            self.concealed += 1
            if self._toc is None:
                return np.zeros(self.frame_samples, dtype=np.int16)
            data = bytes([self._toc])
        else:
            self.decoded += 1
            self._toc = packet[0]
            data = packet
        try:
            frames = self._ctx.decode(self._av.Packet(data))
        except self._av.error.FFmpegError as exc:
            raise AudioFormatError(f"undecodable Opus packet ({exc})") from None
        if not frames:
            return np.zeros(self.frame_samples, dtype=np.int16)
        wide = np.concatenate([f.to_ndarray().reshape(-1) for f in frames]).astype(np.float64)
        if frames[0].format.name.startswith("flt"):
            wide *= 32768.0
        return self._decimate(wide)

    def _decimate(self, wide: npt.NDArray[np.float64]) -> Int16Array:
        padded: npt.NDArray[np.float64] = np.concatenate([self._history, wide])
        filtered = np.convolve(padded, self._taps, mode="valid")
        self._history = padded[len(padded) - (len(self._taps) - 1) :]
        out = filtered[self._phase :: self._factor]
        self._phase = (self._phase - len(filtered)) % self._factor
        if len(out) != self.frame_samples:
            fixed = np.zeros(self.frame_samples)
            fixed[: min(len(out), self.frame_samples)] = out[: self.frame_samples]
            out = fixed
        return np.clip(np.rint(out), -32768, 32767).astype(np.int16)
