"""A token bucket per connection: bursts pass, a sustained flood is dropped, then cut off."""

from __future__ import annotations

import enum


class Verdict(enum.Enum):
    ALLOW = "allow"
    #: Over the rate: drop this message, keep the connection.
    DROP = "drop"
    #: Over the rate by more than a whole burst of dropped traffic: close the connection.
    CLOSE = "close"


class TokenBucket:
    """`rate` units per second refill up to `burst`. Dropped traffic still costs (as debt).

    A well-behaved sender that bursts (a network stall flushing) loses a few
    messages at most; a flooder runs into debt below ``-burst`` and is closed.
    The clock is whatever `now` the caller passes (seconds, monotonic).
    """

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate = rate
        self.burst = burst
        self.tokens = burst
        self.stamp = now

    def take(self, cost: float, now: float) -> Verdict:
        elapsed = now - self.stamp
        if elapsed > 0:
            self.tokens = min(self.burst, self.tokens + elapsed * self.rate)
            self.stamp = now
        if self.tokens >= cost:
            self.tokens -= cost
            return Verdict.ALLOW
        self.tokens -= cost
        return Verdict.CLOSE if self.tokens < -self.burst else Verdict.DROP
