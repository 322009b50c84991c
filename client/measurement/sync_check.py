"""An independent check of lip sync, from a recorded MP4 alone.

The recorder's own figures (latency.json) come from stamps inside the
pipeline; this module looks only at the file a person would watch. It
decodes the video and the audio track in one pass, measures the mouth
opening of every frame from pixels as it is decoded (keeping the measure,
not the frame: memory does not grow with the call's length beyond the
audio), and cross-correlates it with the sound:

- with the audio envelope (RMS per frame): the plain measure, but biased,
  because the paper's interpolation opens the jaw at a vowel's key frame,
  before the vowel is loudest (the picture leads the envelope by tens of ms
  even in perfect sync);
- with the mouth opening the model predicts from the audio track: the
  project's offline analysis of the MP4's own audio, posed through the
  common timeline. Its lag is the picture's offset from the sound, with the
  model's intrinsic lead taken out: this is the figure compared with what
  latency.json claims.

Lags are positive when the picture is late.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from lipsynch.common.errors import AudioFormatError

T = TypeVar("T")


def best_lag(
    picture: np.ndarray, sound: np.ndarray, rate: float, max_lag: float = 0.3
) -> tuple[float, float]:
    """(lag seconds, correlation) maximising the normalised cross-correlation.

    `picture` and `sound` are sampled at `rate` Hz on one time base; the lag
    is positive when `picture` follows `sound` later. Refined below one
    sample by a parabola through the peak and its neighbours.
    """
    n = min(len(picture), len(sound))
    a = np.asarray(picture[:n], dtype=np.float64)
    b = np.asarray(sound[:n], dtype=np.float64)
    a = (a - a.mean()) / (a.std() or 1.0)
    b = (b - b.mean()) / (b.std() or 1.0)
    k = int(round(max_lag * rate))
    lags = np.arange(-k, k + 1)
    scores = np.empty(len(lags))
    for i, lag in enumerate(lags):
        if lag >= 0:
            x, y = a[lag:], b[: n - lag]
        else:
            x, y = a[: n + lag], b[-lag:]
        scores[i] = float(np.dot(x, y) / len(x)) if len(x) > 2 else -1.0
    i = int(np.argmax(scores))
    frac = 0.0
    if 0 < i < len(lags) - 1:
        y0, y1, y2 = scores[i - 1], scores[i], scores[i + 1]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            frac = 0.5 * (y0 - y2) / denom
    return (lags[i] + frac) / rate, float(scores[i])


def audio_envelope(samples: np.ndarray, sample_rate: int, fps: float, count: int) -> np.ndarray:
    """RMS of the audio over each video frame's interval [k/fps, (k+1)/fps)."""
    out = np.zeros(count)
    for k in range(count):
        a, b = int(k * sample_rate / fps), int((k + 1) * sample_rate / fps)
        seg = samples[a:b].astype(np.float64)  # one frame's worth at a time, not a copy of the call
        out[k] = float(np.sqrt(np.mean(seg**2))) if seg.size else 0.0
    return out


@dataclass(frozen=True)
class SyncCheck:
    fps: float
    frames: int
    envelope_lag_ms: float
    envelope_correlation: float
    model_lag_ms: float
    model_correlation: float

    def as_dict(self) -> dict[str, float | int]:
        return {
            "fps": self.fps,
            "frames": self.frames,
            "envelope_lag_ms": round(self.envelope_lag_ms, 2),
            "envelope_correlation": round(self.envelope_correlation, 3),
            "model_lag_ms": round(self.model_lag_ms, 2),
            "model_correlation": round(self.model_correlation, 3),
        }


