"""The jitter buffer under scripted arrivals: no sockets, no sleeps, times passed in."""

from __future__ import annotations

import numpy as np
import pytest

from lipsynch.client.media.jitter import AudioPacket, JitterBuffer, PlayoutFrame
from lipsynch.common.errors import InvalidInput

F = 0.02


def packet(seq: int) -> AudioPacket:
    return AudioPacket(seq, seq * F, bytes([seq % 256]))


class Driver:
    """Delivers arrivals in time order and pops once per frame period, from time 0."""

    def __init__(self, buffer: JitterBuffer, arrivals: list[tuple[float, AudioPacket]]) -> None:
        self.buffer = buffer
        self.arrivals = sorted(arrivals, key=lambda a: a[0])
        self.i = 0
        self.k = 0
        self.frames: list[PlayoutFrame] = []

    def run_until(self, until: float) -> list[PlayoutFrame]:
        out: list[PlayoutFrame] = []
        while self.k < int(round(until / F)):
            now = self.k * F
            while self.i < len(self.arrivals) and self.arrivals[self.i][0] < now:
                self.buffer.add(self.arrivals[self.i][1], self.arrivals[self.i][0])
                self.i += 1
            frame = self.buffer.pop(now)
            if frame is not None:
                out.append(frame)
            self.k += 1
        self.frames += out
        return out


def run(buffer: JitterBuffer, arrivals: list[tuple[float, AudioPacket]], until: float) -> list[PlayoutFrame]:
    return Driver(buffer, arrivals).run_until(until)


def test_steady_stream_plays_every_packet_in_order_after_the_target_delay() -> None:
    jb = JitterBuffer(F, min_delay=0.06, initial_delay=0.0)
    assert jb.pop(0.0) is None
    frames = run(jb, [(k * F + F + 0.01, packet(k)) for k in range(50)], until=0.1 + 50 * F)
    assert [f.kind for f in frames] == ["audio"] * 50
    assert [f.seq for f in frames] == list(range(50))
    assert jb.stats.underruns == 0 and jb.stats.concealed == 0
    # packet 0 arrives at 0.03 (its base); with a 0.06 s target the first pop that may play is at 0.1
    assert jb.stats.played == 50 and jb.stats.target_delay == pytest.approx(0.06)
    assert jb.stats.current_delay == pytest.approx(0.1 - 0.03)


def test_reordered_packets_are_put_back_in_order() -> None:
    order = [0, 2, 1, 3, 5, 4, 7, 6, 8, 9]
    arrivals = [(0.03 + i * F, packet(seq)) for i, seq in enumerate(order)]
    jb = JitterBuffer(F, min_delay=0.06, initial_delay=0.0)
    frames = run(jb, arrivals, until=0.6)
    assert [f.seq for f in frames if f.kind == "audio"] == list(range(10))
    assert jb.stats.concealed == 0


def test_duplicates_are_ignored_and_late_packets_dropped() -> None:
    jb = JitterBuffer(F, min_delay=0.04, initial_delay=0.0)
    arrivals = [(k * F + 0.021, packet(k)) for k in range(20) if k != 5]
    arrivals.append((0.09, packet(3)))  # duplicate of 3, after the original
    arrivals.append((0.6, packet(5)))  # far too late: 5 was concealed long before
    frames = run(jb, arrivals, until=0.4 + 20 * F)
    kinds = {f.seq: f.kind for f in frames if f.kind != "stall"}
    assert kinds[5] == "concealed"
    assert jb.stats.duplicates == 1
    assert jb.stats.late_drops == 1
    assert [s for s, k in sorted(kinds.items()) if k == "audio"] == [s for s in range(20) if s != 5]


def test_a_lost_packet_is_concealed_and_media_time_keeps_going() -> None:
    jb = JitterBuffer(F, min_delay=0.04, initial_delay=0.0)
    arrivals = [(k * F + 0.021, packet(k)) for k in range(30) if k not in (10, 11)]
    frames = run(jb, arrivals, until=0.08 + 30 * F)
    played = [f for f in frames if f.advances]
    assert [f.seq for f in played] == list(range(30))
    assert {f.seq for f in played if f.kind == "concealed"} == {10, 11}
    assert all(f.payload is None for f in played if f.kind == "concealed")
    assert np.allclose(np.diff([f.media_time for f in played]), F)


