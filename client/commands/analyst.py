"""Make FUs and expressions for browser parties: the analysis service a server's operator runs.

  lipsynch analyst --server ws://HOST:8765/ws --room R --token T

A browser party cannot run the phoneme analysis, so it asks the relay for
an analyst (its hello says "fu:analyst"). This command joins room R as an
analyst (it does not take one of the room's two places), and for each
party the relay pairs it with (up to --max-parties at once) decodes that
party's Opus audio, runs the same streaming analysis a Python participant
runs on its own voice, and sends the party's FU and expression events,
stamped in the party's media time, to the party's peer. Its connections
load their analysis before they join, so a party is served from its first
word, and one that ends is replaced; it runs until Ctrl-C.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys

from lipsynch.common.errors import InvalidSpec


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--server", required=True, metavar="URL", help="the relay, e.g. ws://127.0.0.1:8765/ws"
    )
    parser.add_argument("--room", required=True, help="the room whose browser parties to serve")
    parser.add_argument(
        "--token",
        default=os.environ.get("LIPSYNCH_TOKEN"),
        help="the room's token (default: $LIPSYNCH_TOKEN)",
    )
    parser.add_argument(
        "--max-parties",
        type=int,
        default=2,
        metavar="N",
        help="serve at most N parties at once (default 2: both parties of a room)",
    )


def run(args: argparse.Namespace) -> int:
    from lipsynch.client.analysis.process import start_analysis
    from lipsynch.client.analyst_service.service import AnalystService

    if not args.token:
        raise InvalidSpec("no token: pass --token or set LIPSYNCH_TOKEN ('lipsynch token ROOM' mints one)")
    if args.max_parties < 1:
        raise InvalidSpec(f"--max-parties must be at least 1, got {args.max_parties}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s", stream=sys.stderr)

    def say(state: str) -> None:
        print(f"analyst: {state}", file=sys.stderr, flush=True)

    service = AnalystService(
        args.server,
        args.room,
        args.token,
        analysis=start_analysis,
        max_parties=args.max_parties,
        on_state=say,
    )

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        await service.run(stop)

    asyncio.run(main())
    say(f"stopped after serving {service.served_total} parties")
    return 0
