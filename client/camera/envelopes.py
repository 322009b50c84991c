"""The camera's weights over time as expression events for the wire (sans I/O), change-only.

The camera's estimate is a signal, not a gesture with an end known in
advance; the wire's events are envelopes. Each channel (one name the wire
knows) is one event, re-sent under the same sequence number when its
signal has moved, so the receiver replaces it (`LookAheadScheduler.add_expression`):

    the last knots (`window` s)  ->  now's value  ->  held `hold` s  ->  0 after `ease` s

The window covers what the receiver has still to show when the event
arrives (its playout runs about 0.2 s behind capture), so a replacement
never cuts a stretch it has not shown; the held tail carries the value to
the next message, and a camera that stops (the video ended, the thread
died) lets the face ease back to neutral by itself. What is sent is the
signal at whole tenths: a new knot goes when the value moved by `step`
(0.1) from the last one sent, at most one message a channel every
`min_interval` s (the newest value then); a steady non-zero value is
re-sent every `refresh` s to keep its tail ahead; neutral sends nothing.
A blink goes once, when the lids close, as a whole blink's envelope (as
`BlinkGenerator`'s). So a still face costs nothing, a smile a handful of
messages, a blink one. The 8 s round-trip script, a new expression every
second and five blinks, with the estimator's noise on our own face, costs
2.1 kbit/s (7.9 when every frame's change went with the last 0.6 s of
knots, 2.5 with a dead zone of 0.08): most of it is the noise of estimates
that flicker around 0.2.

What each estimate drives (`CHANNELS`): the camera never moves the jaw or
the lips that speak (the mouth stays the FUs'): of the mouth only the
smile's corners (zygomatic major, risorius) and sadness's (depressor anguli
oris), which the max rule sets against the FUs' as it does key 1's smile.
Surprise is its brows (the preset's jaw is left out), anger its corrugator
(the preset's raised upper lip and pursed lips are left out).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from lipsynch.common.events import ExpressionEvent

from .expression import Reading

#: Estimate -> (wire name, share of the estimate) it drives; several estimates of one name max.
CHANNELS: Mapping[str, tuple[tuple[str, float], ...]] = {
    "smile": (("smile", 1.0),),
    "surprise": (("FRONT_IN", 1.0), ("FRONT_LAT", 1.0)),
    "frown": (("frown", 1.0),),
    "sadness": (("sadness", 1.0),),
    "anger": (("CORR", 1.0),),
    "blink": (("blink", 1.0),),
}
#: A blink weight from which the lids count as shut (a blink is sent): the default head's blinks read
#: 0.75-0.9, a head fitted to a photo's 0.16-0.42, and open eyes 0 (under the estimator's dead zone).
BLINK_THRESHOLD = 0.3
#: Sequence numbers of the camera's events (the sender renumbers each source's own).
SEQ_BASE = 5_000_000


@dataclass
class _Channel:
    name: str
    seq: int
    #: the signal so far, piecewise linear (the last `window` s of it)
    knots: deque[tuple[float, float]] = field(default_factory=deque)
    sent_at: float | None = None


def _ms(t: float) -> float:
    return round(t, 3)


class CameraExpressions:
    """Readings in, the expression events to (re-)send out."""

    def __init__(
        self,
        window: float = 0.35,
        hold: float = 1.0,
        ease: float = 0.3,
        step: float = 0.1,
        refresh: float = 0.7,
        min_interval: float = 0.2,
    ) -> None:
        self.window = window
        self.hold = hold
        self.ease = ease
        self.step = step
        self.refresh = refresh
        self.min_interval = min_interval
        names = sorted({name for outs in CHANNELS.values() for name, _ in outs})
        self._channels = {name: _Channel(name, SEQ_BASE + i) for i, name in enumerate(names)}
        self._blink_open = True  # the lids are open: the next closing is a blink
        self.events_made = 0

    def channel_values(self, weights: Mapping[str, float]) -> dict[str, float]:
        values = dict.fromkeys(self._channels, 0.0)
        for estimate, outs in CHANNELS.items():
            for name, share in outs:
                values[name] = max(values[name], share * float(weights.get(estimate, 0.0)))
        return values

    def update(self, readings: Iterable[Reading]) -> list[ExpressionEvent]:
        """The events to send after these readings (at most one per channel)."""
        due: dict[str, ExpressionEvent] = {}
        for reading in readings:
            t = _ms(reading.t)
            for name, value in self.channel_values(reading.weights).items():
                value = min(max(value, 0.0), 1.0)
                ch = self._channels[name]
                event = self._blink(ch, t, value) if name == "blink" else self._advance(ch, t, value)
                if event is not None:
                    due[name] = event
        self.events_made += len(due)
        return list(due.values())

    def _blink(self, ch: _Channel, t: float, value: float) -> ExpressionEvent | None:
        """A whole blink, once, when the lids close (they open on their own at the receiver)."""
        if self._blink_open and value >= BLINK_THRESHOLD:
            self._blink_open = False
            start = max(0.0, t - 0.04)
            return ExpressionEvent(
                ch.name, ((start, 0.0), (t, 1.0), (t + 0.05, 1.0), (t + 0.19, 0.0)), seq=ch.seq
            )
        if value < BLINK_THRESHOLD / 2:
            self._blink_open = True
        return None

    def _advance(self, ch: _Channel, t: float, value: float) -> ExpressionEvent | None:
        level = round(value / self.step) * self.step if value > 0.0 else 0.0
        last_t, last = ch.knots[-1] if ch.knots else (None, 0.0)
        if last_t is not None and t <= last_t:
            return None  # not after the last frame: nothing new
        changed = abs(value - last) >= self.step - 1e-9 or (level == 0.0) != (last == 0.0)
        stale = last > 0.0 and ch.sent_at is not None and t - ch.sent_at >= self.refresh
        if not (changed or stale):
            return None
        if ch.sent_at is not None and t - ch.sent_at < self.min_interval and level != 0.0:
            return None  # the newest value goes at the next turn
        if not changed:
            ch.knots.append((t, last))  # held: the tail moves on
        else:
            plateau = _ms(t - 0.034)
            if plateau >= 0.0 and (last_t is None or plateau - last_t > 0.015):
                ch.knots.append((plateau, last))  # the signal held `last` until the frame before this one
            ch.knots.append((t, round(level, 3)))
        while len(ch.knots) > 2 and ch.knots[1][0] < t - self.window:
            ch.knots.popleft()
        points = list(ch.knots)
        held = ch.knots[-1][1]
        if held > 0.0:
            points += [(_ms(t + self.hold), held), (_ms(t + self.hold + self.ease), 0.0)]
            ch.sent_at = t
        else:
            ch.sent_at = None  # back at neutral: nothing more until it moves
        return ExpressionEvent(ch.name, tuple(_strictly_increasing(points)), seq=ch.seq)


def _strictly_increasing(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for t, v in points:
        if out and round(t * 1000) <= round(out[-1][0] * 1000):
            continue  # the wire carries whole milliseconds
        out.append((t, v))
    return out
