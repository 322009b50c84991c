"""The fault proxy: its schedule on numbers alone, then bytes through a real socket on 127.0.0.1."""

from __future__ import annotations

import asyncio
import random

import pytest

from lipsynch.client.measurement.fault_proxy import (
    Cap,
    Delay,
    Drop,
    FaultPlan,
    FaultProxy,
    Jitter,
    LinkSchedule,
    Stall,
    parse_fault,
    parse_faults,
)
from lipsynch.common.errors import InvalidSpec


def releases(schedule: LinkSchedule, arrivals: list[float], size: int = 100) -> list[float]:
    return [schedule.release(t, size) for t in arrivals]


def test_no_faults_release_every_segment_when_it_arrives() -> None:
    schedule = FaultPlan().schedule("down")
    arrivals = [0.0, 0.02, 0.04, 1.5]
    assert releases(schedule, arrivals) == arrivals


def test_a_delay_applies_within_its_window_only() -> None:
    schedule = FaultPlan((Delay(1.0, 1.0, 0.05),)).schedule("down")
    assert releases(schedule, [0.5, 1.0, 1.5]) == pytest.approx([0.5, 1.05, 1.55])
    assert schedule.release(2.5, 100) == 2.5


def test_a_stall_holds_everything_until_its_end_then_lets_it_go_in_order() -> None:
    schedule = FaultPlan((Stall(1.0, 0.5),)).schedule("up")
    arrivals = [0.9, 1.0, 1.2, 1.49, 1.5, 1.6]
    assert releases(schedule, arrivals) == [0.9, 1.5, 1.5, 1.5, 1.5, 1.6]


def test_a_stall_catches_what_a_delay_would_release_inside_it() -> None:
    schedule = FaultPlan((Delay(0.0, 10.0, 0.1), Stall(1.0, 0.5))).schedule("down")
    assert schedule.release(0.85, 10) == pytest.approx(0.95)
    assert schedule.release(0.95, 10) == 1.5  # would have left at 1.05, inside the stall


def test_a_stall_in_one_direction_leaves_the_other_alone() -> None:
    plan = FaultPlan((Stall(1.0, 0.5, "down"),))
    assert plan.schedule("up").release(1.2, 10) == 1.2
    assert plan.schedule("down").release(1.2, 10) == 1.5


def test_jitter_is_seeded_bounded_and_keeps_the_order() -> None:
    plan = FaultPlan((Jitter(0.0, 10.0, 0.06),), seed=3)
    arrivals = [k * 0.02 for k in range(200)]
    out = releases(plan.schedule("down"), arrivals)
    assert out == releases(plan.schedule("down"), arrivals)  # the same seed, the same schedule
    assert out != releases(FaultPlan(plan.faults, seed=4).schedule("down"), arrivals)
    assert out != releases(plan.schedule("down", connection=1), arrivals)  # each connection its own
    assert all(b >= a for a, b in zip(out, out[1:], strict=False))  # in order, as on TCP
    extra = [r - a for a, r in zip(arrivals, out, strict=True)]
    assert min(extra) >= 0.0 and max(extra) <= 0.06 + 1e-9
    assert statistics_spread(extra) > 0.01  # it does vary


def statistics_spread(values: list[float]) -> float:
    return max(values) - min(values)


def test_jitter_draws_are_uniform_in_its_range() -> None:
    schedule = LinkSchedule([Jitter(0.0, 1e6, 0.1)], random.Random(1))
    # arrivals far apart, so the order rule never holds one back
    extra = [schedule.release(k * 1.0, 1) - k * 1.0 for k in range(2000)]
    assert 0.045 < sum(extra) / len(extra) < 0.055


def test_a_bandwidth_cap_serialises_segments_at_its_rate() -> None:
    schedule = FaultPlan((Cap(0.0, 100.0, 8000.0),)).schedule("down")  # 1000 bytes a second
    assert schedule.release(0.0, 100) == pytest.approx(0.1)
    assert schedule.release(0.0, 100) == pytest.approx(0.2)  # behind the first
    assert schedule.release(1.0, 500) == pytest.approx(1.5)  # the link was free again


def test_a_capped_link_falls_behind_a_stream_above_its_rate_and_recovers_after_the_window() -> None:
    schedule = FaultPlan((Cap(1.0, 2.0, 32000.0),)).schedule("down")
    arrivals = [k * 0.02 for k in range(300)]  # 6 s of 100-byte messages: 40 kbit/s
    out = releases(schedule, arrivals)
    lag = [r - a for a, r in zip(arrivals, out, strict=True)]
    assert max(lag[:50]) == 0.0  # before the cap
    assert max(lag) > 0.3  # 2 s at 40 kbit/s through 32 kbit/s: about 0.4 s behind at the worst
    assert lag[-1] == 0.0  # caught up once the cap is over


def test_a_stream_segments_in_mss_pieces() -> None:
    schedule = FaultPlan(segment=1000).schedule("down")
    assert schedule.segments(0.0, 2500) == [(0.0, 1000), (0.0, 1000), (0.0, 500)]


