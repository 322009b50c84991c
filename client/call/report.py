"""One party's figures after a call: what `latency.json` and `lipsynch call --stats` hold.

The latency log's report (mouth-to-ear, its timeline and growth, AV sync,
stages, FU timing) with the receiver's playout state beside it: the delays
the jitter buffer and the scheduler ended on, underruns, frames, the
display rate (frames drawn with a fresh pose per second, not frames
written to a file) and the sizes the face was drawn at to keep that rate.
"""

from __future__ import annotations

from typing import Any

from .participant import Participant


def call_report(participant: Participant) -> dict[str, Any]:
    core = participant.receiver
    report: dict[str, Any] = participant.latency.report()
    playout = participant.playout
    report["display_fps"] = round(playout.display_fps, 2) if playout is not None else 0.0
    report["playout"] = {
        "playout_delay_ms": round(core.scheduler.playout_delay * 1000, 1),
        "jitter_buffer_target_ms": round(core.jitter.target_delay * 1000, 1),
        "underruns": core.underruns_mid_stream(),
        "underruns_total": core.jitter.stats.underruns,
        "concealed": core.jitter.stats.concealed,
        "skipped": core.jitter.stats.skipped,  # frames dropped to bring the delay back to its target
        "start_held_ms": round(core.jitter.stats.start_held * 1000, 1),  # waited for the peer's face
        "frames_shown": core.stats.frames_shown,
        "frames_late": core.stats.frames_late,
        "frames_repeated": core.stats.frames_repeated,
        "late_fu_share": round(core.scheduler.stats.late_share, 4),
        "easing_frame_share": round(core.scheduler.stats.easing_share, 4),
        "display_slowdowns": playout.slowdowns if playout is not None else 0,
        "render_scale": playout.render_scale.summary() if playout is not None else {},
    }
    return report
