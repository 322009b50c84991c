"""The call's performance targets: headless loopback calls on this machine, measured against them.

    .venv/bin/python scripts/bench_call.py [--runs N] [--only single,photo,duplex,long] [--json PATH]

Each call is `lipsynch loopback --headless` run as a process (relay and both
parties on 127.0.0.1); its `latency.json` and `bitrate.json` give the figures:

- **single**: party A sends a 5.3 s LibriVox clip: mouth-to-ear p50 and p95
  <= 250 ms, AV sync p95 <= 45 ms, display >= 28 fps, >= 150 frames shown,
  <= 2 underruns, the picture's lag behind the sound in `call.mp4` (from its
  pixels and samples) within 45 ms and within 33 ms of what `latency.json`
  says (`av_sync_signed_ms` p50), audio <= 24 kbit/s, FU + expressions <= 1 kbit/s;
- **photo**: the same call with A's face fitted to the test photo: A's face
  ready at B before B's first frame (`first_audio_s - model_ready_s` >= 0);
  reported: when B had it (`model_ready_s`, from the start of B's call), what
  building it took in B's render process (`model_build_s`), how long from its
  last chunk's arrival until it was shown (`model_after_arrival_s`), how long
  B's start waited for it past its time (`start_held_s`, at most 1 s) and when
  B played A's first audio (`first_audio_s`, from the start of B's call);
- **duplex**: both parties talk (5.3 s against 6.05 s): each side's
  mouth-to-ear p50 and p95 <= 250 ms and display >= 27 fps;
- **long**: the five LibriVox clips joined (24.7 s, `--no-check`): mouth-to-ear
  p50 and p95 <= 250 ms, growth over the call (last third's p95 minus the
  first's) within 30 ms, AV sync p95 <= 33 ms, <= 5 underruns.

The tests bound only what would be a bug at any speed; these are the targets.
With `--runs N` each call runs N times and each figure is the median. Prints
one row per target (pass or short) and writes every run's figures with `--json`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import wave
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from targets import NoFigure, Target, evaluate, table  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CLIPS = ROOT / "tests" / "data" / "librivox"
CLIP = CLIPS / "sense_and_sensibility_01_austen_64kb-0890.wav"
PEER_CLIP = CLIPS / "sense_and_sensibility_01_austen_64kb-0920.wav"
PHOTO = ROOT / "tests" / "data" / "photos" / "astronaut.jpg"
CALLS = ("single", "photo", "duplex", "long")
#: no call should take longer than this (the long one is 25 s of speech and its analysis)
TIMEOUT_S = 600


def lipsynch() -> list[str]:
    """The command line of this environment's `lipsynch`."""
    beside = Path(sys.executable).parent / "lipsynch"
    if beside.exists():
        return [str(beside)]
    found = shutil.which("lipsynch")
    return [found] if found else [sys.executable, "-m", "lipsynch.client.cli"]


def join_clips(out: Path) -> Path:
    """The five LibriVox clips end to end, one 16 kHz mono WAV (24.7 s)."""
    frames, rate = [], None
    for path in sorted(CLIPS.glob("*.wav")):
        with wave.open(str(path), "rb") as w:
            params = (w.getnchannels(), w.getsampwidth(), w.getframerate())
            if rate is not None and params != rate:
                raise SystemExit(f"bench_call: error: {path.name} is {params}, the others {rate}")
            rate = params
            frames.append(w.readframes(w.getnframes()))
    assert rate is not None
    with wave.open(str(out), "wb") as w:
        w.setnchannels(rate[0])
        w.setsampwidth(rate[1])
        w.setframerate(rate[2])
        w.writeframes(b"".join(frames))
    return out