def test_a_stall_during_a_cap_releases_at_the_caps_rate_after_it() -> None:
    schedule = FaultPlan((Cap(0.0, 10.0, 8000.0), Stall(1.0, 1.0))).schedule("down")
    out = [schedule.release(1.2, 100) for _ in range(3)]
    assert out == pytest.approx([2.1, 2.2, 2.3])


def test_drops_close_the_connections_open_at_them_and_refuse_for_a_while() -> None:
    plan = FaultPlan((Drop(6.0, 1.0), Drop(12.0)))
    assert plan.next_drop(0.0) == 6.0
    assert plan.next_drop(-3.0) == 6.0  # accepted before the plan's clock started
    assert plan.next_drop(6.5) == 12.0  # a connection made after the first drop meets the second
    assert plan.next_drop(12.0) is None
    assert not plan.refuses(5.9) and plan.refuses(6.0) and plan.refuses(6.9) and not plan.refuses(7.0)
    assert plan.start == 6.0 and plan.end == 12.0


def test_the_plans_window_and_shift() -> None:
    plan = FaultPlan((Stall(6.0, 3.0), Jitter(2.0, 1.0, 0.1)))
    assert (plan.start, plan.end) == (2.0, 9.0)
    assert FaultPlan().start is None
    schedule = FaultPlan((Stall(1.0, 1.0),)).schedule("down")
    assert schedule.release(1.5, 1) == 2.0
    schedule.shift(10.0)  # the clock restarted 10 s later: the held segment was released at -8
    assert schedule.release(0.0, 1) == 0.0


def test_faults_parse_from_text() -> None:
    assert parse_fault("stall@6+0.5") == Stall(6.0, 0.5)
    assert parse_fault("jitter@6+6=0.06") == Jitter(6.0, 6.0, 0.06)
    assert parse_fault("cap@6+6=32000/down") == Cap(6.0, 6.0, 32000.0, "down")
    assert parse_fault("delay@0+inf=0.05") == Delay(0.0, float("inf"), 0.05)
    assert parse_fault("drop@6") == Drop(6.0)
    assert parse_fault("drop@6+1.5") == Drop(6.0, 1.5)
    assert parse_faults(["stall@1+1,drop@4"], seed=2) == FaultPlan((Stall(1.0, 1.0), Drop(4.0)), 2)
    for bad in ("stall@6", "jitter@1+1", "cap@1+1=0", "nothing@1+1", "stall@-1+1", "drop@1=3", "stall@1+0"):
        with pytest.raises(InvalidSpec):
            parse_fault(bad)


# -- through real sockets --------------------------------------------------------------------------


async def echo_server() -> tuple[asyncio.Server, int]:
    async def echo(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while data := await reader.read(4096):
                writer.write(data)
                await writer.drain()
        except ConnectionError:
            pass
        finally:
            writer.close()

    server = await asyncio.start_server(echo, "127.0.0.1", 0)
    return server, int(server.sockets[0].getsockname()[1])


async def read_exactly(reader: asyncio.StreamReader, n: int, timeout: float = 10.0) -> bytes:
    return await asyncio.wait_for(reader.readexactly(n), timeout)


async def test_bytes_pass_both_ways_untouched_a_stall_holds_them_and_a_drop_closes_the_connection() -> None:
    server, port = await echo_server()
    plan = FaultPlan((Stall(0.3, 0.4, "up"), Drop(1.5)))
    async with server, FaultProxy(("127.0.0.1", port), plan) as proxy:
        reader, writer = await asyncio.open_connection("127.0.0.1", proxy.port)
        payload = bytes(range(256)) * 40  # several segments
        writer.write(payload)
        assert await read_exactly(reader, len(payload)) == payload
        while proxy.elapsed() < 0.35:  # into the stall
            await asyncio.sleep(0.01)
        sent = proxy.elapsed()
        writer.write(b"held")
        assert await read_exactly(reader, 4) == b"held"
        if sent < 0.7:  # sent within the stall (a busy machine may have slept past it)
            assert proxy.elapsed() >= 0.7
        # the drop: the connection is closed from the proxy's side, at 1.5 s on the plan's clock
        try:
            rest = await asyncio.wait_for(reader.read(), 10.0)
        except ConnectionResetError:
            rest = b""
        assert rest == b"" and proxy.elapsed() >= 1.5
        assert proxy.stats.dropped_at and proxy.stats.dropped_at[0] >= 1.5
        writer.close()
        # a new connection after the drop passes
        reader2, writer2 = await asyncio.open_connection("127.0.0.1", proxy.port)
        writer2.write(b"again")
        assert await read_exactly(reader2, 5) == b"again"
        writer2.close()
        assert proxy.stats.connections == 2
        assert proxy.stats.accepted_after(1.5) is not None
        assert proxy.stats.bytes["up"] == proxy.stats.bytes["down"] == len(payload) + 9
