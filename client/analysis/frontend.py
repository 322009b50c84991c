"""`FrontEnd`: what the recogniser hears, cleaned in 10 ms frames before the searches see it.

Steps, each switchable in `FrontEndConfig` (the defaults are the measured
choice, see the README's table of what was tried):

- **DC and rumble**: a first-order high-pass at 60 Hz (a DC offset or a
  hum below speech shifts PocketSphinx's lowest cepstra; the WebRTC
  processor below has its own high-pass).
- **noise suppression**: WebRTC's noise suppressor (`webrtc-noise-gain`,
  the C++ audio-processing module of WebRTC; its statistical model needs no
  weights). Level 0 is off, 1-4 from mild to strong. It delays the audio by
  96 samples (6 ms); the front end drops those, so its output stays on
  media time and the analysis simply runs 6 ms behind the input.
- **gain**: WebRTC's automatic gain control (digital, target dBFS), optional.
- **voice-activity gate**: WebRTC's VAD (`webrtcvad-wheels`, a GMM with its
  parameters compiled in) with a hangover; frames it calls noise are
  attenuated by `gate_db` before the allphone search hears them, so steady
  noise does not become phones (an open mouth). The settling pass hears the
  audio before the gate unless `gate_settling` says otherwise.

Pure and synchronous: `process(samples)` returns as many samples as it
was given, once the first 6 ms have filled the pipe (`finish()` flushes).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from lipsynch.client.audio.blocks import RATE
from lipsynch.common.errors import DeviceError

FRAME = RATE // 100  # 10 ms
WEBRTC_DELAY = 96  # samples the WebRTC processor's output lags its input (measured)


@dataclass(frozen=True)
class FrontEndConfig:
    """The front end's steps (the defaults: nothing, as a live call runs; `MEASURED` is the gate)."""

    highpass_hz: float = 0.0  # e.g. 60; 0: off
    noise_suppression: int = 0  # WebRTC NS level, 0 (off) to 4
    auto_gain_dbfs: int = 0  # WebRTC AGC target (e.g. 3 for -3 dBFS), 0: off
    vad_mode: int = -1  # WebRTC VAD aggressiveness 0-3, -1: no gate
    gate_db: float = 30.0  # attenuation of frames the gate calls noise
    hangover_frames: int = 20  # the gate stays open this long after the last speech frame
    onset_frames: int = 2  # speech frames in a row that open the gate
    #: whether the settling pass (Whisper, the aligner) hears the gated audio too, or the audio before
    #: the gate (it needs every onset, and decides for itself what is speech)
    gate_settling: bool = False

    @property
    def uses_webrtc(self) -> bool:
        return self.noise_suppression > 0 or self.auto_gain_dbfs > 0

    @property
    def is_identity(self) -> bool:
        return self.highpass_hz <= 0 and not self.uses_webrtc and self.vad_mode < 0


#: the measured choice for `lipsynch eval` and `analyze` (a live call does not gate yet: see the README)
MEASURED = FrontEndConfig(vad_mode=3)


def _webrtc_processor(config: FrontEndConfig) -> Any:
    try:
        import webrtc_noise_gain
    except ImportError as exc:
        raise DeviceError(f"noise suppression needs the webrtc-noise-gain package ({exc})") from None
    return webrtc_noise_gain.AudioProcessor(config.auto_gain_dbfs, config.noise_suppression)


def _vad(mode: int) -> Any:
    try:
        import webrtcvad
    except ImportError as exc:
        raise DeviceError(f"the voice-activity gate needs the webrtcvad-wheels package ({exc})") from None
    return webrtcvad.Vad(mode)


