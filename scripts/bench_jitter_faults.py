"""The receiving stack under the faults of `bench_faults.py`'s link rows, in simulated time.

    .venv/bin/python scripts/bench_jitter_faults.py [--seeds 1,2,3] [--json PATH]

`bench_faults.py` measures real calls, whose figures a busy machine moves by
tens of milliseconds. This runs what decides mouth-to-ear after a link fault
(`ReceiverPlayout`: the call's jitter buffer, the look-ahead scheduler, the
audio clock) on a clock of its own (`lipsynch.client.measurement.simulate`):
the five LibriVox clips joined, their FUs from the streaming analysis as a
call runs it, sent over one connection (in order) 2 ms plus a little noise
(exponential, 3 ms mean) from the receiver, with the rows' faults 6 s in:

- **none**; **jitter-60**, **jitter-150**: for 6 s every message delayed by
  a draw uniform in [0, 60 ms], [0, 150 ms]; **stall-0.5**: the link held
  for 0.5 s, then everything at once.

Per row and seed: mouth-to-ear p50 of the frames captured in the 5 s before
the fault, during it, and from 4 to 6 s after it ended (as `bench_faults.py`
counts them), and the mean over those last 2 s (the p50 is on the frame
grid here: frames start at frame instants of the simulated clock). The
target (issue "Faults a call survives"): back within 20 ms of its level
before.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_call import join_clips  # noqa: E402

FAULT_AT = 6.0
#: name -> (kind, amount s, duration s)
ROWS: dict[str, tuple[str, float, float]] = {
    "none": ("none", 0.0, 0.0),
    "jitter-60": ("jitter", 0.06, 6.0),
    "jitter-150": ("jitter", 0.15, 6.0),
    "stall-0.5": ("stall", 0.5, 0.5),
}


def link(kind: str, amount: float, duration: float, seed: int) -> Callable[[Any, float], float]:
    """`SimulatedLink.send` for one row: one connection (in order) with the row's fault."""
    rng = random.Random(seed)
    last = -math.inf

    def send(self: Any, at: float) -> float:
        nonlocal last
        self.sent += 1
        t = at + 0.002 + rng.expovariate(1 / 0.003)
        if kind == "jitter" and FAULT_AT <= at < FAULT_AT + duration:
            t += rng.uniform(0.0, amount)
        if kind == "stall" and FAULT_AT <= t < FAULT_AT + duration:
            t = FAULT_AT + duration
        last = t = max(t, last)
        return t

    return send


def run_row(name: str, samples: Any, source: Any, seed: int) -> dict[str, Any]:
    import lipsynch.client.measurement.simulate as simulate
    from lipsynch.client.receiver.settings import CALL_JITTER

    kind, amount, duration = ROWS[name]
    # the simulator's link replaced by the row's, its jitter buffer by the call's (CALL_JITTER)
    simulate.SimulatedLink.send = link(kind, amount, duration, seed)  # type: ignore[method-assign]
    simulate.JitterBuffer = lambda frame: CALL_JITTER.buffer()  # type: ignore[assignment,misc]
    played: list[Any] = []
    simulate.simulate(
        samples, source, simulate.SimulationConfig(seed=seed), on_audio=lambda i, _: played.append(i)
    )
    points = [
        (p.frame.media_time, p.at - p.frame.media_time) for p in played if p.frame and p.frame.kind == "audio"
    ]
    back = FAULT_AT + duration

    def between(a: float, b: float) -> list[float]:
        return [m for t, m in points if a <= t < b]

    def p50(values: list[float]) -> float | None:
        return round(1000 * float(np.median(values)), 1) if values else None

    before, after = p50(between(FAULT_AT - 5, FAULT_AT)), p50(between(back + 4, back + 6))
    return {
        "m2e_p50_before_ms": before,
        "m2e_p50_during_ms": p50(between(FAULT_AT, back)) if duration else None,
        "m2e_p50_after5_ms": after,
        "m2e_mean_after5_ms": round(1000 * float(np.mean(between(back + 4, back + 6))), 1),
        "back_ms": round(after - before, 1) if after is not None and before is not None else None,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", default="1,2,3", help="comma-separated seeds of the link's draws")
    parser.add_argument("--json", metavar="PATH", help="write every row's figures here")
    args = parser.parse_args(argv)
    import lipsynch.client.measurement.simulate as simulate

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    with tempfile.TemporaryDirectory(prefix="bench-jitter-faults-") as tmp:
        samples = simulate.read_audio(join_clips(Path(tmp) / "joined.wav"))
    source = simulate.RecordedFuSource.of(simulate.AnalyzerFuSource(), samples)
    rows: dict[str, dict[str, Any]] = {}
    widths = {"fault": -11, "seed": 4, "m2e before": 10, "during": 6, "5 s after": 9, "mean": 6, "back ms": 7}

    def line(cells: list[Any]) -> str:
        return " ".join(
            f"{c:<{-w}}" if w < 0 else f"{c:>{w}}" for c, w in zip(cells, widths.values(), strict=True)
        )

    head = line(list(widths))
    print(head)
    print("-" * len(head))
    for name in ROWS:
        for seed in seeds:
            got = rows[f"{name}/{seed}"] = run_row(name, samples, source, seed)
            cells = [got[k] for k in ("m2e_p50_before_ms", "m2e_p50_during_ms", "m2e_p50_after5_ms")]
            text = [("-" if c is None else f"{c:g}") for c in cells]
            mean, back = got["m2e_mean_after5_ms"], got["back_ms"]
            print(line([name, seed, *text, f"{mean:g}", f"{back:g}"]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"fault_at_s": FAULT_AT, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
