"""The camera's figures: tracked frames a second on one core at 640x480, and the round trip.

    .venv/bin/python scripts/bench_camera.py [--frames 150] [--core 1] [--no-call] [--no-roundtrip]
        [--photo tests/data/photos/astronaut.jpg] [--json out.json]

Tracking: frames of the default head (turning, smiling, blinking) are drawn
first, then this process is pinned to one core (`--core`; MediaPipe's own
threads with it) and the tracker and estimator read them as a call would
(video mode, up to two faces, the refined eyes and lips). One row alone, one
beside a running call: a `lipsynch loopback` pinned to the other cores. The
frame rate counts the wall time of tracking and estimating only (a camera
delivers its frames decoded). Round trip: `client/measurement/camera_roundtrip.py`
(its script is `camera_script.json`, 240 frames).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lipsynch.client.camera.expression import ExpressionEstimator
from lipsynch.client.camera.tracker import FaceTracker

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO / "client" / "data" / "sense_and_sensibility_01_austen_64kb-0920.wav"


def frames_to_track(count: int) -> list[np.ndarray]:
    from lipsynch.client.face import Camera, FaceRenderer
    from lipsynch.common.expressions import combine, expression_pose
    from lipsynch.common.muscles import full_pose

    out = []
    with FaceRenderer(640, 480) as renderer:
        for k in range(count):
            t = k / 30
            renderer.camera = Camera(yaw_deg=10 * np.sin(t), pitch_deg=4 * np.sin(0.7 * t))
            smile = max(0.0, np.sin(t * 1.3))
            blink = 1.0 if k % 45 in (20, 21) else 0.0
            jaw = 90 + 6 * abs(np.sin(t * 9))
            pose = combine({"jaw": jaw}, [expression_pose("smile", smile), expression_pose("blink", blink)])
            out.append(renderer.render(full_pose(pose)))
    return out


def measure(frames: list[np.ndarray]) -> dict[str, float]:
    estimator = ExpressionEstimator()
    with FaceTracker() as tracker:
        tracker.track(frames[0])  # the graph's first frame sets it up
        wall0, cpu0 = time.perf_counter(), time.process_time()
        found = 0
        for k, frame in enumerate(frames):
            points = tracker.track(frame).points
            estimator.update(k / 30, points)
            found += points is not None
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return {
        "frames": len(frames),
        "faces_found": found,
        "fps": round(len(frames) / wall, 1),
        "ms_per_frame": round(1000 * wall / len(frames), 1),
        "cpu_ms_per_frame": round(1000 * cpu / len(frames), 1),
    }


def start_call(cores: set[int], out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "lipsynch.client.cli", "loopback", "--audio", str(CLIP)]
    cmd += ["--headless", "--out", str(out), "--no-check"]
    return subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: os.sched_setaffinity(0, cores),
    )


def wait_in_call(call: subprocess.Popen[bytes], timeout: float = 120.0) -> None:
    """Until the loopback's B has received audio (the call is running)."""
    assert call.stderr is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = call.stderr.readline().decode(errors="replace")
        if not line and call.poll() is not None:
            raise SystemExit("the loopback call ended before it started")
        if "received" in line and "received  0.0" not in line:
            return
    raise SystemExit("the loopback call did not start")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--core", type=int, default=max(os.sched_getaffinity(0)))
    parser.add_argument("--no-call", action="store_true", help="skip the row beside a running call")
    parser.add_argument("--no-roundtrip", action="store_true")
    parser.add_argument(
        "--photo",
        default=str(REPO / "tests" / "data" / "photos" / "astronaut.jpg"),
        help="also the round trip on a head fitted to this photo ('' for none)",
    )
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args(argv)
    results: dict[str, object] = {}
    frames = frames_to_track(args.frames)
    others = set(os.sched_getaffinity(0)) - {args.core} or {args.core}
    os.sched_setaffinity(0, {args.core})
    print(f"tracking at 640x480 on core {args.core} (load average {os.getloadavg()[0]:.1f} at the start)")
    print(f"{'condition':>18} {'frames':>6} {'faces':>6} {'fps':>6} {'ms/frame':>9} {'CPU ms':>7}")
    rows = [("alone", None)] + ([] if args.no_call else [("beside a call", others)])
    for name, cores in rows:
        call = None
        with tempfile.TemporaryDirectory() as tmp:
            if cores is not None:
                call = start_call(cores, Path(tmp))
                wait_in_call(call)
            try:
                r = measure(frames)
            finally:
                if call is not None:
                    call.kill()
                    call.wait()
        r["load_average"] = round(os.getloadavg()[0], 1)
        results[name] = r
        print(
            f"{name:>18} {r['frames']:6.0f} {r['faces_found']:6.0f} {r['fps']:6.1f} {r['ms_per_frame']:9.1f} "
            f"{r['cpu_ms_per_frame']:7.1f}",
            flush=True,
        )
    if not args.no_roundtrip:
        os.sched_setaffinity(0, others | {args.core})
        from lipsynch.client.measurement.camera_roundtrip import run_roundtrip

        heads = [("default head", None)] + (
            [(f"head fitted to {Path(args.photo).name}", args.photo)] if args.photo else []
        )
        for title, photo in heads:
            rt = run_roundtrip(photo=photo)
            results["roundtrip" if photo is None else "roundtrip_fitted"] = rt
            print_roundtrip(title, rt)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


def print_roundtrip(title: str, rt: dict[str, Any]) -> None:
    print(f"\nround trip on the {title} ({rt['frames']} frames, {rt['compared']} after calibration)")
    print(f"{'expression':>10} {'mean':>6} {'p95':>6} {'max':>6} {'drawn peak':>11} {'found peak':>11}")
    for name, e in rt["expressions"].items():
        print(
            f"{name:>10} {e['mean']:6.3f} {e['p95']:6.3f} {e['max']:6.3f} {e['drawn_peak']:11.2f} "
            f"{e['found_peak']:11.2f}"
        )
    print(f"{'head (deg)':>10} {'mean':>6} {'p95':>6} {'max':>6}")
    for axis, e in rt["head_deg"].items():
        print(f"{axis:>10} {e['mean']:6.2f} {e['p95']:6.2f} {e['max']:6.2f}")
    b = rt["blinks"]
    print(f"blinks: {b['found']} of {b['drawn']} found (recall {b['recall']:.2f}), {b['spurious']} spurious")


if __name__ == "__main__":
    raise SystemExit(main())