def view_figures(folder: Path) -> dict[str, float | None]:
    """The figures of one direction of a call (its latency.json, and its bitrate.json if there is one)."""
    report = json.loads((folder / "latency.json").read_text())
    m2e, playout = report["mouth_to_ear_ms"], report["playout"]
    figures: dict[str, float | None] = {
        "m2e_p50_ms": m2e["p50"],
        "m2e_p95_ms": m2e["p95"],
        "m2e_count": m2e["count"],
        "av_sync_p95_ms": report["av_sync_ms"]["p95"],
        "display_fps": report["display_fps"],
        "frames_shown": playout["frames_shown"],
        "underruns": playout["underruns"],
        "latency_growth_ms": report.get("latency_growth_ms"),
    }
    check = report.get("mp4_check")
    if check and "error" not in check:
        figures["mp4_model_lag_ms"] = check["model_lag_ms"]
        figures["mp4_model_correlation"] = check["model_correlation"]
        figures["mp4_vs_report_ms"] = abs(check["model_lag_ms"] - report["av_sync_signed_ms"]["p50"])
    bitrate_file = folder / "bitrate.json"
    if bitrate_file.exists():
        bitrate = json.loads(bitrate_file.read_text())
        figures["audio_bps"] = bitrate["audio_bps"]
        figures["fu_expr_bps"] = bitrate["fu_expr_bps"]
        figures["model_ready_s"] = bitrate.get("model_ready_s")
        figures["model_arrived_s"] = bitrate.get("model_arrived_s")
        figures["first_audio_s"] = bitrate.get("first_audio_s")
        figures["model_bytes"] = bitrate.get("model_bytes")
        figures["model_build_s"] = bitrate.get("model_build_s")
        figures["start_held_s"] = bitrate.get("start_held_s")
        ready, first = bitrate.get("model_ready_s"), bitrate.get("first_audio_s")
        if ready is not None and first is not None:
            figures["model_lead_s"] = round(first - ready, 3)  # ready this long before B's first frame
        arrived = bitrate.get("model_arrived_s")
        if ready is not None and arrived is not None:
            figures["model_after_arrival_s"] = round(ready - arrived, 3)  # its build, as the call saw it
    return figures


def run_call(name: str, out: Path, long_clip: Path) -> dict[str, Any]:
    """One call: its command, wall time and each direction's figures (B's view of A; A's of B if duplex)."""
    argv = [*lipsynch(), "loopback", "--headless", "--out", str(out), "--audio"]
    argv += {
        "single": [str(CLIP)],
        "photo": [str(CLIP), "--photo", str(PHOTO)],
        "duplex": [str(CLIP), "--peer-audio", str(PEER_CLIP)],
        "long": [str(long_clip), "--no-check"],
    }[name]
    t0 = time.monotonic()
    # its own process group: a call that hangs is ended with its relay and parties
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip
    try:
        said, err = proc.communicate(timeout=TIMEOUT_S)
    except BaseException:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        lines = [line for line in (err or said).splitlines() if line.strip()]
        last = lines[-1] if lines else ""
        raise RuntimeError(f"{name}: lipsynch loopback exited {proc.returncode}: {last}")
    views = {"a_to_b": view_figures(out)}
    if name == "duplex":
        views["b_to_a"] = view_figures(out / "peer")
    return {"argv": argv[1:], "wall_s": round(wall, 1), "views": views}


