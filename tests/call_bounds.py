"""What a call's figures may be at any speed, from its latency.json, for the tests of calls on one machine.

Between two parties on this machine the "network" stage is this machine's
scheduling. Beside two busy loops at load 10 (two test files at a time) a
loopback call's packets took up to 2.1 s from A's socket to B's receiver,
the relay's and B's process starved; B's playout ran late too (the jitter
buffer's stage 533 ms at p99 against its 300 ms cap), it drew 2.8 frames a
second and underran 133 times in 265 packets. That is speed, which the
benchmarks measure. Where the machine delivered the packets in time (B's
process then kept up: it is the one that reads them), a delay past the
bound, a receiver holding packets past its cap, or a stream of underruns is
a bug; a test of a call checks those whenever a run shows that it did.
"""

from __future__ import annotations

from typing import Any

from lipsynch.client.receiver.settings import CALL_JITTER

#: Network p99 (ms) within which the machine delivered the packets in time (quiet loopback calls: a few
#: ms, 24 ms at load 10 in a run that kept up; 357-1977 ms in runs that did not).
DELIVERED_IN_TIME_MS = 100.0
#: How late past its due time the playout may hand over a packet while it keeps up (a tick or two).
PLAYOUT_SLACK_MS = 60.0


def delivered_in_time(report: dict[str, Any]) -> bool:
    """Whether this machine got the call's packets from one party to the other in time."""
    network = report["stages_ms"]["network"]["p99"]
    return network is not None and network <= DELIVERED_IN_TIME_MS


def assert_delay_bounded(
    report: dict[str, Any], bound_ms: float, held_s: float = 0.0, what: object = "", at: str = "p99"
) -> None:
    """Where the packets came in time: the receiver's hold within its cap and the whole delay's `at`
    percentile within `bound_ms` (both past what the start waited for, `held_s`)."""
    if not delivered_in_time(report):
        return
    m2e, stages = report["mouth_to_ear_ms"], report["stages_ms"]
    held_ms = 1000.0 * held_s
    hold = stages["jitter_buffer"][at]
    assert hold <= 1000.0 * CALL_JITTER.max_delay + held_ms + PLAYOUT_SLACK_MS, (
        f"{what} held {hold} ms: {stages}"
    )
    assert m2e[at] <= bound_ms + held_ms, f"{what} packets came in time, still {m2e}: {stages}"


#: Syllables come 4-5 a second: a face drawn fewer times a second than this cannot follow them, and its
#: correlation with the voice says nothing (0.0 at 2.8 frames a second beside two busy loops).
FOLLOWS_AT_FPS = 10.0
#: A correlation above 0.3 with the voice, and the lag read from its peak, need three frames a syllable:
#: at 10-15 frames a second loopback calls measured 0.20-0.26, and from 58 frames drawn in 5.5 s the lag
#: came out at the search's edge, 300 ms. Busy suites drew 18 or more.
TIMED_AT_FPS = 15.0


def drawn_enough_to_follow(display_fps: float) -> bool:
    """Whether a receiver drew often enough for its mouth's correlation with the voice to be measured."""
    return display_fps >= FOLLOWS_AT_FPS


def drawn_enough_to_time(display_fps: float) -> bool:
    """Whether a receiver drew often enough for its picture's lag behind the sound to be measured."""
    return display_fps >= TIMED_AT_FPS


#: A receiver that draws fewer frames a second than this has stopped drawing: starved runs drew 2.8-3.0.
DRAWING_FPS = 1.0


def in_step_lag(check: dict[str, Any]) -> float | None:
    """The picture's lag behind the sound (ms) from a recording's check, by the measure that finds its
    peak: the model's jaw or the sound's envelope, whichever correlates (above 0.3) nearer in step; None
    where neither does. One can miss its peak: the model's 257 ms at 0.46 beside the envelope's 9 ms at
    0.56 and the call's own AV sync of 0 ms (a duplex call at load 7)."""
    measures = [(check["model_lag_ms"], check["model_correlation"])]
    measures.append((check["envelope_lag_ms"], check["envelope_correlation"]))
    lags = [float(lag) for lag, corr in measures if corr > 0.3]
    return min(lags, key=abs) if lags else None
