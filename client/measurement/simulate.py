"""The whole call in one process, faster than real time: sender, lossy link, receiver.

Sender: the recording is cut into 20 ms blocks; each block is Opus-encoded
and sent when it is complete, and the FU source (the real analysis, or the
reference alignment with a modelled emit latency) emits FU events that are
sent when they are produced. The sender's sample clock may run fast or
slow against the receiver's (`drift_ppm`): media time m is captured at
receiver time ``m / (1 + drift)``.

Link: every message independently takes ``base_delay + X``, X exponential
with its 95th percentile at `jitter` (so reordering happens), and is lost
with probability `loss` (FU events included: a lost first emission is
repaired only by a later revision). With `ordered` a message never
overtakes an earlier one, as on one websocket.

Receiver: `ReceiverPlayout` (jitter buffer, Opus decoder, virtual audio
clock, look-ahead scheduler) on a `ManualClock` that jumps from one event to
the next. The face is sampled at `sample_rate` Hz of receiver time (1 kHz:
FU boundaries sit on a 10 ms grid and held FUs jump, so a coarser sampling
would snap the measured lag to that grid).

Measures (`SimulationResult`):

- mouth-to-ear: receiver time a frame's first sample is played minus the
  receiver time it was captured (no device buffers);
- visual lag and pose RMSE: the jaw actually shown at each sampled instant
  against the jaw an ideal receiver shows for the same media time when
  every event (final revisions) is known in advance; the lag is the shift
  within +-120 ms that best aligns the two (positive: the picture is late).
  Beyond four frames the two are not one motion shifted but different
  motions (an analysis that revises its FUs later than playout shows them
  makes the shown and the ideal jaw differ in shape), and the best shift
  there says nothing about timing; `visual_lag_gain_deg` says how much the
  shift reduces the RMSE, so a lag that explains nothing can be told apart;
- late FU share: FUs first known after their predecessor's key frame was shown;
- underruns: stalls once playout has started, up to the last packet.
"""

from __future__ import annotations

import heapq
import json
import math
import time
import wave
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from lipsynch.client.media.clock import ManualClock, PlayedFrame
from lipsynch.client.media.jitter import AudioPacket, JitterBuffer
from lipsynch.client.media.opus import FRAME_SAMPLES, SAMPLE_RATE, OpusDecoder, OpusEncoder
from lipsynch.client.receiver.playout import ReceiverPlayout
from lipsynch.client.receiver.scheduler import LookAheadScheduler
from lipsynch.common.errors import AudioFormatError, InvalidInput
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import fu_from_arpabet
from lipsynch.common.muscles import JAW, MOUTH_MUSCLES
from lipsynch.common.timeline import FuSpan

FRAME = FRAME_SAMPLES / SAMPLE_RATE
Int16Array = npt.NDArray[np.int16]
JawTrack = Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]]


# -- audio and reference input ------------------------------------------------------


def read_wav(path: str | Path) -> tuple[Int16Array, int]:
    """Mono 16-bit samples and the rate of a WAV file."""
    p = Path(path)
    try:
        with wave.open(str(p), "rb") as w:
            if w.getsampwidth() != 2:
                raise AudioFormatError(f"{p}: only 16-bit PCM WAV is supported")
            rate = w.getframerate()
            channels = w.getnchannels()
            data = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
    except FileNotFoundError:
        raise AudioFormatError(f"{p}: no such file") from None
    except (wave.Error, EOFError) as exc:
        raise AudioFormatError(f"{p}: not a WAV file ({exc})") from None
    if channels > 1:
        data = data.reshape(-1, channels).mean(axis=1).astype(np.int16)
    if data.size == 0:
        raise AudioFormatError(f"{p}: no audio")
    return data.astype(np.int16), rate


def read_audio(path: str | Path) -> Int16Array:
    """The recording at 16 kHz, through the sender's reader when it is there."""
    try:
        from lipsynch.client.audio import read_audio_file
    except ImportError:  # a build without the sender's audio package: plain WAV only
        samples, rate = read_wav(path)
        if rate != SAMPLE_RATE:
            raise AudioFormatError(f"{path}: {rate} Hz; the simulation needs {SAMPLE_RATE} Hz") from None
        return samples
    return np.asarray(read_audio_file(path)).astype(np.int16)


