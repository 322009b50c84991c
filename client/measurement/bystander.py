"""`Bystander`: a party alone in a room of its own on a relay, which must receive nothing of a call.

The fault benchmark runs one beside every call (`fault_call`): whatever a
fault does to the call's relays, links and processes, nothing of the call
may reach another room. Anything it receives but its welcome counts.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from lipsynch.common import wire


@dataclass
class Bystander:
    """A party alone in `room` on the relay at `url`: what reaches it but its welcome came from elsewhere."""

    url: str
    room: str
    token: str
    received: list[str] = field(default_factory=list)
    welcomed: bool = False

    async def run(self) -> None:
        try:
            async with connect(self.url, open_timeout=10) as ws:
                await ws.send(wire.encode(wire.Hello(self.room, self.token, "bystander")))
                prober = asyncio.create_task(self._probe(ws))
                try:
                    async for data in ws:
                        if isinstance(data, str):
                            self.received.append("text")
                            continue
                        msg = wire.parse(data)
                        if isinstance(msg, wire.Welcome) and not self.welcomed:
                            self.welcomed = True
                        else:
                            self.received.append(msg.TYPE)
                finally:
                    prober.cancel()
        except (ConnectionClosed, OSError):
            pass  # its relay was killed, or the call is over

    async def _probe(self, ws: Any) -> None:
        """A probe now and then: it keeps the connection from idling out, and must reach nobody."""
        with contextlib.suppress(ConnectionClosed):
            for i in range(1_000_000):
                await asyncio.sleep(2.0)
                await ws.send(wire.encode(wire.Ping(i, {"tx": time.time()})))


def bystander_figures(bystanders: list[Bystander]) -> dict[str, Any]:
    """What reached the bystanders (None when none was let in: nothing was measured)."""
    welcomed = sum(b.welcomed for b in bystanders)
    return {
        "reached_another_room": sum(len(b.received) for b in bystanders) if welcomed else None,
        "reached_types": sorted({t for b in bystanders for t in b.received}),
        "bystanders_welcomed": welcomed,
    }