def test_an_outage_stalls_media_time_and_counts_underruns() -> None:
    jb = JitterBuffer(F, min_delay=0.04, initial_delay=0.0)
    arrivals = [(k * F + 0.021, packet(k)) for k in range(10)]
    arrivals += [(0.6 + (k - 10) * F, packet(k)) for k in range(10, 20)]  # a 0.4 s hole, then all of it
    frames = run(jb, arrivals, until=0.6 + 11 * F)
    stalls = [f for f in frames if f.underrun]
    assert jb.stats.underruns == len(stalls) > 5
    assert all(f.seq == 10 and f.media_time == pytest.approx(10 * F) for f in stalls)
    assert [f.seq for f in frames if f.kind == "audio"] == list(range(20))  # nothing lost, only late


def test_target_delay_follows_the_measured_jitter() -> None:
    rng = np.random.default_rng(1)
    targets = {}
    for jitter in (0.0, 0.03, 0.09):
        jb = JitterBuffer(F)  # starts at its initial 0.08 s and comes down to what it measures
        extra = rng.exponential(jitter / np.log(20), 600) if jitter else np.zeros(600)
        run(jb, [(k * F + F + 0.02 + e, packet(k)) for k, e in enumerate(extra)], until=12.0)
        targets[jitter] = jb.target_delay
        assert jb.stats.underruns == 0
    assert targets[0.0] < 0.01
    assert targets[0.0] < targets[0.03] < targets[0.09] < 0.25


def test_min_delay_raises_the_target_and_the_playout_follows() -> None:
    jb = JitterBuffer(F, initial_delay=0.0)
    drive = Driver(jb, [(k * F + F + 0.01, packet(k)) for k in range(200)])
    drive.run_until(1.0)
    assert jb.stats.current_delay < 0.03
    jb.min_delay = 0.2
    drive.run_until(4.0 + 0.25)
    assert jb.stats.stretched >= 8  # about 0.2 s of stall frames to grow the delay
    assert abs(jb.stats.current_delay - 0.2) <= F
    assert jb.stats.underruns == 0
    assert [f.seq for f in drive.frames if f.kind == "audio"] == list(range(200))