def median_views(runs: list[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Each figure's median over the runs that have it."""
    merged: dict[str, dict[str, float | None]] = {}
    for view in runs[0]["views"]:
        keys = {k for run in runs for k in run["views"][view]}
        merged[view] = {}
        for key in sorted(keys):
            values = [run["views"][view].get(key) for run in runs]
            present = [float(v) for v in values if v is not None]
            merged[view][key] = statistics.median(present) if present else None
    return merged


def _fig(call: str, key: str, view: str = "a_to_b") -> Callable[[Any], Any]:
    def figure(data: Any) -> Any:
        result = data["calls"].get(call)
        if result is None:
            raise NoFigure(f"the {call} call was not run")
        if "error" in result:
            raise NoFigure(result["error"])
        return result["median"][view][key]

    return figure


def _face_ready(data: Any) -> Any:
    """When B had A's face built; a face sent and never built in the call shows as never."""
    ready = _fig("photo", "model_ready_s")(data)
    if ready is None:
        sent = _fig("photo", "model_bytes")(data)
        if not sent:
            raise NoFigure("A sent no face (model_bytes 0)")
        return math.inf, "not in the call"
    return ready


#: (call, target): every target of the call benchmark; `scripts/bench.py` shows the same rows
TARGETS: list[tuple[str, Target]] = [
    ("single", Target("single: mouth-to-ear p50", _fig("single", "m2e_p50_ms"), "<=", 250, "ms")),
    ("single", Target("single: mouth-to-ear p95", _fig("single", "m2e_p95_ms"), "<=", 250, "ms")),
    ("single", Target("single: AV sync p95", _fig("single", "av_sync_p95_ms"), "<=", 45, "ms")),
    ("single", Target("single: display rate", _fig("single", "display_fps"), ">=", 28, "fps")),
    ("single", Target("single: frames shown (5.3 s)", _fig("single", "frames_shown"), ">=", 150)),
    ("single", Target("single: underruns", _fig("single", "underruns"), "<=", 2)),
    ("single", Target("single: |MP4 picture lag|", _fig("single", "mp4_model_lag_ms"), "|x| <=", 45, "ms")),
    (
        "single",
        Target(
            "single: |MP4 lag - AV sync signed p50|", _fig("single", "mp4_vs_report_ms"), "|x| <=", 33, "ms"
        ),
    ),
    ("single", Target("single: audio", _fig("single", "audio_bps"), "<=", 24_000, "bit/s")),
    ("single", Target("single: FU + expressions", _fig("single", "fu_expr_bps"), "<=", 1_000, "bit/s")),
    (
        "photo",
        Target(
            "photo: A's face ready at B",
            _face_ready,
            "report",
            unit="s",
            note="from the start of B's call",
        ),
    ),  # fmt: skip
    (
        "photo",
        Target(
            "photo: A's face ready before B's first frame by", _fig("photo", "model_lead_s"), ">=", 0, "s"
        ),
    ),
    (
        "photo",
        Target(
            "photo: A's face built in B's render process in",
            _fig("photo", "model_build_s"),
            "report",
            unit="s",
        ),
    ),
    (
        "photo",
        Target(
            "photo: A's face shown at B after it arrived",
            _fig("photo", "model_after_arrival_s"),
            "report",
            unit="s",
            note="its last chunk in to its build shown",
        ),
    ),
    (
        "photo",
        Target(
            "photo: B's first audio",
            _fig("photo", "first_audio_s"),
            "report",
            unit="s",
            note="from the start of B's call",
        ),
    ),
    (
        "photo",
        Target(
            "photo: B's start waited for A's face",
            _fig("photo", "start_held_s"),
            "report",
            unit="s",
            note="at most 1 s",
        ),
    ),
]
for _side, _view in (("A->B", "a_to_b"), ("B->A", "b_to_a")):
    TARGETS += [
        ("duplex", Target(f"duplex {_side}: mouth-to-ear p50", _fig("duplex", "m2e_p50_ms", _view), "<=", 250,
                          "ms")),
        ("duplex", Target(f"duplex {_side}: mouth-to-ear p95", _fig("duplex", "m2e_p95_ms", _view), "<=", 250,
                          "ms")),
        ("duplex", Target(f"duplex {_side}: display rate", _fig("duplex", "display_fps", _view), ">=", 27,
                          "fps")),
    ]  # fmt: skip
TARGETS += [
    ("long", Target("long: mouth-to-ear p50", _fig("long", "m2e_p50_ms"), "<=", 250, "ms")),
    ("long", Target("long: mouth-to-ear p95", _fig("long", "m2e_p95_ms"), "<=", 250, "ms")),
    ("long", Target("long: |latency growth|", _fig("long", "latency_growth_ms"), "|x| <=", 30, "ms")),
    ("long", Target("long: AV sync p95", _fig("long", "av_sync_p95_ms"), "<=", 33, "ms")),
    ("long", Target("long: underruns", _fig("long", "underruns"), "<=", 5)),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--runs", type=int, default=1, help="runs of each call; figures are medians (default 1)"
    )
    parser.add_argument(
        "--only", default=",".join(CALLS), help=f"comma-separated calls of {', '.join(CALLS)}"
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="keep each call's files in DIR/CALL/RUN/")
    parser.add_argument("--json", metavar="PATH", help="also write every run's figures and the rows as JSON")
    args = parser.parse_args(argv)
    calls = [c.strip() for c in args.only.split(",") if c.strip()]
    unknown = sorted(set(calls) - set(CALLS))
    if unknown or not calls or args.runs < 1:
        parser.error(f"unknown call {unknown[0]!r}" if unknown else "--only needs a call, --runs at least 1")
    payload: dict[str, Any] = {"runs": args.runs, "load_average": os.getloadavg()[0], "calls": {}}
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        long_clip = join_clips(Path(tmp) / "long.wav")
        for call in (c for c in CALLS if c in calls):
            runs = []
            for k in range(args.runs):
                print(f"bench_call: {call}, run {k + 1} of {args.runs} ...", file=sys.stderr, flush=True)
                out = base / call / str(k + 1)
                if out.exists():
                    shutil.rmtree(out)
                try:
                    runs.append(run_call(call, out, long_clip))
                except (RuntimeError, subprocess.TimeoutExpired, OSError, KeyError, ValueError) as exc:
                    print(f"bench_call: error: {exc}", file=sys.stderr, flush=True)
                    payload["calls"][call] = {"error": str(exc), "runs": runs}
                    status = 1
                    break
                print(f"bench_call: {call} done in {runs[-1]['wall_s']:.0f} s", file=sys.stderr, flush=True)
            else:
                payload["calls"][call] = {"runs": runs, "median": median_views(runs)}
    rows = []
    for call, target in TARGETS:
        if call not in calls:
            continue
        rows.append(evaluate("call", target, payload))
    payload["rows"] = rows
    payload["load_average_after"] = os.getloadavg()[0]
    print(table(rows))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(payload, indent=2) + "\n")
    return status


if __name__ == "__main__":
    sys.exit(main())