def reference_for(audio: str | Path) -> Path:
    """The alignment next to a recording: ID.wav -> ID.phone.json."""
    p = Path(audio)
    return p.with_name(p.stem + ".phone.json")


def load_reference_spans(path: str | Path) -> list[FuSpan]:
    """FU spans of a forced alignment (*.phone.json), phones mapped with `fu_from_arpabet`."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        phones = [
            (ph["t"], float(ph["b"]), float(ph["b"]) + float(ph["d"])) for w in doc["w"] for ph in w["w"]
        ]
    except FileNotFoundError:
        raise InvalidInput(f"no reference alignment {p}") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidInput(f"{p}: not a phone alignment ({exc})") from None
    return [FuSpan(fu_from_arpabet(t), b, e) for t, b, e in phones if e - b > 1e-9]


# -- FU sources -----------------------------------------------------------------------


@dataclass(frozen=True)
class EmittedFu:
    """An FU event and the sender media time at which it left the sender."""

    sent_at: float
    event: FuEvent


class FuSource(Protocol):
    name: str

    def emissions(self, samples: Int16Array, rate: int) -> list[EmittedFu]: ...


def _block_end(t: float, frame: float = FRAME) -> float:
    return math.ceil(t / frame - 1e-9) * frame


@dataclass
class ReferenceFuSource:
    """FU events from a reference alignment, emitted as a streaming analysis would.

    The first emission (no end) leaves once the FU's identity is stable:
    `decision` seconds into it (or at its end if shorter) plus the analysis
    `lag`, rounded up to a block end; a revision with the end follows `lag`
    after the end.
    """

    spans: Sequence[FuSpan]
    decision: float = 0.03
    lag: float = 0.06
    name: str = "reference"

    def emissions(self, samples: Int16Array, rate: int) -> list[EmittedFu]:
        out: list[EmittedFu] = []
        for seq, span in enumerate(self.spans):
            first = _block_end(span.start + min(span.duration, self.decision) + self.lag)
            last = _block_end(span.end + self.lag)
            out.append(EmittedFu(first, FuEvent(span.fu, span.start, None, seq, 0, first)))
            out.append(EmittedFu(last, FuEvent(span.fu, span.start, span.end, seq, 1, last)))
        return sorted(out, key=lambda e: e.sent_at)


@dataclass
class AnalyzerFuSource:
    """FU events from the sender's streaming analysis, fed block by block.

    `search`: "call" analyses as a live call does (`analysis.streaming.LIVE_CALL`);
    "words" is PocketSphinx's first guesses settled by word decoding, as
    `lipsynch analyze --search words` runs.
    """

    name: str = "analysis"
    search: str = "call"

    @staticmethod
    def available() -> bool:
        try:
            from lipsynch.client.analysis import StreamingAnalyzer  # noqa: F401
        except ImportError:
            return False
        return True

    def emissions(self, samples: Int16Array, rate: int) -> list[EmittedFu]:
        from lipsynch.client.analysis.streaming import LIVE_CALL, AnalyzerConfig, make_analyzer
        from lipsynch.client.audio import AudioBlock

        if self.search not in ("call", "words"):
            raise InvalidInput(f"unknown analysis {self.search!r} (call or words)")
        analyzer = make_analyzer(LIVE_CALL if self.search == "call" else AnalyzerConfig())
        out: list[EmittedFu] = []
        end = 0.0
        for i in range(0, len(samples), FRAME_SAMPLES):
            block = AudioBlock(np.ascontiguousarray(samples[i : i + FRAME_SAMPLES]), i, rate)
            end = block.end
            for event in analyzer.feed(block):
                out.append(EmittedFu(max(end, event.emitted_at or end), event))
        for event in analyzer.finish():
            out.append(EmittedFu(max(end, event.emitted_at or end), event))
        return out


@dataclass
class RecordedFuSource:
    """Emissions recorded once (from another source) and replayed: one analysis, many links."""

    recorded: Sequence[EmittedFu]
    name: str = "recorded"

    @classmethod
    def of(cls, source: FuSource, samples: Int16Array, rate: int = SAMPLE_RATE) -> RecordedFuSource:
        return cls(source.emissions(samples, rate), source.name)

    def emissions(self, samples: Int16Array, rate: int) -> list[EmittedFu]:
        return list(self.recorded)


# -- the link ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkModel:
    """One direction of a network path, as the simulation models it."""

    base_delay: float = 0.02
    jitter: float = 0.06  # 95th percentile of the delay above the base, seconds
    loss: float = 0.0
    ordered: bool = False

    def __post_init__(self) -> None:
        if not (self.base_delay >= 0 and self.jitter >= 0):
            raise InvalidInput("link delay and jitter must be >= 0")
        if not 0.0 <= self.loss < 1.0:
            raise InvalidInput(f"loss must be a probability within [0, 1), got {self.loss}")


class SimulatedLink:
    """Delivers messages with the model's delay and loss; seeded, so runs repeat."""

    def __init__(self, model: LinkModel, seed: int = 0) -> None:
        self.model = model
        self._rng = np.random.default_rng(seed)
        self._scale = model.jitter / math.log(20.0)  # exponential with its p95 at `jitter`
        self._last = -math.inf
        self.sent = 0
        self.lost = 0

    def send(self, at: float) -> float | None:
        """The arrival time of a message sent at receiver time `at`, or None if it is lost."""
        self.sent += 1
        extra = float(self._rng.exponential(self._scale)) if self._scale > 0 else 0.0
        if self.model.loss and float(self._rng.random()) < self.model.loss:
            self.lost += 1
            return None
        arrival = at + self.model.base_delay + extra
        if self.model.ordered:
            arrival = max(arrival, self._last)
            self._last = arrival
        return arrival