def scan_timed(
    path: str | Path, measure: Callable[[np.ndarray], T]
) -> tuple[list[T], np.ndarray, float, np.ndarray, int, float]:
    """(`measure` of every frame, each frame's time (s), the video's nominal fps, mono int16 audio at
    16 kHz, 16000, the time (s) of the audio's first sample) of a recording.

    One pass over the file, both streams. Each frame is decoded to an
    (H, W, 3) uint8 RGB array, measured and dropped, so what stays in memory
    is the measures and the audio (32 kB a second), however long the call.
    The times are the container's, on one clock for both streams.
    """
    import av

    try:
        container = av.open(str(path))
    except (OSError, av.error.FFmpegError) as exc:
        raise AudioFormatError(f"cannot read {path}: {exc}") from None
    measures: list[T] = []
    times: list[float] = []
    chunks: list[np.ndarray] = []
    audio_start: float | None = None
    with container:
        vstream, astream = container.streams.video[0], container.streams.audio[0]
        fps = float(vstream.average_rate or 30)
        resampler = av.AudioResampler(format="s16", layout="mono", rate=16000)
        for frame in container.decode(vstream, astream):
            if isinstance(frame, av.VideoFrame):
                measures.append(measure(frame.to_ndarray(format="rgb24")))
                times.append(float(frame.time or 0.0))
            elif isinstance(frame, av.AudioFrame):  # the two streams decoded: video or audio
                if audio_start is None:
                    audio_start = float(frame.time or 0.0)
                chunks.extend(out.to_ndarray().reshape(-1) for out in resampler.resample(frame))
        chunks.extend(out.to_ndarray().reshape(-1) for out in resampler.resample(None))
    audio = np.concatenate(chunks).astype(np.int16) if chunks else np.zeros(0, np.int16)
    return measures, np.array(times), fps, audio, 16000, audio_start or 0.0


def scan_mp4(path: str | Path, measure: Callable[[np.ndarray], T]) -> tuple[list[T], float, np.ndarray, int]:
    """(`measure` of every frame, fps, mono int16 audio at 16 kHz, 16000) of a recorded call whose
    frames come at a constant rate from the audio's start (the Python party's MP4)."""
    measures, _, fps, audio, rate, _ = scan_timed(path, measure)
    return measures, fps, audio, rate


def read_mp4(path: str | Path) -> tuple[list[np.ndarray], float, np.ndarray, int]:
    """(RGB frames, fps, mono int16 audio at 16 kHz, 16000): every frame kept, for short files only
    (a minute at 640x480 is 1.7 GB); `scan_mp4` measures without keeping them."""
    return scan_mp4(path, lambda frame: frame)


#: The offline analysis decodes a piece of audio as one utterance, its memory growing with the piece:
#: a long recording is analysed in pieces of about this many seconds, cut in its quietest moments.
PIECE_S = 30.0