class FrontEnd:
    """Samples in, the same number of cleaned samples out (after a fixed 6 ms fill when WebRTC is on)."""

    def __init__(self, config: FrontEndConfig | None = None) -> None:
        self.config = config or FrontEndConfig()
        c = self.config
        self._pending = np.zeros(0, dtype=np.int16)
        self._processor = _webrtc_processor(c) if c.uses_webrtc else None
        self._to_drop = WEBRTC_DELAY if self._processor is not None else 0
        self._vad = _vad(c.vad_mode) if c.vad_mode >= 0 else None
        self._hp_state = (0.0, 0.0)  # previous input and output of the high-pass
        self._hp_a = 0.0
        if c.highpass_hz > 0:
            self._hp_a = float(np.exp(-2 * np.pi * c.highpass_hz / RATE))
        self._gain = 10 ** (-c.gate_db / 20)
        self._speech_run = 0
        self._open_for = 0
        self.gate_open = True if self._vad is None else False
        self.frames = 0
        self.frames_gated = 0
        #: the samples `process` last returned, as they were before the gate (the same when no gate)
        self.ungated = np.zeros(0, dtype=np.int16)
        self._recent: deque[np.ndarray] = deque(maxlen=max(1, c.onset_frames))

    @property
    def delay_samples(self) -> int:
        """How far the output lags the input, in samples (0 once nothing is left to drop)."""
        return WEBRTC_DELAY if self._processor is not None else 0

    def process(self, samples: np.ndarray) -> np.ndarray:
        """Clean `samples` (int16); returns the cleaned samples that are ready, in order."""
        if self.config.is_identity:
            self.ungated = samples
            return samples
        data = np.concatenate([self._pending, samples]) if len(self._pending) else samples
        whole = len(data) // FRAME * FRAME
        self._pending = data[whole:].copy()
        if whole == 0:
            self.ungated = np.zeros(0, dtype=np.int16)
            return self.ungated
        cleaned = [self._clean(data[i : i + FRAME]) for i in range(0, whole, FRAME)]
        ungated = np.concatenate(cleaned)
        result = np.concatenate(
            [self._gate(data[i : i + FRAME], x) for i, x in zip(range(0, whole, FRAME), cleaned, strict=True)]
        )
        if self._to_drop:
            dropped = min(self._to_drop, len(result))
            result, ungated = result[dropped:], ungated[dropped:]
            self._to_drop -= dropped
        self.ungated = ungated
        return result

    def finish(self) -> np.ndarray:
        """The samples still held (the partial frame, and the WebRTC pipe's last 6 ms)."""
        if self.config.is_identity:
            self.ungated = np.zeros(0, dtype=np.int16)
            return self.ungated
        held = max(0, len(self._pending) + (self.delay_samples - self._to_drop))
        frames = -(-(len(self._pending) + self.delay_samples) // FRAME)
        tail = self.process(np.zeros(frames * FRAME - len(self._pending), dtype=np.int16))
        self.ungated = self.ungated[:held]
        return tail[:held]

    def _clean(self, frame: np.ndarray) -> np.ndarray:
        x = frame
        if self._hp_a:
            x = self._highpass(x)
        if self._processor is not None:
            x = np.frombuffer(self._processor.Process10ms(x.tobytes()).audio, dtype=np.int16)
        return x

    def _gate(self, frame: np.ndarray, x: np.ndarray) -> np.ndarray:
        """`x` (the cleaned `frame`) as the gate lets it through; the VAD hears the raw frame."""
        c = self.config
        self.frames += 1
        if self._vad is None:
            return x
        speech = bool(self._vad.is_speech(frame.tobytes(), RATE))
        self._speech_run = self._speech_run + 1 if speech else 0
        if self._speech_run >= c.onset_frames:
            self._open_for = c.hangover_frames
        elif self._open_for > 0:
            self._open_for -= 1
        self.gate_open = self._open_for > 0
        if self.gate_open:
            return x
        self.frames_gated += 1
        return np.round(x.astype(np.float64) * self._gain).astype(np.int16)

    def _highpass(self, x: np.ndarray) -> np.ndarray:
        """y[n] = a (y[n-1] + x[n] - x[n-1]): a DC blocker with its corner at `highpass_hz`."""
        a = self._hp_a
        xin = x.astype(np.float64)
        y = np.empty_like(xin)
        px, py = self._hp_state
        for i, v in enumerate(xin):
            py = a * (py + v - px)
            px = v
            y[i] = py
        self._hp_state = (px, py)
        return np.clip(np.round(y), -32768, 32767).astype(np.int16)