# -- the run ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SimulationConfig:
    jitter: float = 0.0
    loss: float = 0.0
    drift_ppm: float = 0.0
    seed: int = 0
    base_delay: float = 0.02
    ordered: bool = False
    fps: float = 30.0
    sample_rate: float = 1000.0
    bitrate: int = 20000


@dataclass
class SimulationResult:
    audio: str
    fu_source: str
    duration_s: float
    jitter_ms: float
    loss: float
    drift_ppm: float
    playout_delay_ms: float
    audio_target_delay_ms: float
    mouth_to_ear_p50_ms: float
    mouth_to_ear_p95_ms: float
    mouth_to_ear_p99_ms: float
    visual_lag_ms: float
    pose_rmse_deg: float
    visual_lag_gain_deg: float
    late_fu_share: float
    very_late_fu_share: float
    underruns: int
    concealed: int
    late_audio_drops: int
    skipped: int
    stretched: int
    fu_events: int
    corrections: int
    audio_kbps: float
    sim_seconds: float
    #: The face as shown against the clip's reference alignment (None without one): jaw, lips.
    shown_jaw_rmse_vs_reference: float | None = None
    shown_lip_rmse_vs_reference: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float):
                out[key] = round(value, 4)
        return out


def best_lag(
    times: npt.NDArray[np.float64],
    shown: npt.NDArray[np.float64],
    ideal: JawTrack,
    max_lag: float = 0.12,
    step: float = 0.001,
) -> tuple[float, float]:
    """The lag τ minimising RMS(shown(t) - ideal(t - τ)) and that RMS; τ > 0: shown is late."""
    best = (0.0, math.inf)
    for lag in np.arange(-max_lag, max_lag + step / 2, step):
        err = float(np.sqrt(np.mean((shown - ideal(times - lag)) ** 2)))
        if err < best[1] - 1e-12:
            best = (float(lag), err)
    return best


