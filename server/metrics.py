"""The relay's counters and its relay-latency histogram, rendered as Prometheus text.

Plain dictionaries, no client library: the server image installs nothing
beyond numpy, msgpack and websockets. Everything here is synchronous and
cheap enough to call once per relayed frame.
"""

from __future__ import annotations

import bisect
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from .cluster.protocol import RedisLink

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
class ClusterMetrics:
    """What a node of a cluster adds: traffic through Redis, its latencies, the link's state."""

    enabled: bool = False
    link: RedisLink = field(default_factory=RedisLink)
    #: direction ("out", "in") -> records / bytes of relayed frames and joins and leaves.
    messages: Counter[str] = field(default_factory=Counter)
    bytes: Counter[str] = field(default_factory=Counter)
    publishes: int = 0
    #: Records from another node addressed to a party that is not the sender's peer in its room.
    misaddressed: int = 0
    nodes_lost: int = 0
    #: A PING's round trip, each heartbeat.
    roundtrip: Histogram = field(default_factory=Histogram)
    #: One pipelined PUBLISH of a batch, until Redis answered.
    publish: Histogram = field(default_factory=Histogram)
    #: The sender node's receive to this node's receive, by the two nodes' wall clocks.
    transit: Histogram = field(default_factory=Histogram)
    clock: Callable[[], float] = time.monotonic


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
    cluster: ClusterMetrics = field(default_factory=ClusterMetrics)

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
        histogram(out, "relay_latency_seconds", "Server receive to written to the peer's socket.",
                  self.relay_latency)  # fmt: skip
        if self.cluster.enabled:
            self._render_cluster(metric, out)
        return "\n".join(out) + "\n"

    def _render_cluster(self, metric: Callable[[str, str, str, list[tuple[str, float]]], None],
                        out: list[str]) -> None:  # fmt: skip
        c = self.cluster
        metric("redis_connected", "gauge", "1 while Redis answers this node.", [("", float(c.link.up))])
        metric("redis_outages_total", "counter", "Times Redis stopped answering.", [("", c.link.outages)])
        metric("redis_outage_seconds_total", "counter", "Seconds without Redis, the current outage included.",
               [("", c.link.outage_total(c.clock()))])  # fmt: skip
        metric("cross_node_messages_total", "counter",
               "Frames, joins and leaves to (out) or from (in) other nodes, through Redis.",
               _by("direction", c.messages))  # fmt: skip
        metric("cross_node_bytes_total", "counter", "Bytes of frames to or from other nodes.",
               _by("direction", c.bytes))  # fmt: skip
        metric("redis_publishes_total", "counter", "PUBLISH commands (one per batch and node).",
               [("", c.publishes)])  # fmt: skip
        metric("cross_node_misaddressed_total", "counter",
               "Records from other nodes not for the sender's peer in its room (dropped).",
               [("", c.misaddressed)])  # fmt: skip
        metric("cluster_nodes_lost_total", "counter", "Peer nodes that stopped beating.",
               [("", c.nodes_lost)])  # fmt: skip
        histogram(out, "redis_roundtrip_seconds", "A PING to Redis and back, each heartbeat.", c.roundtrip)
        histogram(out, "redis_publish_seconds", "One pipelined PUBLISH of a batch until Redis answered.",
                  c.publish)  # fmt: skip
        histogram(
            out,
            "cross_node_transit_seconds",
            "The sender's node receiving a frame to this node receiving it (wall clocks).",
            c.transit,
        )


def histogram(out: list[str], name: str, help_text: str, hist: Histogram) -> None:
    out.append(f"# HELP lipsynch_{name} {help_text}")
    out.append(f"# TYPE lipsynch_{name} histogram")
    cumulative = 0
    for bound, n in zip(hist.bounds, hist.counts, strict=False):
        cumulative += n
        out.append(f'lipsynch_{name}_bucket{{le="{bound:g}"}} {cumulative}')
    out.append(f'lipsynch_{name}_bucket{{le="+Inf"}} {hist.count}')
    out.append(f"lipsynch_{name}_sum {_number(hist.total)}")
    out.append(f"lipsynch_{name}_count {hist.count}")


def _by(label: str, counter: Counter[str]) -> list[tuple[str, float]]:
    return [(f'{{{label}="{key}"}}', value) for key, value in sorted(counter.items())]


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))
