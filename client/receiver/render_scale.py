"""`RenderScale`: how large to draw the face so that drawing keeps up with the frame rate.

On a CPU rasteriser a frame's drawing time is mostly its pixels. When
frames take nearly a whole slot (two parties drawing on two cores), the
display would show two slots of three; drawing the face at 0.8 or 0.64 of
each side (0.5 at worst) and stretching it (`face.reduced`) keeps every slot, and lips
that move ten times a second need the slots more than the last pixel of
sharpness. Video calls adapt the same way: resolution first, frame rate
last.

The rule: step down a size when the smoothed drawing time passes
`DOWN_SHARE` of a slot; step back up when the time predicted at the larger
size (today's time times the ratio of the areas, an overestimate, since
part of a frame's cost does not scale with its pixels) is under
`UP_SHARE` of a slot. After a change the rule waits `HOLD` seconds, and
`HOLD_UP` before growing again after a step down, doubled each time a
larger size had to be given up again within `HOLD_UP`, so that a machine
at the edge does not swing between two sizes.

Pure: the caller passes how long each frame took to draw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: The sizes the face is drawn at, as shares of each side of the frame.
SIZES = (1.0, 0.8, 0.64, 0.5)
DOWN_SHARE = 0.8
UP_SHARE = 0.6
HOLD = 1.0  # seconds after a change before the next one
HOLD_UP = 4.0  # seconds after a step down before growing again; doubled each time growing failed
MAX_HOLD_UP = 32.0
SMOOTHING = 0.15  # weight of the newest frame in the smoothed drawing time


@dataclass
class RenderScale:
    """The drawing size for one display running at `fps`."""

    fps: float
    level: int = 0  # index into SIZES
    draw_time: float | None = None  # seconds a frame takes to draw at this size, smoothed
    changes: int = 0
    frames_at: dict[float, int] = field(default_factory=dict)  # frames drawn at each size
    _since_change: float = 0.0  # seconds of frames since the last change
    _stepped_down: bool = False
    _hold_up: float = HOLD_UP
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
        self._since_change += max(self.period, t)  # a frame stands for at least its slot
        self.draw_time = t if self.draw_time is None else self.draw_time + SMOOTHING * (t - self.draw_time)
        if self._since_change < HOLD:
            return None
        if self.draw_time > DOWN_SHARE * self.period and self.level + 1 < len(SIZES):
            return self._change(self.level + 1)
        if self.level > 0 and (not self._stepped_down or self._since_change >= self._hold_up):
            grown = (SIZES[self.level - 1] / self.scale) ** 2
            if self.draw_time * grown < UP_SHARE * self.period:
                return self._change(self.level - 1)
        return None

    def _change(self, level: int) -> float:
        assert self.draw_time is not None
        before = self.draw_time
        ratio = (SIZES[level] / self.scale) ** 2
        if level > self.level and not self._stepped_down and self._since_change < HOLD_UP:
            self._hold_up = min(MAX_HOLD_UP, 2 * self._hold_up)  # it grew and could not keep up: wait longer
        self._stepped_down = level > self.level
        self.level = level
        self.draw_time = before * ratio  # the estimate at the new size, until frames say better
        self._since_change = 0.0
        self.changes += 1
        if self._stepped_down:
            self._warnings.append(
                f"drawing the face at {self.scale:.0%} size to keep {self.fps:.0f} frames a second "
                f"(frames took {1000 * before:.0f} ms of a {1000 * self.period:.0f} ms slot)"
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
