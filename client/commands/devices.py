"""List the audio devices PortAudio sees, with their input and output channels.

  lipsynch devices

`lipsynch call --device N` takes a device's number or name from this list.
"""

from __future__ import annotations

import argparse

from lipsynch.client.audio.sources import list_devices


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--inputs", action="store_true", help="only devices that can record")


def run(args: argparse.Namespace) -> int:
    devices = list_devices()
    if args.inputs:
        devices = [d for d in devices if d.get("max_input_channels", 0) > 0]
    if not devices:
        print(
            "no audio devices found"
            + (" that can record" if args.inputs else "")
            + " (a file works instead: lipsynch analyze FILE)"
        )
        return 1
    print(f"{'#':>3}  {'name':<40} {'in':>3} {'out':>4} {'rate':>7}")
    for d in devices:
        name = str(d.get("name", ""))[:40]
        print(
            f"{d.get('index', '?'):>3}  {name:<40} {d.get('max_input_channels', 0):>3} "
            f"{d.get('max_output_channels', 0):>4} {d.get('default_samplerate', 0):>7.0f}"
        )
    return 0