def quiet_cuts(samples: np.ndarray, rate: int, piece_s: float = PIECE_S, search_s: float = 3.0) -> list[int]:
    """Sample indices that cut `samples` into pieces of about `piece_s`, each at the quietest 50 ms
    within `search_s` of the nominal cut (so that no word is cut where a pause is near)."""
    cuts = [0]
    hop = int(0.05 * rate)
    while len(samples) - cuts[-1] > 1.5 * piece_s * rate:
        nominal = cuts[-1] + int(piece_s * rate)
        lo, hi = nominal - int(search_s * rate), nominal + int(search_s * rate)
        window = samples[lo:hi].astype(np.float64)
        frames = window[: len(window) // hop * hop].reshape(-1, hop)
        cuts.append(lo + int(np.argmin((frames**2).mean(axis=1))) * hop + hop // 2)
    return cuts + [len(samples)]


def model_opening(
    samples: np.ndarray, rate: int, fps: float, count: int, step_hz: float | None = None
) -> np.ndarray:
    """The jaw opening the model predicts at each frame instant, from the audio alone (key frames at
    `fps`; sampled every 1 / `step_hz` s when given, else at each frame)."""
    from dataclasses import replace

    from lipsynch.client.analysis.offline import analyze_offline
    from lipsynch.common.muscles import JAW, JAW_CLOSED
    from lipsynch.common.timeline import Timeline

    from .scores import final_spans

    spans = []
    cuts = quiet_cuts(samples, rate)
    for start, end in zip(cuts, cuts[1:], strict=False):
        offset = start / rate
        spans += [
            replace(span, start=span.start + offset, end=span.end + offset)
            for span in final_spans(analyze_offline(samples[start:end], rate))
        ]
    timeline = Timeline(spans, fps)
    step = step_hz or fps
    return np.array([timeline.pose_at(k / step)[JAW] - JAW_CLOSED for k in range(count)])


def check_recording(path: str | Path, max_lag: float = 0.3) -> SyncCheck:
    """Measure the picture's lag behind the sound in a recorded call (module docstring)."""
    from .mouth_pixels import mouth_opening_px

    openings, fps, audio, rate = scan_mp4(path, mouth_opening_px)
    count = len(openings)
    if count < 10 or audio.size < rate // 2:
        raise AudioFormatError(f"{path} is too short to check ({count} frames)")
    opening = np.array(openings, dtype=np.float64)
    envelope = audio_envelope(audio, rate, fps, count)
    env_lag, env_corr = best_lag(opening, envelope, fps, max_lag)
    model = model_opening(audio, rate, fps, count)
    model_lag, model_corr = best_lag(opening, model, fps, max_lag)
    return SyncCheck(fps, count, env_lag * 1000, env_corr, model_lag * 1000, model_corr)


#: The page's recordings have a frame whenever the face was drawn: their picture is read on this grid.
GRID_HZ = 200.0


def held(times: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The value on screen at each `grid` instant: the last frame's at or before it."""
    index = np.searchsorted(times, grid, side="right") - 1
    return np.asarray(values)[np.clip(index, 0, len(values) - 1)]


def check_page_recording(
    path: str | Path,
    start: float = 0.0,
    end: float | None = None,
    *,
    model: bool = True,
    max_lag: float = 0.3,
    fps: float = 30.0,
    shown_after: float = 1 / 30,
) -> SyncCheck:
    """The picture's lag behind the sound in a recording of the web page (a variable frame rate: a
    frame each time the face was drawn), over [`start`, `end`) seconds of its audio.

    MediaRecorder stamps a canvas frame when it is drawn and the sound about when it is heard (checked
    with the page's `SyncPattern`); a frame is seen `shown_after` later (the page poses each frame for
    one display interval after it is drawn), so the frames are moved by that much. The picture is held
    between frames and read on a `GRID_HZ` grid of the container's clock from the audio's first sample,
    from the first frame on; the envelope and the model's opening are taken on the same grid (the
    model's key frames at `fps`, the page's rate). `model=False` skips the model (a pattern of tones).
    """
    from .mouth_pixels import mouth_opening_px

    openings, times, _, audio, rate, audio_start = scan_timed(path, mouth_opening_px)
    order = np.argsort(times, kind="stable")
    times, openings = times[order] + shown_after, [openings[i] for i in order]
    last = audio.size / rate
    if len(times):
        start = max(start, float(times[0]) - audio_start)
    end = last if end is None else min(end, last)
    count = int((end - start) * GRID_HZ)
    inside = (times >= audio_start + start) & (times < audio_start + end)
    if int(inside.sum()) < 10 or count < GRID_HZ // 2:
        raise AudioFormatError(f"{path} is too short to check ({int(inside.sum())} frames, {start}-{end} s)")
    grid = audio_start + start + np.arange(count) / GRID_HZ
    opening = held(times, np.array(openings, dtype=np.float64), grid)
    piece = audio[int(start * rate) : int(start * rate) + int(count * rate / GRID_HZ)]
    envelope = audio_envelope(piece, rate, GRID_HZ, count)
    env_lag, env_corr = best_lag(opening, envelope, GRID_HZ, max_lag)
    model_lag, model_corr = float("nan"), float("nan")
    if model:
        predicted = model_opening(piece, rate, fps, count, step_hz=GRID_HZ)
        model_lag, model_corr = best_lag(opening, predicted, GRID_HZ, max_lag)
    return SyncCheck(GRID_HZ, int(inside.sum()), env_lag * 1000, env_corr, model_lag * 1000, model_corr)
