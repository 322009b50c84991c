"""The headless loopback call on the bundled recording: the project's main job.

  lipsynch demo [--out out/demo]

sends a 6-second LibriVox clip (public domain; see client/data/README.md)
through a relay on 127.0.0.1 from party A to party B, records B's view to
OUT/call.mp4 and writes OUT/latency.json, OUT/latency.png and
OUT/bitrate.json, then prints the latency, AV sync and bitrate figures.
Same as 'lipsynch loopback --headless --audio CLIP --out OUT'.
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

DEMO_CLIP = "sense_and_sensibility_01_austen_64kb-0920.wav"


def demo_clip() -> Path:
    return Path(str(resources.files("lipsynch.client.data").joinpath(DEMO_CLIP)))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        metavar="DIR",
        help="where the results go (default out/demo)",
    )
    parser.add_argument(
        "--audio",
        type=Path,
        default=None,
        metavar="FILE",
        help="another recording instead of the bundled clip",
    )


def run(args: argparse.Namespace) -> int:
    from .registry import command_parser

    audio = args.audio or demo_clip()
    print(f"demo: loopback call on {audio.name}, results in {args.out}/", file=sys.stderr, flush=True)
    loopback, parser = command_parser("loopback")  # the loopback's own defaults, whatever they become
    return int(loopback.run(parser.parse_args(["--audio", str(audio), "--out", str(args.out), "--headless"])))
