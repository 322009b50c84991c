"""Stage stamps of a call, and the latency figures they give (docs/design.md section 5.2).

Every audio packet is stamped at each stage it passes, in wall-clock seconds
of the machine that runs the stage:

    capture -> send -> server -> receive -> playout

(capture: the block left the audio source; send: its Opus packet went to
the socket; server: the relay received it, known for packets followed by a
probe; receive: the peer parsed it; playout: the jitter buffer handed it to
the audio output). Mouth-to-ear is playout minus capture, plus the output
device's buffer where there is one (none headless). Both ends share one
clock in a loopback call; across machines the receiver's stamps are moved
onto the sender's clock by the offset the ping probes measure.

AV sync error is the media time of the pose on screen minus the media time
of the audio being heard at the same instant. FU events are stamped too:
analysis emit latency (media time), and their margin: how long before its
media time was due to play an FU's first revision arrived.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

#: Media seconds per audio packet: a packet's seq times this is its media time.
FRAME_SECONDS = 0.02
AUDIO_STAGES: tuple[str, ...] = ("capture", "send", "server", "receive", "playout")
#: The stage intervals reported, named by what takes the time.
STAGE_INTERVALS: tuple[tuple[str, str, str], ...] = (
    ("encode", "capture", "send"),
    ("uplink", "send", "server"),
    ("downlink", "server", "receive"),
    ("network", "send", "receive"),
    ("jitter_buffer", "receive", "playout"),
)


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile of `values` (NaN for none)."""
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else math.nan


def summarise(
    values: Sequence[float], qs: Iterable[int] = (50, 95, 99), *, mean: bool = False
) -> dict[str, float | int | None]:
    """Percentiles, count and max; percentiles are None (JSON null) without values. With `mean`, the
    mean too: the stages' means add up to mouth-to-ear's, where their medians need not."""
    out: dict[str, float | int | None] = {
        f"p{q}": round(percentile(values, q), 3) if values else None for q in qs
    }
    out["count"] = len(values)
    if values:
        out["max"] = round(max(values), 3)
    if mean:
        out["mean"] = round(float(np.mean(values)), 3) if values else None
    return out


def latency_growth(values: Sequence[float]) -> float | None:
    """p95 over the last third of a call minus p95 over the first third (docs/design.md section 5.2)."""
    third = len(values) // 3
    if third < 5:
        return None
    return round(percentile(values[-third:], 95) - percentile(values[:third], 95), 3)


@dataclass
class LatencyLog:
    """Collects stamps from both ends of a call; pure, no clocks of its own."""

    device_latency: float = 0.0  # the output device's buffer, seconds (0 headless)
    audio: dict[int, dict[str, float]] = field(default_factory=dict)
    av_sync: list[float] = field(default_factory=list)  # seconds, pose minus audio media time
    fu_emit: list[float] = field(default_factory=list)  # seconds of media time
    fu_margin: list[float] = field(default_factory=list)  # seconds; negative = arrived late
    render: list[float] = field(default_factory=list)  # seconds per rendered frame
    display_lateness: list[float] = field(default_factory=list)  # seconds a frame was ready after its slot

    def stamp(self, seq: int, stage: str, wall: float) -> None:
        if stage not in AUDIO_STAGES:
            raise ValueError(f"unknown stage {stage!r}")
        self.audio.setdefault(seq, {}).setdefault(stage, wall)

    def add_av_sync(self, pose_media_time: float, audio_media_time: float) -> None:
        self.av_sync.append(pose_media_time - audio_media_time)

    def add_fu(self, emit_latency: float | None, margin: float | None) -> None:
        if emit_latency is not None:
            self.fu_emit.append(emit_latency)
        if margin is not None:
            self.fu_margin.append(margin)

    def mouth_to_ear(self) -> list[float]:
        return [
            s["playout"] - s["capture"] + self.device_latency
            for s in self.audio.values()
            if "playout" in s and "capture" in s
        ]

    def timeline(self) -> tuple[list[float], list[float]]:
        """Mouth-to-ear of every probed packet in media order: (media seconds, seconds)."""
        media: list[float] = []
        m2e: list[float] = []
        for seq in sorted(self.audio):
            s = self.audio[seq]
            if "playout" in s and "capture" in s:
                media.append(seq * FRAME_SECONDS)
                m2e.append(s["playout"] - s["capture"] + self.device_latency)
        return media, m2e

    def interval(self, start: str, end: str) -> list[float]:
        return [s[end] - s[start] for s in self.audio.values() if start in s and end in s]

    def report(self) -> dict[str, object]:
        """The content of latency.json: milliseconds throughout."""
        ms = 1000.0
        stages = {
            name: summarise([v * ms for v in self.interval(a, b)], mean=True)
            for name, a, b in STAGE_INTERVALS
        }
        device = self.device_latency * ms
        stages["device"] = {"p50": device, "p95": device, "mean": device}
        stages["render"] = summarise([v * ms for v in self.render])
        stages["display_lateness"] = summarise([v * ms for v in self.display_lateness])
        av = [abs(v) * ms for v in self.av_sync]
        late = sum(1 for m in self.fu_margin if m < 0)
        media, m2e = self.timeline()
        return {
            "mouth_to_ear_ms": summarise([v * ms for v in m2e], mean=True),
            "latency_growth_ms": latency_growth([v * ms for v in m2e]),
            "timeline": {
                "media_s": [round(m, 2) for m in media],
                "mouth_to_ear_ms": [round(v * ms, 1) for v in m2e],
            },
            "av_sync_ms": summarise(av, (50, 95)),
            "av_sync_signed_ms": summarise([v * ms for v in self.av_sync], (5, 50, 95)),
            "stages_ms": stages,
            "fu": {
                "emit_latency_ms": summarise([v * ms for v in self.fu_emit], (50, 95)),
                "arrival_margin_ms": summarise([v * ms for v in self.fu_margin], (5, 50, 95)),
                "late_share": round(late / len(self.fu_margin), 4) if self.fu_margin else 0.0,
            },
        }
