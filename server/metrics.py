"""The relay's counters and its relay-latency histogram, rendered as Prometheus text.

Plain dictionaries, no client library: the server image installs nothing
beyond numpy, msgpack and websockets. Everything here is synchronous and
cheap enough to call once per relayed frame.
"""

from __future__ import annotations

import bisect
from collections import Counter
from dataclasses import dataclass, field

#: Relay-latency bucket upper bounds, seconds (server receive -> written to the peer's socket).
LATENCY_BUCKETS: tuple[float, ...] = (
    0.00001,
    0.000025,
    0.00005,
    0.0001,
    0.00025,
    0.0005,
    0.001,
    0.0025,
    0.005,
    0.01,
    0.025,
    0.05,
    0.1,
    0.25,
    1.0,
)


@dataclass
class Histogram:
    bounds: tuple[float, ...] = LATENCY_BUCKETS
    counts: list[int] = field(default_factory=list)
    total: float = 0.0
    count: int = 0

    def __post_init__(self) -> None:
        self.counts = [0] * (len(self.bounds) + 1)

    def observe(self, value: float) -> None:
        self.counts[bisect.bisect_left(self.bounds, value)] += 1
        self.total += value
        self.count += 1

    def quantile(self, q: float) -> float:
        """The upper bound of the bucket holding quantile `q` (inf past the last bucket)."""
        if not self.count:
            return 0.0
        rank = q * self.count
        seen = 0
        for bound, n in zip(self.bounds + (float("inf"),), self.counts, strict=True):
            seen += n
            if seen >= rank:
                return bound
        return float("inf")


@dataclass
class RelayMetrics:
    """What `/metrics` reports. Labels are message types, drop reasons and error kinds."""

    connections_total: int = 0
    connections_open: int = 0
    parties_joined: int = 0
    rooms_open: int = 0
    calls_total: int = 0
    messages_in: Counter[str] = field(default_factory=Counter)
    bytes_in: Counter[str] = field(default_factory=Counter)
    messages_out: Counter[str] = field(default_factory=Counter)
    bytes_out: Counter[str] = field(default_factory=Counter)
    #: (message type, reason) -> count: "queue_full", "rate_limited", "no_peer".
    drops: Counter[tuple[str, str]] = field(default_factory=Counter)
    #: error kind -> count: "malformed", "bad_token", "room_full", "hello_timeout", ...
    errors: Counter[str] = field(default_factory=Counter)
    relay_latency: Histogram = field(default_factory=Histogram)

    def drop(self, kind: str, reason: str, n: int = 1) -> None:
        self.drops[(kind, reason)] += n

    def render(self) -> str:
        """The Prometheus text exposition format, version 0.0.4."""
        out: list[str] = []

        def metric(name: str, kind: str, help_text: str, samples: list[tuple[str, float]]) -> None:
            out.append(f"# HELP lipsynch_{name} {help_text}")
            out.append(f"# TYPE lipsynch_{name} {kind}")
            for labels, value in samples:
                out.append(f"lipsynch_{name}{labels} {_number(value)}")

        metric(
            "connections_total", "counter", "Websocket connections accepted.", [("", self.connections_total)]
        )
        metric("connections_open", "gauge", "Websocket connections open now.", [("", self.connections_open)])
        metric("parties_joined", "gauge", "Parties in a room now.", [("", self.parties_joined)])
        metric("rooms_open", "gauge", "Rooms with at least one party.", [("", self.rooms_open)])
        metric("calls_total", "counter", "Rooms that reached two parties.", [("", self.calls_total)])
        metric(
            "messages_received_total",
            "counter",
            "Frames received, by message type.",
            _by("type", self.messages_in),
        )
        metric(
            "bytes_received_total", "counter", "Bytes received, by message type.", _by("type", self.bytes_in)
        )
        metric(
            "messages_sent_total",
            "counter",
            "Frames written to receivers, by message type.",
            _by("type", self.messages_out),
        )
        metric(
            "bytes_sent_total",
            "counter",
            "Bytes written to receivers, by message type.",
            _by("type", self.bytes_out),
        )
        metric(
            "drops_total",
            "counter",
            "Frames not relayed, by message type and reason.",
            [(f'{{type="{k}",reason="{r}"}}', n) for (k, r), n in sorted(self.drops.items())],
        )
        metric(
            "errors_total",
            "counter",
            "Connections refused or closed for a fault, by kind.",
            _by("kind", self.errors),
        )
        hist = self.relay_latency
        name = "relay_latency_seconds"
        out.append(f"# HELP lipsynch_{name} Server receive to written to the peer's socket.")
        out.append(f"# TYPE lipsynch_{name} histogram")
        cumulative = 0
        for bound, n in zip(hist.bounds, hist.counts, strict=False):
            cumulative += n
            out.append(f'lipsynch_{name}_bucket{{le="{bound:g}"}} {cumulative}')
        out.append(f'lipsynch_{name}_bucket{{le="+Inf"}} {hist.count}')
        out.append(f"lipsynch_{name}_sum {_number(hist.total)}")
        out.append(f"lipsynch_{name}_count {hist.count}")
        return "\n".join(out) + "\n"


def _by(label: str, counter: Counter[str]) -> list[tuple[str, float]]:
    return [(f'{{{label}="{key}"}}', value) for key, value in sorted(counter.items())]


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))