def _ideal_jaw(
    events: Sequence[FuEvent], fps: float, start: float, end: float, step: float = 0.001
) -> JawTrack:
    """The jaw an ideal receiver shows, every event (final revisions) known in advance."""
    final: dict[int, FuEvent] = {}
    for e in events:
        if e.seq not in final or e.revision > final[e.seq].revision:
            final[e.seq] = e
    ideal = LookAheadScheduler(fps)
    for e in final.values():
        ideal.add_fu(e, 0.0)
    grid = np.arange(start - 0.3, end + 0.3, step)
    jaw = np.array([ideal.pose(float(t))[JAW] for t in grid])

    def at(t: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return np.asarray(np.interp(t, grid, jaw), dtype=np.float64)

    return at


def simulate(
    samples: Int16Array,
    source: FuSource,
    config: SimulationConfig = SimulationConfig(),
    *,
    audio_name: str = "",
    on_audio: Callable[[PlayedFrame, Int16Array], None] | None = None,
    progress: Callable[[float], None] | None = None,
    reference: Sequence[FuSpan] | None = None,
) -> SimulationResult:
    """Run one call through the simulated link and measure it (see the module doc)."""
    t_start = time.perf_counter()
    rate = SAMPLE_RATE
    drift = 1.0 + config.drift_ppm * 1e-6
    if drift <= 0:
        raise InvalidInput("drift must be above -1e6 ppm")

    def wall(media: float) -> float:  # receiver time at which the sender's clock reads `media`
        return media / drift

    model = LinkModel(config.base_delay, config.jitter, config.loss, config.ordered)
    link = SimulatedLink(model, config.seed)

    encoder = OpusEncoder(rate=rate, bitrate=config.bitrate)
    n_frames = len(samples) // FRAME_SAMPLES
    audio_bytes = 0
    outgoing: list[tuple[float, int, AudioPacket | FuEvent]] = []  # (sender media time, order, message)
    for k in range(n_frames):
        payload = encoder.encode(samples[k * FRAME_SAMPLES : (k + 1) * FRAME_SAMPLES])
        audio_bytes += len(payload)
        outgoing.append(((k + 1) * FRAME, len(outgoing), AudioPacket(k, k * FRAME, payload)))
    emitted = source.emissions(samples, rate)
    outgoing += [(item.sent_at, len(outgoing) + i, item.event) for i, item in enumerate(emitted)]
    outgoing.sort(key=lambda o: (o[0], o[1]))  # one sender: messages leave in time order
    arrivals: list[tuple[float, int, AudioPacket | FuEvent]] = []
    for sent_at, order, message in outgoing:
        at = link.send(wall(sent_at))
        if at is not None:
            heapq.heappush(arrivals, (at, order, message))
    duration = n_frames * FRAME
    last_media = (n_frames - 1) * FRAME

    clock = ManualClock(0.0)
    scheduler = LookAheadScheduler(config.fps)
    played: list[PlayedFrame] = []
    underruns_before_end = 0

    def heard(item: PlayedFrame, pcm: Int16Array) -> None:
        nonlocal underruns_before_end
        played.append(item)
        frame = item.frame
        if frame is not None and frame.underrun and frame.media_time < last_media - 1e-9:
            underruns_before_end += 1
        if on_audio is not None:
            on_audio(item, pcm)

    receiver = ReceiverPlayout(
        clock,
        scheduler=scheduler,
        jitter_buffer=JitterBuffer(FRAME),
        decoder=OpusDecoder(rate),
        on_audio=heard,
        start=0.0,
    )
    end_wall = wall(duration) + config.base_delay + 0.6 + 8 * config.jitter
    tick = 1.0 / config.sample_rate
    next_tick = 0.0
    ticks = 0
    audio_arrival: dict[int, float] = {}
    shown_t: list[float] = []
    shown_jaw: list[float] = []
    shown_lips: list[list[float]] = []
    while next_tick <= end_wall:
        while arrivals and arrivals[0][0] <= next_tick:
            at, _, message = heapq.heappop(arrivals)
            clock.set(max(clock.now(), at))
            if isinstance(message, AudioPacket):
                receiver.on_audio_packet(message, at)
                audio_arrival.setdefault(message.seq, at)
            else:
                receiver.on_fu(message, at)
        clock.set(max(clock.now(), next_tick))
        m = receiver.media_time()
        pose = receiver.scheduler.pose(m)
        if receiver.jitter_buffer.started and m < last_media:
            shown_t.append(m)
            shown_jaw.append(pose[JAW])
            shown_lips.append([pose[name] for name in MOUTH_MUSCLES])
        ticks += 1
        if progress is not None and ticks % 500 == 0:
            progress(min(1.0, next_tick / end_wall))
        next_tick = ticks * tick  # from the start, so the ticks do not accumulate rounding

    m2e = np.array(
        [p.at - wall(p.frame.media_time) for p in played if p.frame is not None and p.frame.kind == "audio"]
    )
    if m2e.size == 0:
        raise InvalidInput("no audio was played: the recording is shorter than one frame?")
    times = np.asarray(shown_t)
    jaw = np.asarray(shown_jaw)
    ideal = _ideal_jaw([e.event for e in emitted], config.fps, 0.0, duration)
    lag, rmse_lag = best_lag(times, jaw, ideal)
    rmse = float(np.sqrt(np.mean((jaw - ideal(times)) ** 2)))
    stats = receiver.jitter_buffer.stats
    sstats = scheduler.stats
    vs_reference: tuple[float | None, float | None] = (None, None)
    if reference is not None:
        vs_reference = _against_reference(times, jaw, np.asarray(shown_lips), reference, config.fps)
    return SimulationResult(
        audio=audio_name,
        fu_source=source.name,
        duration_s=duration,
        jitter_ms=config.jitter * 1000,
        loss=config.loss,
        drift_ppm=config.drift_ppm,
        playout_delay_ms=scheduler.playout_delay * 1000,
        audio_target_delay_ms=stats.target_delay * 1000,
        mouth_to_ear_p50_ms=float(np.percentile(m2e, 50)) * 1000,
        mouth_to_ear_p95_ms=float(np.percentile(m2e, 95)) * 1000,
        mouth_to_ear_p99_ms=float(np.percentile(m2e, 99)) * 1000,
        visual_lag_ms=lag * 1000,
        pose_rmse_deg=rmse,
        visual_lag_gain_deg=rmse - rmse_lag,
        late_fu_share=sstats.late_share,
        very_late_fu_share=sstats.very_late / sstats.fus if sstats.fus else 0.0,
        underruns=underruns_before_end,
        concealed=stats.concealed,
        late_audio_drops=stats.late_drops,
        skipped=stats.skipped,
        stretched=stats.stretched,
        fu_events=len(emitted),
        corrections=sstats.corrections,
        audio_kbps=audio_bytes * 8 / duration / 1000,
        sim_seconds=time.perf_counter() - t_start,
        shown_jaw_rmse_vs_reference=vs_reference[0],
        shown_lip_rmse_vs_reference=vs_reference[1],
        extra={"mouth_to_ear_stages_ms": _stages(played, audio_arrival, wall)},
    )


def _against_reference(
    times: npt.NDArray[np.float64],
    jaw: npt.NDArray[np.float64],
    lips: npt.NDArray[np.float64],
    reference: Sequence[FuSpan],
    fps: float,
) -> tuple[float, float]:
    """Jaw and lip RMSE of the face shown against the reference alignment's, at the same media times."""
    timeline = LookAheadScheduler(fps)
    for i, span in enumerate(reference):
        timeline.add_fu(FuEvent(span.fu, span.start, span.start + span.duration, seq=i), 0.0)
    ref = [timeline.pose(float(t)) for t in times]
    ref_jaw = np.array([p[JAW] for p in ref])
    ref_lips = np.array([[p[name] for name in MOUTH_MUSCLES] for p in ref])
    return (
        float(np.sqrt(np.mean((jaw - ref_jaw) ** 2))),
        float(np.sqrt(np.mean(np.sum((lips - ref_lips) ** 2, axis=1)))),
    )


def _stages(
    played: Sequence[PlayedFrame], arrival: dict[int, float], wall: Callable[[float], float]
) -> dict[str, dict[str, float]]:
    """Mouth-to-ear split into packetisation, network and jitter buffer (p50, p95, ms)."""
    rows = [
        (wall(p.frame.media_time), arrival[p.frame.seq], p.at)
        for p in played
        if p.frame is not None and p.frame.kind == "audio" and p.frame.seq in arrival
    ]
    if not rows:
        return {}
    capture, arrived, out = (np.array(c) for c in zip(*rows, strict=True))
    sent = capture + FRAME
    stages = {"packetisation": sent - capture, "network": arrived - sent, "jitter_buffer": out - arrived}
    return {
        name: {
            "p50": round(float(np.percentile(v, 50)) * 1000, 2),
            "p95": round(float(np.percentile(v, 95)) * 1000, 2),
        }
        for name, v in stages.items()
    }


def write_wav(path: str | Path, blocks: Sequence[Int16Array], rate: int = SAMPLE_RATE) -> None:
    """Write int16 blocks as one mono WAV."""
    data = np.concatenate(list(blocks)) if blocks else np.zeros(0, dtype=np.int16)
    try:
        with wave.open(str(path), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(rate)
            w.writeframes(data.astype("<i2").tobytes())
    except OSError as exc:
        raise InvalidInput(f"cannot write {path}: {exc.strerror or exc}") from None
