"""`DisplayPace`: which display slot to draw next, when drawing takes about as long as a frame lasts.

The display has a slot every 1/fps s. A frame drawn for slot k is posed for
the media time heard at that slot and, in a recording, written at its time
stamp whatever the moment it was ready. So a frame may be ready a little
after its slot (up to `slack`, half a slot by default): a recording loses
nothing by it, a window shows that frame at most half a slot late. The
drawing starts again as soon as the last frame is ready, aimed at the first
slot it can still make.

The rule before this one halved the rate (every second slot) once frames were
ready late on average: a renderer at 25-32 ms a frame, as two parties
drawing on two CPU cores are, fell to 15 frames a second although it could
draw 30 or nearly. Aiming each frame at the next slot it can make draws as
many frames as the machine allows, at most one per slot: 30 a second at
25 ms a frame, about 24 at 40 ms, 14 at 70 ms (tests/test_display_pace.py).

Starting each frame earlier than the estimate says, so that one slow frame
keeps its slot, was measured and not kept: in the duplex loopback on two
cores a third of a slot gained 1-2 fps but put the picture 33-60 ms behind
the sound in the MP4s (against 10-37 ms), because a pose posed early is that
of a media time extrapolated, and the clock may skip ahead meanwhile to shed
a stall's delay.

Pure: the caller passes its clock's readings and how long drawing took.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: The share of the nominal rate below which the display is called too slow (and back above).
SLOW_SHARE = 0.8
RECOVERED_SHARE = 0.95


@dataclass
class DisplayPace:
    """Slot choice and the too-slow warning for one display running at `fps`."""

    fps: float
    #: how long after its slot a frame may be ready (seconds); None: half a slot
    slack: float | None = None
    draw_estimate: float = 0.02  # seconds a frame takes to draw, smoothed
    #: slots each drawn frame stood for, smoothed over about a second (1.0: every slot drawn)
    slots_per_frame: float = 1.0
    lateness: float = 0.0  # seconds frames were ready after their slot, smoothed
    slow: bool = False
    slowdowns: int = 0  # times the display was found too slow
    _slots_seen: int = 0  # slots since the start or the last change of `slow`: judged after a second
    _warnings: list[str] = field(default_factory=list)

    @property
    def period(self) -> float:
        return 1.0 / self.fps

    @property
    def allowed_late(self) -> float:
        return self.period / 2 if self.slack is None else self.slack

    def start_at(self, slot_time: float) -> float:
        """When to start drawing for a slot at `slot_time`: in time for it, by the estimate."""
        return slot_time - self.draw_estimate

    def drawn(self, slot: int, began: float, ready: float, t0: float) -> int:
        """A frame for `slot` took [began, ready]: the next slot to draw (the ones between repeat it)."""
        self.draw_estimate = 0.8 * self.draw_estimate + 0.2 * max(0.0, ready - began)
        self.lateness = 0.8 * self.lateness + 0.2 * max(0.0, ready - (t0 + slot * self.period))
        # the first slot whose frame, started now, is ready no later than `allowed_late` after it
        earliest = (ready + self.draw_estimate - self.allowed_late - t0) * self.fps
        nxt = max(slot + 1, math.ceil(earliest - 1e-9))
        self._track(nxt - slot)
        return nxt

    def _track(self, slots: int) -> None:
        weight = min(1.0, max(self.slots_per_frame, 1.0) / self.fps)  # about a second of frames
        self.slots_per_frame += weight * (slots - self.slots_per_frame)
        shown_fps = self.fps / self.slots_per_frame
        self._slots_seen += slots
        if self._slots_seen < self.fps:
            return
        if not self.slow and shown_fps < SLOW_SHARE * self.fps:
            self.slow = True
            self.slowdowns += 1
            self._slots_seen = 0
            self._warnings.append(
                f"this machine draws the face too slowly ({1000 * self.draw_estimate:.0f} ms a frame, frames "
                f"{1000 * self.lateness:.0f} ms late on average): showing about {shown_fps:.0f} frames a "
                "second; the sound is unaffected"
            )
        elif self.slow and shown_fps >= RECOVERED_SHARE * self.fps:
            self.slow = False
            self._slots_seen = 0
            self._warnings.append(f"drawing keeps up again: showing {self.fps:.0f} frames a second")

    def warnings(self) -> list[str]:
        """The warnings since the last call (each once)."""
        out, self._warnings = self._warnings, []
        return out
