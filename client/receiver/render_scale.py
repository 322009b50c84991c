"""`RenderScale`: how large to draw the face so that drawing keeps up with the frame rate.

When frames take nearly a whole slot (two parties drawing on two cores),
the display would show two slots of three; drawing the face at 0.8 or 0.64
of each side (0.5 at worst) and stretching it (`face.reduced`) keeps every
slot, if a smaller face draws faster, and lips that move ten times a second
need the slots more than the last pixel of sharpness. Video calls adapt the
same way: resolution first, frame rate last.

How much a smaller face saves is not known in advance: on a CPU rasteriser
that shades every pixel it is most of a frame's cost, but a renderer that
redraws only what changed (`face.redraw`) costs about as much at any size.
So the rule measures it: when it changes size it compares the mean drawing
time over the last `HOLD` seconds at the size it left with the mean over the
first `HOLD` seconds at the new one (leaving out the first frame, which
draws the whole frame at its new size). That gives the ratio of the two
sizes' costs on this machine; under load both grow together, so the ratio
outlasts the load.

The rule, after any change waiting `HOLD` seconds before the next:

- step down a size when the smoothed drawing time passes `DOWN_SHARE` of a
  slot, unless that smaller size just proved no faster;
- a step down that made frames less than `GAIN` times faster is undone at
  once, and that size is not tried again for `HOLD_UP` seconds, doubled
  each time it proves no faster again;
- step back up when today's time times the measured ratio (at most the
  ratio of the areas: more is contention, or a load that changed while it
  measured) is under `UP_SHARE` of a slot: after a transient load that is
  as soon as the frames are fast again;
- `HOLD_UP` seconds after the last change, try the larger size if today's
  time alone is under `UP_SHARE`, so that a ratio measured in a bad moment
  cannot keep the face small;
- a larger size given up again within `HOLD_UP` of growing to it (a failed
  try) doubles `HOLD_UP` (to `MAX_HOLD_UP`), and growing then waits that
  long, unless frames at the smaller size get `EASED` times faster (the
  load eased), so that a machine at the edge does not swing between two
  sizes.

Pure: the caller passes how long each frame took to draw.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

#: The sizes the face is drawn at, as shares of each side of the frame.
SIZES = (1.0, 0.8, 0.64, 0.5)
DOWN_SHARE = 0.8
UP_SHARE = 0.6
GAIN = 1.1  # a step down that made frames less than this much faster did not help
HOLD = 1.0  # seconds after a change before the next one
HOLD_UP = 4.0  # seconds before retrying a size that failed; doubled each time it fails again
MAX_HOLD_UP = 32.0
EASED = 0.75  # frames this much faster than after a failed try: the load eased, no need to wait
SMOOTHING = 0.15  # weight of the newest frame in the smoothed drawing time


@dataclass
class RenderScale:
    """The drawing size for one display running at `fps`."""

    fps: float
    level: int = 0  # index into SIZES
    draw_time: float | None = None  # seconds a frame takes to draw at this size, smoothed
    changes: int = 0
    frames_at: dict[float, int] = field(default_factory=dict)  # frames drawn at each size
    #: level L -> the time to draw at SIZES[L - 1] over the time at SIZES[L], as last measured
    _ratios: dict[int, float] = field(default_factory=dict)
    _clock: float = 0.0  # seconds of frames since the start
    _since_change: float = 0.0  # seconds of frames since the last change
    _left: tuple[int, float] | None = None  # the level left at the last change and its time there
    #: the frames drawn at this size over the last `HOLD` (not the first after a change, which draws the
    #: whole frame at its new size): their mean, not the smoothed time that crossed a bound, is compared
    _recent: deque[float] = field(default_factory=deque)
    _grew: bool = False  # the last change was a step up
    #: the last change gave up a larger size within `_hold_up` of growing to it (a failed try): the time
    #: measured here after it (the first `HOLD`), else None
    _failed: float | None = None
    _hold_up: float = HOLD_UP
    _no_gain_until: dict[int, float] = field(default_factory=dict)  # level -> `_clock`: not tried before
    _no_gain_hold: dict[int, float] = field(default_factory=dict)
    _warnings: list[str] = field(default_factory=list)

    @property
    def scale(self) -> float:
        return SIZES[self.level]

    @property
    def period(self) -> float:
        return 1.0 / self.fps

    def drawn(self, seconds: float) -> float | None:
        """A frame took `seconds` to draw at `scale`: the new scale if it changes, else None."""
        self.frames_at[self.scale] = self.frames_at.get(self.scale, 0) + 1
        t = max(0.0, seconds)
        step = max(self.period, t)  # a frame stands for at least its slot
        self._clock += step
        self._since_change += step
        self.draw_time = t if self.draw_time is None else self.draw_time + SMOOTHING * (t - self.draw_time)
        if self._since_change > step or self.changes == 0:
            self._recent.append(t)
            if len(self._recent) > math.ceil(HOLD * self.fps):
                self._recent.popleft()
        if self._since_change < HOLD:
            return None
        if self._left is not None and self._learn():
            return self._change(self.level - 1, undo=True)
        if self.draw_time > DOWN_SHARE * self.period and self.level + 1 < len(SIZES):
            if self._clock >= self._no_gain_until.get(self.level + 1, 0.0):
                return self._change(self.level + 1)
            return None  # a smaller face was no faster a moment ago
        if self.level > 0 and self._may_grow():
            return self._change(self.level - 1)
        return None

    def _learn(self) -> bool:
        """The first `HOLD` at a new size is over: the two sizes' ratio. True to undo a useless step down."""
        assert self._left is not None
        left, before = self._left
        self._left = None
        now = self._measured()
        down = left < self.level
        larger, smaller = (before, now) if down else (now, before)
        pair = max(left, self.level)
        self._ratios[pair] = ratio = larger / max(smaller, 1e-6)
        if self._failed is not None:
            self._failed = now
        if not down:
            return False
        if ratio >= GAIN:
            self._no_gain_hold.pop(pair, None)  # it helped: the next time it does not, wait HOLD_UP again
            return False
        hold = self._no_gain_hold.get(pair, HOLD_UP)
        self._no_gain_until[pair] = self._clock + hold
        self._no_gain_hold[pair] = min(MAX_HOLD_UP, 2 * hold)
        return True

    def _measured(self) -> float:
        assert self.draw_time is not None
        return sum(self._recent) / len(self._recent) if self._recent else self.draw_time

    def _may_grow(self) -> bool:
        """Whether a size larger would draw within `UP_SHARE` of a slot (as measured; tried after a hold)."""
        assert self.draw_time is not None
        waited = self._since_change >= self._hold_up
        if self._failed is not None and not waited and self._measured() >= EASED * self._failed:
            return False  # a failed try waits, unless frames here got faster since (the load eased)
        # As measured, but no more than the areas' ratio: more is contention or a load that changed while
        # it measured, which a try settles (and a failed try waits `_hold_up` before the next).
        ratio = min(self._ratios.get(self.level, math.inf), (SIZES[self.level - 1] / self.scale) ** 2)
        if waited:
            ratio = min(ratio, 1.0)  # try it: what was measured there may be stale
        return self.draw_time * ratio < UP_SHARE * self.period

    def _change(self, level: int, undo: bool = False) -> float:
        assert self.draw_time is not None
        before = self.draw_time
        down = level > self.level
        failed = down and self._grew and self._since_change < self._hold_up
        self._failed = math.inf if failed else None
        if failed:
            self._hold_up = min(MAX_HOLD_UP, 2 * self._hold_up)  # it grew and could not keep up: wait longer
        self._grew = not down and not undo
        self._left = None if undo else (self.level, self._measured())
        self._recent.clear()
        # until frames say better: the time at the new size as the ratio measured last predicts it
        ratio = max(1e-6, self._ratios.get(level if down else self.level, 1.0))
        self.draw_time = before / ratio if down else before * ratio
        smaller = self.scale
        self.level = level
        self._since_change = 0.0
        self.changes += 1
        if down:
            self._warnings.append(
                f"drawing the face at {self.scale:.0%} size to keep {self.fps:.0f} frames a second "
                f"(frames took {1000 * before:.0f} ms of a {1000 * self.period:.0f} ms slot)"
            )
        elif undo:
            self._warnings.append(
                f"drawing the face at {self.scale:.0%} size again: at {smaller:.0%} it drew no faster "
                f"({1000 * before:.0f} ms a frame)"
            )
        elif level == 0:
            self._warnings.append("drawing the face at full size again")
        return self.scale

    def warnings(self) -> list[str]:
        """The warnings since the last call (each once)."""
        out, self._warnings = self._warnings, []
        return out

    def summary(self) -> dict[str, object]:
        """For the call's report: the share of frames drawn at each size, and the changes."""
        total = sum(self.frames_at.values())
        return {
            "frames_at": {
                f"{size:g}": round(n / total, 4) for size, n in sorted(self.frames_at.items(), reverse=True)
            }
            if total
            else {},
            "changes": self.changes,
            "smallest": min(self.frames_at) if self.frames_at else 1.0,
        }
