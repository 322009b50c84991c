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


class RateLimiter:
    """Two `TokenBucket`s in one, frames and bytes, charged together in one call per frame."""

    __slots__ = ("rate", "burst", "byte_rate", "byte_burst", "tokens", "byte_tokens", "stamp")

    def __init__(self, rate: float, burst: float, byte_rate: float, byte_burst: float, now: float) -> None:
        self.rate, self.burst, self.byte_rate, self.byte_burst = rate, burst, byte_rate, byte_burst
        self.tokens, self.byte_tokens, self.stamp = burst, byte_burst, now

    def take(self, size: int, now: float) -> Verdict:
        elapsed = now - self.stamp
        if elapsed > 0:
            self.tokens = min(self.burst, self.tokens + elapsed * self.rate)
            self.byte_tokens = min(self.byte_burst, self.byte_tokens + elapsed * self.byte_rate)
            self.stamp = now
        self.tokens -= 1.0
        self.byte_tokens -= size
        if self.tokens >= 0.0 and self.byte_tokens >= 0.0:
            return Verdict.ALLOW
        if self.tokens < -self.burst or self.byte_tokens < -self.byte_burst:
            return Verdict.CLOSE
        return Verdict.DROP