@pytest.mark.parametrize("ppm", [1000.0, -1000.0])
def test_clock_drift_neither_grows_the_buffer_nor_runs_it_dry(ppm: float) -> None:
    seconds = 60.0
    n = int(seconds / F)
    drift = 1 + ppm * 1e-6
    rng = np.random.default_rng(7)
    extra = rng.exponential(0.03 / np.log(20), n)
    arrivals = sorted(((k + 1) * F / drift + 0.02 + extra[k], packet(k)) for k in range(n))
    jb = JitterBuffer(F)
    depths: list[int] = []
    out: list[PlayoutFrame] = []
    i = 0
    for k in range(int((seconds - 1) / F)):
        now = k * F
        while i < len(arrivals) and arrivals[i][0] < now:
            jb.add(arrivals[i][1], arrivals[i][0])
            i += 1
        frame = jb.pop(now)
        if frame is not None:
            out.append(frame)
        depths.append(jb.depth)
    assert jb.stats.underruns == 0
    assert max(depths[len(depths) // 2 :]) <= max(depths[: len(depths) // 2]) + 2  # bounded
    assert abs(jb.stats.current_delay - jb.target_delay) <= 1.5 * F
    expected = seconds * abs(ppm) * 1e-6 / F  # frames of drift to absorb: 3 in a minute
    if ppm > 0:
        assert expected - 1 <= jb.stats.skipped <= expected + 2
    else:
        assert expected - 1 <= jb.stats.stretched <= expected + 2


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InvalidInput):
        JitterBuffer(0.0)
    with pytest.raises(InvalidInput):
        JitterBuffer(F, min_delay=0.6, max_delay=0.5)
    with pytest.raises(InvalidInput):
        JitterBuffer(F, quantile=0.0)


def test_nothing_plays_before_the_first_packet() -> None:
    jb = JitterBuffer(F)
    assert jb.pop(0.0) is None and jb.pop(1.0) is None
    assert not jb.started and jb.stats.underruns == 0


def test_after_an_outage_with_a_gap_playout_jumps_to_the_first_packet_there_is() -> None:
    jb = JitterBuffer(F, min_delay=0.04, initial_delay=0.0)
    arrivals = [(k * F + 0.021, packet(k)) for k in range(10)]
    arrivals += [(k * F + 0.021, packet(k)) for k in range(60, 90)]  # 10-59 never come (1 s outage)
    frames = run(jb, arrivals, until=90 * F + 0.1)
    assert [f.seq for f in frames if f.kind == "audio"] == list(range(10)) + list(range(60, 90))
    assert jb.stats.gap_jumps == 1
    assert jb.stats.concealed == 0  # the 50 missing frames are not played as 1 s of concealment
    resumed = next(f for f in frames if f.seq == 60 and f.kind == "audio")
    assert resumed.media_time == pytest.approx(60 * F)
    assert jb.stats.underruns > 0 and jb.stats.late_drops == 0


def _stalled_arrivals(stalls: list[float], seconds: float = 40.0) -> list[tuple[float, AudioPacket]]:
    """Packets 10 ms after capture (+-2 ms), except that each stall holds 400 ms of them, then bursts."""
    rng = np.random.default_rng(3)
    arrivals = []
    for k in range(int(seconds / F)):
        at = (k + 1) * F + 0.01 + rng.uniform(0, 0.004)
        for start in stalls:
            if start <= k * F < start + 0.4:
                at = start + 0.41 + k * 1e-4
        arrivals.append((at, packet(k)))
    return arrivals


def test_one_stall_of_the_sender_does_not_raise_the_delay_of_the_rest_of_the_call() -> None:
    jb = JitterBuffer(F, min_delay=0.06, max_delay=0.4)
    drive = Driver(jb, _stalled_arrivals([10.0]))
    drive.run_until(9.9)
    before = jb.stats.current_delay
    drive.run_until(11.0)
    assert jb.stats.late_drops > 0  # the stalled audio came too late to play: lost once
    delays = []
    for t in np.arange(11.0, 39.0, 0.5):
        drive.run_until(float(t))
        delays.append(jb.stats.current_delay)
    assert max(delays) < before + 2 * F and jb.target_delay < 0.1
    played = [f.seq for f in drive.frames if f.kind == "audio"]
    assert played == sorted(played)


def test_stalls_that_recur_are_covered() -> None:
    jb = JitterBuffer(F, min_delay=0.06, max_delay=0.6)
    drive = Driver(jb, _stalled_arrivals([10.0, 12.5, 15.0, 17.5, 20.0, 22.5]))
    drive.run_until(21.0)
    assert jb.target_delay > 0.35  # a stall every 2.5 s is the network's jitter now
    late = jb.stats.late_drops
    drive.run_until(23.5)
    assert jb.stats.late_drops - late <= 4  # so the next one costs a few packets, not all 20


def test_a_held_start_waits_for_its_release_and_plays_everything() -> None:
    """The peer's face is being built: playout starts when it is released, from the first packet, and
    the delay the wait left is given back gently, a frame in ten at most, never two in a row."""
    jb = JitterBuffer(F, min_delay=0.06, initial_delay=0.0)
    jb.hold_start(1.0)
    assert jb.held
    drive = Driver(jb, [(k * F + F + 0.01, packet(k)) for k in range(550)])
    assert drive.run_until(0.5) == []  # due at 0.1, held
    jb.release_start()
    frames = drive.run_until(12.0)
    assert not jb.held and not jb.stats.hold_expired
    assert jb.stats.start_held == pytest.approx(0.4)
    assert frames[0].seq == 0 and frames[0].kind == "audio"
    played = [f.seq for f in frames if f.kind == "audio"]
    assert played == sorted(played) and len(played) + jb.stats.skipped == 550
    gaps = np.diff(played)
    assert gaps.max() == 2 and np.diff(np.nonzero(gaps == 2)[0]).min() >= 9  # spread out
    # what the 0.4 s wait left (down to the target's band) was given back, and the delay is on target
    assert 17 <= jb.stats.skipped <= 22
    assert jb.target_delay == pytest.approx(0.06, abs=0.01)


def test_a_hold_runs_out_at_its_limit_and_does_nothing_once_playing() -> None:
    jb = JitterBuffer(F, min_delay=0.06, initial_delay=0.0)
    jb.hold_start(0.3)
    drive = Driver(jb, [(k * F + F + 0.01, packet(k)) for k in range(100)])
    frames = drive.run_until(1.0)
    assert frames and jb.stats.hold_expired
    assert jb.stats.start_held == pytest.approx(0.3)  # due at 0.1, started at 0.4
    assert drive.frames[0].seq == 0
    jb.hold_start(5.0)  # mid-call: no effect
    assert not jb.held
    assert len([f for f in drive.run_until(1.5) if f.advances]) == 25
    with pytest.raises(InvalidInput):
        JitterBuffer(F).hold_start(-1.0)


def _spell_arrivals(amount: float, seconds: float = 30.0) -> list[tuple[float, AudioPacket]]:
    """Packets 10 ms after capture (+-2 ms), delayed by up to `amount` more from 6 to 12 s, in order
    (as over one connection)."""
    rng = np.random.default_rng(5)
    arrivals, last = [], 0.0
    for k in range(int(seconds / F)):
        at = (k + 1) * F + 0.01 + rng.uniform(0, 0.004)
        if 6.0 <= k * F < 12.0:
            at += rng.uniform(0, amount)
        last = max(last, at)
        arrivals.append((last, packet(k)))
    return arrivals


@pytest.mark.parametrize("amount", [0.06, 0.15])
def test_a_spell_of_jitter_is_given_back_within_seconds_of_its_end(amount: float) -> None:
    """The delay a spell of jitter asked for is back at its level before within 5 s of the spell's
    end (issue "Faults a call survives"), not when the 8 s window has forgotten it (8 s, then
    10 ms/s), and down at the target, not a frame above it at the band's edge."""
    jb = JitterBuffer(F, min_delay=0.02, max_delay=0.3)
    drive = Driver(jb, _spell_arrivals(amount))
    drive.run_until(5.9)
    before, target_before = jb.stats.current_delay, jb.target_delay
    drive.run_until(11.9)
    assert jb.target_delay > target_before + 0.6 * amount  # the spell was covered while it lasted
    drive.run_until(17.0)
    assert jb.target_delay == pytest.approx(target_before, abs=0.005)
    assert jb.stats.current_delay <= jb.target_delay + 0.75 * F
    assert abs(jb.stats.current_delay - before) <= F / 2
    skipped, stretched = jb.stats.skipped, jb.stats.stretched
    drive.run_until(30.0)
    assert jb.stats.skipped - skipped <= 1 and jb.stats.stretched - stretched <= 1  # it stays there
    assert jb.stats.late_drops == 0
    played = [f.seq for f in drive.frames if f.kind == "audio"]
    assert played == sorted(played)


def test_a_recurring_spell_is_not_given_back() -> None:
    """Jitter for a second every three is the network's: it stays covered between its spells."""
    rng = np.random.default_rng(9)
    arrivals, last = [], 0.0
    for k in range(int(30.0 / F)):
        at = (k + 1) * F + 0.01 + rng.uniform(0, 0.004)
        if k * F >= 6.0 and (k * F) % 3.0 < 1.0:
            at += rng.uniform(0, 0.1)
        last = max(last, at)
        arrivals.append((last, packet(k)))
    jb = JitterBuffer(F, min_delay=0.02, max_delay=0.3)
    drive = Driver(jb, arrivals)
    targets = []
    for t in np.arange(16.0, 30.0, 0.5):
        drive.run_until(float(t))
        targets.append(jb.target_delay)
    assert min(targets) > 0.08


def test_after_a_stall_the_output_catches_up_to_the_target() -> None:
    """The link held 0.5 s of packets and then delivered them at once: the frames the output
    stalled for are skipped, two frames in two at most, down to the target's band and no further."""
    rng = np.random.default_rng(3)
    arrivals = []
    for k in range(int(30.0 / F)):
        at = (k + 1) * F + 0.01 + rng.uniform(0, 0.004)
        arrivals.append((10.5 if 10.0 <= at < 10.5 else at, packet(k)))
    jb = JitterBuffer(F, min_delay=0.06, max_delay=0.4)
    drive = Driver(jb, arrivals)
    drive.run_until(9.9)
    drive.run_until(12.5)
    assert jb.stats.underruns >= 20 and jb.stats.skipped >= 20 and jb.stats.late_drops == 0
    assert jb.target_delay - F / 4 <= jb.stats.current_delay <= jb.target_delay + 0.75 * F
    stretched = jb.stats.stretched
    drive.run_until(30.0)
    assert jb.stats.stretched == stretched
