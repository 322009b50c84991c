"""Write golden vectors of the receiving semantics, for the web participant's tests.

  lipsynch golden --out golden.json

Runs the Python implementation (wire codec, FU stream decoder, eqs. 1-4,
the max rule, jitter buffer, audio clock, look-ahead scheduler) on seeded
inputs and writes inputs and outputs as JSON. The browser test replays the
inputs in the page's JavaScript modules and requires the same outputs: one
definition of the semantics, in Python.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lipsynch.common.errors import InvalidSpec


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, required=True, metavar="FILE.json", help="where to write the vectors"
    )
    parser.add_argument("--seed", type=int, default=12, help="seed of the generated inputs (default 12)")


def run(args: argparse.Namespace) -> int:
    from lipsynch.client.measurement.golden import write_golden

    if args.out.exists() and args.out.is_dir():
        raise InvalidSpec(f"--out {args.out} is a folder: give a file name, e.g. {args.out / 'golden.json'}")
    try:
        counts = write_golden(args.out, args.seed)
    except OSError as exc:
        raise InvalidSpec(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(f"golden vectors (seed {args.seed}) -> {args.out}", file=sys.stderr)
    for what, n in counts.items():
        print(f"  {what:<16} {n:>6}")
    return 0
