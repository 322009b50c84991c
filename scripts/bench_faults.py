"""Faults a call survives, measured: one call per fault on the receiver's link, and what it cost.

    .venv/bin/python scripts/bench_faults.py [--only none,stall-0.5,drop] [--json PATH] [--out DIR]

Each row is a call on 127.0.0.1 (`lipsynch.client.measurement.fault_call`):
a relay, party A a `lipsynch call` process sending the five LibriVox clips
joined (24.7 s) and probing every packet, party B in this process recording
its view to an MP4, B's link through the fault proxy. The fault comes 6 s
into A's speech (the proxy's clock starts at A's first packet):

- **none**: no fault (the figures are taken around 6 s: the baseline);
- **stall-0.5**, **stall-3**: the link frozen both ways for 0.5 s, 3 s;
- **jitter-60**, **jitter-150**: for 6 s every segment delayed by a draw
  uniform in [0, 60 ms], [0, 150 ms], bytes kept in order;
- **cap-32k**: for 6 s both directions capped at 32 kbit/s (A probes every
  25th packet in this row, as a call does: a probe after every packet alone
  costs about 40 kbit/s, more than the audio);
- **drop**: both sockets of B's connection closed; B reconnects at once;
- **drop-1s**: the same, and new connections refused for 1 s (the network
  down for a second): B reconnects after its backoff;
- made to the processes for real (`client.measurement.process_faults`),
  the link left alone: **kill-analysis** (A's analysis process killed with
  SIGKILL: it is started again), **kill-render** (B's render process
  killed: started again, recording to ``call.1.mp4``), **starve-2s** (B's
  call and render processes stopped for 2 s, SIGSTOP then SIGCONT: a
  frozen machine), **kill-party** (A killed with SIGKILL: how long until B
  is told, "told s"). For these the fault is over when it is made (a kill)
  or when the processes continue, so "face s" counts the restart;
- made to a relay cluster for real (`client.measurement.cluster_faults`: a
  redis-server of the row's own, two relays sharing rooms through it, A on
  relay 1, B on relay 2): **redis-restart** (Redis stopped and started again
  at once, empty), **redis-gone-10s** (stopped, started 10 s later),
  **relay-kill** (relay 1 killed with SIGKILL; A, given both URLs, comes back
  through relay 2). Counted from when Redis answered again (for the kill:
  when B was told A had joined again, "back s" after the kill); "1013" is
  A's refusals as a party whose relay is not answering.

In every row a bystander, a party alone in another room on each relay of
the call (`client.measurement.bystander`), is let in before the call and
stays until it ends: "other room" is what reached it, anything but its
welcome (the target: nothing, whatever the fault).

Per row: the longest gap in the sound and the media never played (lost,
skipped), packets played twice, underruns; when the face follows the voice
again after the link is back (the mouth's pixels in the MP4 against its
audio's envelope, in 1 s windows), when the FUs are heard on time again;
mouth-to-ear p50 before, during and 5 s after the fault, and when it
settled within 20 ms of its level before. The targets (the project's issue
"Faults a call survives, measured"): the face follows the voice within 1 s
of the link coming back, mouth-to-ear within 20 ms of its level before
within 5 s, a stall of 0.5 s costs at most 0.5 s of sound.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_call import join_clips  # noqa: E402
from targets import NoFigure, Target, evaluate, number, table  # noqa: E402

FAULT_AT = 6.0
#: name -> (faults as text, A's probe interval)
ROWS: dict[str, tuple[str, int]] = {
    "none": ("", 1),
    "stall-0.5": (f"stall@{FAULT_AT}+0.5", 1),
    "stall-3": (f"stall@{FAULT_AT}+3", 1),
    "jitter-60": (f"jitter@{FAULT_AT}+6=0.06", 1),
    "jitter-150": (f"jitter@{FAULT_AT}+6=0.15", 1),
    "cap-32k": (f"cap@{FAULT_AT}+6=32000", 25),
    "drop": (f"drop@{FAULT_AT}", 1),
    "drop-1s": (f"drop@{FAULT_AT}+1", 1),
    "kill-analysis": (f"kill-analysis@{FAULT_AT}", 1),
    "kill-render": (f"kill-render@{FAULT_AT}", 1),
    "starve-2s": (f"starve@{FAULT_AT}+2", 1),
    "kill-party": (f"kill-party@{FAULT_AT}", 1),
}
#: The rows whose faults are made to processes (`process_faults`), not by the proxy.
PROCESS_ROWS = ("kill-analysis", "kill-render", "starve-2s", "kill-party")
#: The rows made to a relay cluster (`cluster_faults`, whose rows these names are).
CLUSTER_ROWS = ("redis-restart", "redis-gone-10s", "relay-kill")
for _name in CLUSTER_ROWS:
    ROWS[_name] = ("", 1)

COLUMNS: list[tuple[str, str]] = [
    ("back s", "back_after_s"),
    ("gap ms", "longest_gap_ms"),
    ("lost ms", "media_lost_ms"),
    ("face s", "face_follows_after_s"),
    ("FUs s", "fus_on_time_after_s"),
    ("m2e before", "m2e_p50_before_ms"),
    ("during", "m2e_p50_during_ms"),
    ("5 s after", "m2e_p50_after5_ms"),
    ("settled s", "m2e_settled_after_s"),
    ("underruns", "underruns"),
    ("late FU %", "late_fu_pct"),
    ("twice", "played_twice"),
    ("reconn", "reconnects"),
    ("told s", "peer_told_after_s"),
    ("corr before", "mouth_corr_before"),
    ("after", "mouth_corr_after"),
    ("other room", "reached_another_room"),
    ("1013", "a_refused_1013"),
    ("load", "load_before"),
]


def _cell(text: str, width: int, column: int) -> str:
    return f"{text:>{width}}" if column else f"{text:<{width}}"


def row_table(rows: dict[str, dict[str, Any]]) -> str:
    head = ["fault", *(name for name, _ in COLUMNS)]
    cells = []
    for name, figures in rows.items():
        if "error" in figures:
            cells.append([name, f"error: {figures['error']}"] + [""] * (len(COLUMNS) - 1))
            print(f"bench_faults: {name}: {figures['error']}", file=sys.stderr)
            continue
        shown = dict(figures, late_fu_pct=100 * figures["late_fu_share"])
        cells.append([name, *(number(shown.get(key)) for _, key in COLUMNS)])
    widths = [max(len(str(c[i])) for c in [head, *cells]) for i in range(len(head))]
    lines = [
        "  ".join(_cell(c, w, i) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
        for r in [head, *cells]
    ]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def _fig(row: str, key: str) -> Callable[[Any], Any]:
    def figure(data: Any) -> Any:
        got = data["rows"].get(row)
        if got is None:
            raise NoFigure(f"the {row} row was not run")
        if "error" in got:
            raise NoFigure(got["error"])
        value = got[key]
        return (float("inf"), "never") if value is None and key == "face_follows_after_s" else value

    return figure


def _m2e_back(row: str) -> Callable[[Any], Any]:
    def figure(data: Any) -> Any:
        after, before = _fig(row, "m2e_p50_after5_ms")(data), _fig(row, "m2e_p50_before_ms")(data)
        if after is None or before is None:
            raise NoFigure("no probes in one of the windows")
        return after - before

    return figure


def targets(names: list[str]) -> list[Target]:
    out: list[Target] = []
    for name in names:
        out.append(Target(f"{name}: frames in another room", _fig(name, "reached_another_room"), "==", 0))
        if name == "none":
            continue
        if name == "kill-party":  # A is gone: nothing to follow, the peer must be told
            out.append(Target(f"{name}: the peer is told", _fig(name, "peer_told_after_s"), "<=", 5, "s"))
            continue
        out.append(
            Target(f"{name}: face follows the voice after", _fig(name, "face_follows_after_s"), "<=", 1, "s")
        )
        out.append(Target(f"{name}: |m2e 5 s after - before|", _m2e_back(name), "|x| <=", 20, "ms"))
        if name == "stall-0.5":
            out.append(
                Target(f"{name}: longest gap in the sound", _fig(name, "longest_gap_ms"), "<=", 500, "ms")
            )
            out.append(Target(f"{name}: sound never played", _fig(name, "media_lost_ms"), "<=", 500, "ms"))
    return out


def run_row(name: str, audio: Path, out: Path, seed: int) -> dict[str, Any]:
    # the call's packages load when a row runs: `scripts/bench.py` reads this script's targets only
    from lipsynch.client.measurement.fault_call import FaultCallOptions, fault_figures, run_fault_call
    from lipsynch.client.measurement.fault_proxy import FaultPlan, parse_faults
    from lipsynch.client.measurement.process_faults import parse_process_faults

    def say(line: str) -> None:
        print(f"bench_faults: {name}: {line}", file=sys.stderr, flush=True)

    if name in CLUSTER_ROWS:
        from lipsynch.client.measurement.cluster_faults import run_row as run_cluster_row

        return run_cluster_row(name, audio, out / name, say)
    faults, probe_every = ROWS[name]
    process = name in PROCESS_ROWS
    plan = parse_faults([faults], seed=seed) if faults and not process else FaultPlan(seed=seed)
    options = FaultCallOptions(
        audio,
        out / name,
        plan,
        nominal=(FAULT_AT, FAULT_AT),
        probe_every=probe_every,
        process_faults=parse_process_faults(faults) if process else (),
    )
    call = asyncio.run(run_fault_call(options, say))
    figures = fault_figures(call)
    figures["faults"] = faults
    figures["probe_every"] = probe_every
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--only", metavar="ROWS", help=f"comma-separated, of: {', '.join(ROWS)}")
    parser.add_argument("--json", metavar="PATH", help="write every row's figures here")
    parser.add_argument("--out", type=Path, metavar="DIR", help="keep each call's MP4 and latency.json here")
    parser.add_argument("--seed", type=int, default=1, help="the seed of the jitter draws (default 1)")
    args = parser.parse_args(argv)
    names = [n.strip() for n in (args.only or ",".join(ROWS)).split(",") if n.strip()]
    unknown = [n for n in names if n not in ROWS]
    if unknown or not names:
        parser.error(f"unknown row {unknown[0]!r}; rows: {', '.join(ROWS)}" if unknown else "--only: no rows")
    rows: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        out = args.out or Path(tmp)
        audio = join_clips(Path(tmp) / "joined.wav")
        for name in names:
            load = os.getloadavg()[0]
            try:
                rows[name] = run_row(name, audio, out, args.seed)
            except Exception as exc:  # one failed call leaves the others' figures
                rows[name] = {"error": f"{type(exc).__name__}: {exc}"}
            rows[name]["load_before"] = round(load, 2)  # the machine's 1-minute load as the row began
            print(f"bench_faults: {name}: done", file=sys.stderr, flush=True)
    data = {"fault_at_s": FAULT_AT, "seed": args.seed, "rows": rows}
    print(row_table(rows))
    print()
    print(table([evaluate("faults", t, data) for t in targets(names)]))
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
