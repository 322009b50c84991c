"""Faults of a relay cluster, made for real in a cross-relay call, and what each cost the receiver.

    .venv/bin/python scripts/bench_cluster_faults.py [--only none,redis-restart] [--json PATH] [--out DIR]

Each row is a call on 127.0.0.1 (`lipsynch.client.measurement.cluster_faults`):
a redis-server of its own and two relays sharing rooms through it, party A
(a `lipsynch call` process sending the five LibriVox clips joined, 24.7 s,
probing every packet) on relay 1, party B (recording its view to an MP4)
on relay 2. The fault comes 6 s into A's speech:

- **none**: no fault (the baseline, figures around 6 s);
- **redis-restart**: Redis stopped and started again at once, empty;
- **redis-gone-10s**: Redis stopped, started again 10 s later;
- **relay-kill**: relay 1 killed with SIGKILL; A, given both URLs, comes
  back through relay 2.

The columns are those of `scripts/bench_faults.py`, counted from when Redis
answered again (for the kill: when B was told A had joined again, "back s"
after the kill), plus "other room": what reached a party alone in another
room on either relay (must be 0), and A's 1013 refusals.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_call import join_clips  # noqa: E402
from targets import number  # noqa: E402

COLUMNS: list[tuple[str, str]] = [
    ("back s", "back_after_s"),
    ("gap ms", "longest_gap_ms"),
    ("lost ms", "media_lost_ms"),
    ("face s", "face_follows_after_s"),
    ("FUs s", "fus_on_time_after_s"),
    ("FU late before", "fu_late_p50_before_ms"),
    ("after", "fu_late_p50_after_ms"),
    ("m2e before", "m2e_p50_before_ms"),
    ("5 s after", "m2e_p50_after5_ms"),
    ("underruns", "underruns"),
    ("late FU %", "late_fu_pct"),
    ("twice", "played_twice"),
    ("corr before", "mouth_corr_before"),
    ("after", "mouth_corr_after"),
    ("other room", "reached_another_room"),
    ("1013", "a_refused_1013"),
    ("ended by", "ended_by"),
    ("load", "load_before"),
]


def row_table(rows: dict[str, dict[str, Any]]) -> str:
    head = ["fault", *(name for name, _ in COLUMNS)]
    cells = []
    for name, figures in rows.items():
        if "error" in figures:
            cells.append([name, f"error: {figures['error']}"] + [""] * (len(COLUMNS) - 1))
            continue
        shown = dict(figures, late_fu_pct=100 * figures["late_fu_share"])
        cells.append(
            [name, *(str(v) if isinstance(v := shown.get(k), str) else number(v) for _, k in COLUMNS)]
        )
    widths = [max(len(str(c[i])) for c in [head, *cells]) for i in range(len(head))]
    lines = [
        "  ".join(f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in enumerate(zip(r, widths, strict=True)))
        for r in [head, *cells]
    ]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from lipsynch.client.measurement.cluster_faults import ROWS, run_row

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--only", metavar="ROWS", help=f"comma-separated, of: {', '.join(ROWS)}")
    parser.add_argument("--json", metavar="PATH", help="write every row's figures here")
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="keep each call's MP4, logs and latency.json here"
    )
    args = parser.parse_args(argv)
    names = [n.strip() for n in (args.only or ",".join(ROWS)).split(",") if n.strip()]
    unknown = [n for n in names if n not in ROWS]
    if unknown or not names:
        parser.error(f"unknown row {unknown[0]!r}; rows: {', '.join(ROWS)}" if unknown else "--only: no rows")
    rows: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-cluster-faults-") as tmp:
        out = args.out or Path(tmp)
        audio = join_clips(Path(tmp) / "joined.wav")
        for name in names:

            def say(line: str, name: str = name) -> None:
                print(f"bench_cluster_faults: {name}: {line}", file=sys.stderr, flush=True)

            load = os.getloadavg()[0]
            try:
                rows[name] = run_row(name, audio, out / name, say)
            except Exception as exc:  # one failed call leaves the others' figures
                rows[name] = {"error": f"{type(exc).__name__}: {exc}"}
                say(rows[name]["error"])
            rows[name]["load_before"] = round(load, 2)
            say("done")
    print(row_table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows}, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
