"""The jitter buffer: a pure, synchronous class between the network and the audio output.

Packets go in with `add(packet, arrival)`; the audio output takes one frame
every frame period with `pop(now)` (a pull design, as an audio device
callback works). Every decision is a function of the times passed in, so a
simulation, a real-time call and a test drive the very same object.

How it decides, in terms of the *transit* of a packet, ``arrival -
media_time`` (the sender's clock offset plus the network delay):

- **Base.** The smallest transit over the last `base_window` seconds is
  the fastest path; a packet's *jitter* is its transit above the base at
  its arrival. Drift shows as a slowly moving base (1 ms per second at
  1000 ppm); a short sliding minimum follows it within a few milliseconds,
  and jitter samples, taken against the base of their own time, stay
  comparable over the longer `window`.
- **Target delay.** How far behind the base playout runs: the `quantile`
  (99 %) of the jitter over the last `window` seconds, the worst second of
  arrivals left out (`jitter`: a one-off stall is not jitter), or, once it
  is over, the spell of seconds of jitter around it (a network that was
  busy for a while and is not now), plus `margin`, never
  below `min_delay` (the scheduler's look-ahead raises it through that),
  never above `max_delay`. It rises at once and falls by at most `decay`
  seconds per second (10 ms/s), so the noise of a quantile estimate does
  not turn into skips and stalls; more than `fast_above` (60 ms) above what
  the jitter now asks for, or more than a frame above the floor it comes
  down to, it falls at `fast_decay` (100 ms/s), so that one
  burst (a stalled sender, a busy network) is forgotten in seconds. Until
  `warmup` packets have been seen it is at least `initial_delay`: a handful
  of packets says little about the jitter to come.
- **Playout start.** The first frame plays once ``now`` reaches its base
  arrival time plus the target delay. A start on hold (`hold_start`: the
  peer's face is being built) waits until `release_start`, or at most the
  hold's limit past that moment, and plays from the first packet; the
  target starts at the delay the wait left and falls from there as any
  target falls (below), so the frames it costs are skipped one in ten, not
  one in two. A hold asked for once playout has started does nothing.
- **Keeping the delay on target.** The *current delay* is ``now -
  (next media time + base)``. Above ``target + 1.25 frame`` one frame is
  skipped (at most one every `skip_spacing` frames; more than
  `catch_up_frames` above the target, every second frame, so the delay
  a stall left behind is gone within a second or two), below ``target -
  frame / 4`` one stall frame is inserted (at most one every
  `stretch_spacing` frames, so growing the delay by 100 ms does not freeze
  the sound for 100 ms); the band is 1.5 frames wide, more than the
  one-frame step, so the control never oscillates. This is what absorbs
  +-1000 ppm of drift (one frame every 20 s) and changes of the target.
  A delay coming down (catching up, or a target falling fast) would stop
  at the band's upper edge, a frame above where a delay that grew stops:
  for `lowering` seconds after such a skip the upper edge is ``target +
  0.75 frame``, so it comes down to the target (a frame above the lower
  edge still: no oscillation), and a stretch ends that at once.
- **Missing packets.** When the awaited packet is not there at its turn but
  a later one is, it is lost or later than the target allows: the frame is
  concealed (the decoder's PLC) and the packet, if it comes, is dropped as
  late. When playout is already more than a frame behind for the missing
  one (after an outage), the gap is not concealed frame by frame: playout
  jumps to the first packet there is, and media time with it. When nothing
  at all is buffered the output *stalls*: a frame of concealment is played
  but media time does not advance (an underrun).

Frames of kind ``stall`` hold the media time; ``audio`` and ``concealed``
advance it by one frame. The audio clock reads that off the frames.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from lipsynch.common.errors import InvalidInput

FrameKind = Literal["audio", "concealed", "stall"]


@dataclass(frozen=True)
class AudioPacket:
    """One Opus packet as sent: its sequence number and the media time of its first sample."""

    seq: int
    media_time: float
    payload: bytes


@dataclass(frozen=True)
class PlayoutFrame:
    """What the audio output plays for one frame period.

    `payload` None means conceal (decoder PLC). `media_time` is the media
    time of the frame's first sample; for a ``stall`` it is the media time
    held during the frame.
    """

    kind: FrameKind
    seq: int
    media_time: float
    payload: bytes | None
    underrun: bool = False  # a stall because nothing at all was buffered

    @property
    def advances(self) -> bool:
        return self.kind != "stall"


@dataclass
class JitterStats:
    received: int = 0
    played: int = 0
    concealed: int = 0
    underruns: int = 0
    stretched: int = 0
    skipped: int = 0
    late_drops: int = 0
    duplicates: int = 0
    overflow_drops: int = 0
    gap_jumps: int = 0
    #: how long the start was held past its time (`JitterBuffer.hold_start`), and whether the hold ran out
    start_held: float = 0.0
    hold_expired: bool = False
    target_delay: float = 0.0
    current_delay: float = 0.0
    jitter: float = 0.0


class JitterBuffer:
    """Reorders Opus packets and hands the audio output one frame per period."""

    def __init__(
        self,
        frame_duration: float = 0.02,
        *,
        min_delay: float = 0.0,
        max_delay: float = 0.5,
        quantile: float = 0.99,
        margin: float = 0.005,
        window: float = 8.0,
        base_window: float = 2.0,
        decay: float = 0.01,
        fast_decay: float = 0.1,
        fast_above: float = 0.06,
        initial_delay: float = 0.08,
        warmup: int = 50,
        skip_spacing: int = 10,
        stretch_spacing: int = 3,
        catch_up_frames: int = 4,
        lowering: float = 2.0,
    ) -> None:
        if not frame_duration > 0:
            raise InvalidInput(f"frame duration must be positive, got {frame_duration}")
        if not 0.0 <= min_delay <= max_delay:
            raise InvalidInput(f"need 0 <= min_delay <= max_delay, got {min_delay}, {max_delay}")
        if not 0.0 < quantile <= 1.0:
            raise InvalidInput(f"quantile must be within (0, 1], got {quantile}")
        self.frame_duration = frame_duration
        self.max_delay = max_delay
        self.quantile = quantile
        self.margin = margin
        self.window = window
        self.base_window = base_window
        self.skip_spacing = skip_spacing
        self.catch_up_frames = catch_up_frames
        self.lowering = lowering
        self._lowering_until = -np.inf  # after a skip, until then: skip down to the target
        self._falling = False  # the target is coming down at `fast_decay`
        self.stretch_spacing = stretch_spacing
        self._since_stretch = stretch_spacing
        self.decay = decay
        self.fast_decay = fast_decay
        self.fast_above = fast_above
        self.initial_delay = initial_delay
        self.warmup = warmup
        self._target: float | None = None
        self._last_pop: float | None = None
        self._min_delay = min_delay
        self._packets: dict[int, AudioPacket] = {}
        self._transits: deque[tuple[float, float]] = deque()  # (arrival, transit), base_window
        self._jitters: deque[tuple[float, float]] = deque()  # (arrival, transit - base), window
        self._target_cache: tuple[int, float] | None = None
        self._changes = 0
        self._base = 0.0
        self._next_seq: int | None = None
        self._next_media = 0.0
        self._since_skip = skip_spacing
        self._capacity = max(8, int(round(4 * max_delay / frame_duration)))
        self._hold: float | None = None  # the longest a held start waits past its time
        self._held_from: float | None = None
        self.stats = JitterStats()

    # -- configuration -----------------------------------------------------------

    @property
    def min_delay(self) -> float:
        return self._min_delay

    @min_delay.setter
    def min_delay(self, value: float) -> None:
        """The floor of the target delay (the scheduler's look-ahead sets it)."""
        self._min_delay = min(max(0.0, value), self.max_delay)

    @property
    def started(self) -> bool:
        return self._next_seq is not None

    @property
    def held(self) -> bool:
        """A hold is on (`hold_start`) and playout has not started."""
        return self._hold is not None and not self.started

    def hold_start(self, limit: float) -> None:
        """Do not start playout before `release_start`, nor more than `limit` seconds after it
        would have started; once playout has started, nothing."""
        if not limit >= 0.0:
            raise InvalidInput(f"a hold's limit must be >= 0, got {limit}")
        if not self.started:
            self._hold = limit

    def release_start(self) -> None:
        """End the hold: playout starts at its time (now, if that has passed)."""
        self._hold = None

    @property
    def depth(self) -> int:
        """Packets waiting."""
        return len(self._packets)

    # -- input -------------------------------------------------------------------

    def add(self, packet: AudioPacket, arrival: float) -> None:
        """A packet arrived at receiver time `arrival`."""
        self.stats.received += 1
        if self._next_seq is not None and packet.seq < self._next_seq:
            self.stats.late_drops += 1
            self._observe(packet, arrival)
            return
        if packet.seq in self._packets:
            self.stats.duplicates += 1
            return
        self._observe(packet, arrival)
        self._packets[packet.seq] = packet
        if len(self._packets) > self._capacity:
            oldest = min(self._packets)
            del self._packets[oldest]
            self.stats.overflow_drops += 1

    def _observe(self, packet: AudioPacket, arrival: float) -> None:
        transit = arrival - packet.media_time
        self._transits.append((arrival, transit))
        while self._transits[0][0] < arrival - self.base_window:
            self._transits.popleft()
        self._base = min(t for _, t in self._transits)
        self._jitters.append((arrival, transit - self._base))
        while self._jitters[0][0] < arrival - self.window:
            self._jitters.popleft()
        self._changes += 1

    # -- delay estimates ---------------------------------------------------------

    @property
    def base_transit(self) -> float:
        """The fastest recent transit (sender clock offset + smallest network delay)."""
        return self._base

    @property
    def jitter(self) -> float:
        """The `quantile` of the transit above the base over the window, its worst spell left out.

        One stall (a sender that froze, a network that held packets and then
        burst) lands in one second of arrivals: left out, it costs the packets
        it delayed once, instead of raising the delay of every packet after it
        for the whole window. Stalls that recur fall in two seconds or more
        and are covered. A spell of jitter that lasted seconds is left out
        the same way once it is over (`_worst_spell`), so the delay it asked
        for is given back a second after it ends, not when the window has
        forgotten it.
        """
        if self._target_cache is None or self._target_cache[0] != self._changes:
            value = 0.0
            if self._jitters:
                arrivals = np.fromiter((a for a, _ in self._jitters), dtype=float)
                values = np.fromiter((j for _, j in self._jitters), dtype=float)
                rest = values[~self._worst_spell(np.floor(arrivals), values)]
                if rest.size >= 10:
                    values = rest
                value = float(np.quantile(values, self.quantile))
            self._target_cache = (self._changes, value)
        return self._target_cache[1]

    def _worst_spell(self, seconds: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Which samples to leave out: the second of the worst one, or the spell around it, once over.

        The spell is the run of consecutive seconds around the worst one whose
        median jitter is at least half that second's, with the seconds it
        began and ended in. It is left out once a whole second outside it
        has passed, if even its calmest second's median stands above the
        `quantile` of the rest: a spell of jitter, not the tail of the usual
        one. Otherwise only the worst second is, over or not (one stall is
        not jitter).
        """
        worst = seconds[int(np.argmax(values))]
        alone: np.ndarray = seconds == worst
        if seconds[-1] < worst + 2:  # not a whole second since it: it may go on
            return alone
        medians = self._medians(seconds, values)
        half = medians[float(worst)] / 2
        lo = hi = float(worst)
        while medians.get(lo - 1, -1.0) >= half:
            lo -= 1
        while medians.get(hi + 1, -1.0) >= half:
            hi += 1
        if seconds[-1] < hi + 2:
            return alone
        calmest = min(medians[s] for s in medians if lo <= s <= hi)
        spell: np.ndarray = (seconds >= lo - 1) & (seconds <= hi + 1)  # and the seconds it began and ended in
        if np.count_nonzero(~spell) < 10:
            return alone
        if float(np.quantile(values[~spell], self.quantile)) >= calmest:
            return alone
        return spell

    @staticmethod
    def _medians(seconds: np.ndarray, values: np.ndarray) -> dict[float, float]:
        """Each second's median, as ``np.quantile(..., 0.5)`` gives it, in one sort (not one a second)."""
        order = np.lexsort((values, seconds))
        ordered, by_second = values[order], seconds[order]
        starts = np.concatenate(([0], np.flatnonzero(by_second[1:] != by_second[:-1]) + 1))
        counts = np.diff(np.append(starts, by_second.size))
        low, high = ordered[starts + (counts - 1) // 2], ordered[starts + counts // 2]
        middle = high - (high - low) * 0.5  # numpy's interpolation at 0.5: the one value when they are one
        return dict(zip(by_second[starts].tolist(), middle.tolist(), strict=True))

    def _raw_target(self) -> float:
        floor = self._min_delay
        if self.stats.received < self.warmup:
            floor = max(floor, self.initial_delay)
        return min(max(floor, self.jitter + self.margin), self.max_delay)

    @property
    def target_delay(self) -> float:
        """The delay behind the base that playout aims for (see the module doc)."""
        return self._raw_target() if self._target is None else self._target

    def _update_target(self, now: float) -> float:
        raw = self._raw_target()
        self._falling = False
        if self._target is None or raw >= self._target or self._last_pop is None:
            self._target = raw
        else:
            # The floor is the scheduler's look-ahead, smoothed already: when it is what the target
            # comes down to, a frame's fall is followed as fast as a fall from far above.
            excess = self._target - raw
            on_floor = raw == self._min_delay and excess > self.frame_duration
            self._falling = excess > self.fast_above or on_floor
            rate = self.fast_decay if self._falling else self.decay
            self._target = max(raw, self._target - rate * max(0.0, now - self._last_pop))
        self._last_pop = now
        return self._target

    # -- output ------------------------------------------------------------------

    def pop(self, now: float) -> PlayoutFrame | None:
        """The frame to play in the period starting at `now`; None before playout starts."""
        target = self._update_target(now)
        self.stats.target_delay = target
        self.stats.jitter = self.jitter
        if self._next_seq is None:
            if not self._packets:
                return None
            first = self._packets[min(self._packets)]
            if now < first.media_time + self.base_transit + target:
                return None
            if self._hold is not None:
                if self._held_from is None:
                    self._held_from = now
                if now < self._held_from + self._hold - 1e-9:
                    return None
                self._hold = None
                self.stats.hold_expired = True
            if self._held_from is not None:
                # The wait raised the delay: the target starts there and falls as a target falls,
                # so the few frames it costs are spread (one in ten) instead of every other one.
                self.stats.start_held = now - self._held_from
                target = max(target, now - (first.media_time + self.base_transit))
                self._target = target
            self._next_seq = first.seq
            self._next_media = first.media_time
        return self._next_frame(now, target)

    def _next_frame(self, now: float, target: float) -> PlayoutFrame:
        assert self._next_seq is not None
        fd = self.frame_duration
        seq = self._next_seq
        expected = self._packets[seq].media_time if seq in self._packets else self._next_media
        delay = now - (expected + self.base_transit)
        self.stats.current_delay = delay
        self._since_skip += 1
        self._since_stretch += 1
        if not self._packets:
            self.stats.underruns += 1
            return PlayoutFrame("stall", seq, self._next_media, None, underrun=True)
        if seq not in self._packets and delay > target + fd:
            # Late for a packet that is not here while later ones wait: a gap the sender went on
            # through (an outage, a burst of losses). Go straight to the first packet there is.
            seq = min(self._packets)
            self._next_seq = seq
            self._next_media = self._packets[seq].media_time
            delay = now - (self._next_media + self.base_transit)
            self.stats.gap_jumps += 1
        if delay < target - fd / 4 and self._since_stretch >= self.stretch_spacing:
            self._since_stretch = 0
            self._lowering_until = -np.inf
            self.stats.stretched += 1
            return PlayoutFrame("stall", seq, self._next_media, None)
        spacing = 2 if delay > target + self.catch_up_frames * fd else self.skip_spacing
        edge = 0.75 * fd if now < self._lowering_until else 1.25 * fd
        if delay > target + edge and self._since_skip >= spacing and seq + 1 in self._packets:
            self._packets.pop(seq, None)
            self.stats.skipped += 1
            self._since_skip = 0
            if self._falling or spacing == 2:
                self._lowering_until = now + self.lowering
            seq += 1
            self._next_seq = seq
        packet = self._packets.pop(seq, None)
        self._next_seq = seq + 1
        if packet is None:
            self.stats.concealed += 1
            media = self._next_media
            self._next_media = media + fd
            return PlayoutFrame("concealed", seq, media, None)
        self.stats.played += 1
        self._next_media = packet.media_time + fd
        return PlayoutFrame("audio", seq, packet.media_time, packet.payload)
