"""Print the paper's key frames and in-betweens (eqs. 1-4) for a sequence of FUs.

  lipsynch keyframes --fps 30 --fus "n:0.100 AW:0.400 rest:0.200"

prints one JSON object per generated frame. --at 0.05,0.12 prints the
clock-driven pose at those media times instead; --table prints a readable
table. FU names are those of the paper's Tables 1 and 2 plus p b m h NG rest;
durations are in seconds.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping

from lipsynch.common.errors import InvalidSpec
from lipsynch.common.muscles import MOUTH_PARAMETERS
from lipsynch.common.timeline import Timeline, check_fps, parse_fu_spec, spans_from_durations


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fus",
        required=True,
        metavar="SPEC",
        help='FUs with durations in seconds, e.g. "n:0.100 AW:0.400 rest:0.200"',
    )
    parser.add_argument(
        "--fps", type=float, default=30.0, metavar="R", help="frame rate R of eq. 1 (default 30)"
    )
    parser.add_argument(
        "--at", metavar="T1,T2,...", help="print the clock-driven pose at these media times instead of frames"
    )
    parser.add_argument("--table", action="store_true", help="a readable table instead of JSON lines")


def parse_times(spec: str) -> list[float]:
    times = []
    for item in spec.split(","):
        item = item.strip()
        try:
            t = float(item)
        except ValueError:
            raise InvalidSpec(f"--at: {item!r} is not a time in seconds") from None
        if not math.isfinite(t) or t < 0:
            raise InvalidSpec(f"--at: {item!r} must be a time >= 0")
        times.append(t)
    return times


def _params(pose: Mapping[str, float]) -> dict[str, float]:
    return {name: round(pose[name], 6) for name in MOUTH_PARAMETERS}


def _table_header(first: list[str]) -> str:
    cols = first + [f"{p:>7}" for p in MOUTH_PARAMETERS]
    return "  ".join(cols)


def run(args: argparse.Namespace) -> int:
    fps = check_fps(args.fps)
    timeline = Timeline(spans_from_durations(parse_fu_spec(args.fus)), fps)
    rows: list[dict[str, object]] = []
    if args.at:
        for t in parse_times(args.at):
            index = timeline.index_at(t)
            fu = timeline.spans[index].fu if index is not None else "rest"
            rows.append({"t": round(t, 6), "fu": fu, "params": _params(timeline.pose_at(t))})
    else:
        for frame in timeline.frames():
            rows.append(
                {
                    "frame": frame.index,
                    "t": round(frame.t, 6),
                    "fu": frame.fu,
                    "kind": frame.kind,
                    "params": _params(frame.params),
                }
            )
    if not args.table:
        for row in rows:
            print(json.dumps(row))
        return 0
    lead = ["    t (s)", "fu  "] if args.at else ["frame", "    t (s)", "fu  ", "kind   "]
    print(_table_header(lead))
    for row in rows:
        params = row["params"]
        assert isinstance(params, dict)
        cells = [f"{row['t']:9.4f}", f"{row['fu']:<4}"]
        if not args.at:
            cells = [f"{row['frame']:5d}"] + cells + [f"{row['kind']:<7}"]
        cells += [f"{params[p]:7.3f}" for p in MOUTH_PARAMETERS]
        print("  ".join(cells))
    return 0
