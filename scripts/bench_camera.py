"""The camera's figures: tracked frames a second on one core at 640x480, and the round trip.

    .venv/bin/python scripts/bench_camera.py [--frames 150] [--core 1] [--no-call] [--no-roundtrip]
        [--no-bitrate] [--photo tests/data/photos/astronaut.jpg] [--real-face-heads]
        [--json out.json] [--write-call DIR]

Tracking: frames of the default head (turning, smiling, blinking) are drawn
first, then this process is pinned to one core (`--core`; MediaPipe's own
threads with it) and the tracker and estimator read them as a call would
(video mode, up to two faces, the refined eyes and lips). One row alone, one
beside a running call: a `lipsynch loopback` pinned to the other cores. The
frame rate counts the wall time of tracking and estimating only (a camera
delivers its frames decoded). Round trip: `client/measurement/camera_roundtrip.py`
(its script is `camera_script.json`, 240 frames): each weight against the
drawn one, where each expression drawn alone is read (the found weights per
drawn unit), and each muscle a viewer is shown (the frown and anger share the
corrugator's brows). With `--real-face-heads` also on a head fitted to one
frame of each real talker of tests/data/real_face (the photo fit, as a
caller's own face; `real_face.fitted_to_frame`), a row each: the 95th
percentiles only.

Bit rate: the default head drawn by a script, tracked at 15 frames a second
(every other frame, as the camera's process takes a 30 fps camera), and what
the camera makes of it sent through the call's own `SenderCore` (expressions
and the head-pose filter) block by block of 20 ms: the bytes of each `expr`,
`head` and `face_params` frame as `wire.encode` makes them, with websocket
framing (what `bitrate.json`'s `expr_head_ws_bps` counts), over the script's
seconds, both as an older peer gets them (`expr` and `head`) and as a peer
that reads `face_params` does (one frame per camera frame, the head riding
along). Two
scripts: the round trip's (8 s, a new expression every second, five blinks,
the head never still) and a conversation's (`camera_script_talking.json`,
24.7 s: six expressions a few seconds apart, eight blinks, the talking
head's turns and nods). Beside the bits, how far the face the receiver shows
is from the estimates the camera made (the receiver replaces each channel's
envelope as it arrives, `face_params` read by the receiver's own decoder,
and is `DELAY` s behind; the blink channel aside,
which goes as whole blinks): p95 and max over the frames, and the onsets
it shows later than the estimate (more than one camera frame is a bug).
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

from lipsynch.client.camera.envelopes import CHANNELS, CameraExpressions
from lipsynch.client.camera.expression import ExpressionEstimator, Reading
from lipsynch.client.camera.tracker import FaceTracker

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO / "client" / "data" / "sense_and_sensibility_01_austen_64kb-0920.wav"
SCRIPTS = {
    "round trip": REPO / "client" / "measurement" / "camera_script.json",
    "conversation": REPO / "client" / "measurement" / "camera_script_talking.json",
}
#: How far the receiver's shown media time is behind the sender's capture (its playout delay).
DELAY = 0.15
#: How far into a call the bit-rate table runs each script a second time (its times past 2**16 cs).
LATER = 1200.0
#: An expression starts where its estimate, 0 before, reaches this.
ONSET = 0.25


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


def tracked_at_15_fps(script: Path) -> tuple[list[Reading], float]:
    """The readings of the script's frames as the camera's process takes them, and the seconds."""
    from lipsynch.client.measurement.camera_roundtrip import drawn_frames, render

    spec = json.loads(script.read_text())
    fps = float(spec["fps"])
    frames = render(drawn_frames(script))
    step = max(1, round(fps / 15))
    estimator = ExpressionEstimator()
    with FaceTracker() as tracker:
        readings = [
            estimator.update(k / fps, tracker.track(frames[k]).points) for k in range(0, len(frames), step)
        ]
    return readings, float(spec["seconds"])


def send(
    readings: list[Reading], seconds: float, params: bool, head_delay: float | None = None
) -> list[tuple[float, Any]]:
    """The camera's messages as a call sends them: (media time sent, message), 20 ms blocks.

    `params`: to a peer that reads `face_params` (one frame per camera frame that changed, the
    head riding along); otherwise to an older peer (`expr` and `head` messages).
    """
    from lipsynch.client.call.head_pose_sender import HeadPoseFilter, HeadPoseQueue
    from lipsynch.client.call.sender import SenderCore

    sender = SenderCore(auto_expressions=False)
    if head_delay is not None:
        sender.head = HeadPoseQueue(HeadPoseFilter(max_delay=head_delay))
    envelopes = CameraExpressions()
    pending = list(readings)
    out: list[tuple[float, Any]] = []
    start = round(readings[0].t) if readings else 0.0  # the script's start in the call (0, or later)
    for k in range(int(round(seconds / 0.02)) + 1):
        now = start + k * 0.02
        due = []
        while pending and pending[0].t <= now - 0.02:  # a frame's reading is taken a block after it
            due.append(pending.pop(0))
        for r in due:
            if r.pose is not None:
                sender.head.put(r.t, r.pose.yaw, r.pose.pitch, r.pose.roll)
        sender.media_time = now
        out += [(now, m) for m in sender.camera(envelopes.update(due), params=params, head=True)]
    out += [(start + seconds, m) for m in sender.head.flush()]
    return out


def shown_channels(sent: list[tuple[float, Any]], times: np.ndarray) -> dict[str, np.ndarray]:
    """Each wire name's intensity the receiver shows at `times`, knowing what was sent `DELAY` s before
    (`face_params` frames read by the receiver's own decoder, in the order they went)."""
    from lipsynch.common import wire
    from lipsynch.common.face_params import FaceParamsDecoder

    decoder = FaceParamsDecoder()
    events: list[tuple[float, Any]] = []
    for m, msg in sorted(sent, key=lambda x: x[0]):
        if isinstance(msg, wire.Expr):
            events.append((m, msg.to_event()))
        elif isinstance(msg, wire.FaceParams):
            events += [(m, e) for e in decoder.decode(msg.time, msg.step, msg.channels, msg.blink)]
    out: dict[str, np.ndarray] = {}
    for i, t in enumerate(times):
        latest: dict[int, Any] = {}
        for m, event in events:
            if m > t + DELAY:
                break
            latest[event.seq] = event
        for event in latest.values():
            value = event.intensity_at(t) if event.start <= t <= event.end else 0.0
            row = out.setdefault(event.name, np.zeros(len(times)))
            row[i] = max(row[i], value)
    return out


def head_errors(sent: list[tuple[float, Any]], readings: list[Reading], times: np.ndarray) -> list[float]:
    """|shown - tracked| head angles (degrees, the worst axis) at `times`: the receiver's track fed
    each message's samples `DELAY` s after it went, against the tracker's pose of that frame."""
    from lipsynch.client.receiver.head_track import HeadPoseTrack
    from lipsynch.common import wire

    track = HeadPoseTrack()
    heads = sorted(
        (
            (m, msg.samples if isinstance(msg, wire.HeadPose) else msg.head)
            for m, msg in sent
            if isinstance(msg, wire.HeadPose | wire.FaceParams)
        ),
        key=lambda x: x[0],
    )
    posed = [(r.t, r.pose) for r in readings if r.pose is not None]
    stamps = np.array([t for t, _ in posed])
    out: list[float] = []
    k = 0
    for t in times:
        while k < len(heads) and heads[k][0] <= t + DELAY:
            if heads[k][1]:
                track.add(heads[k][1])
            k += 1
        i = int(np.searchsorted(stamps, t, side="right")) - 1
        if i < 0 or not track.active:
            continue
        pose = posed[i][1]
        shown = track.at(float(t))
        out.append(max(abs(a - b) for a, b in zip(shown, (pose.yaw, pose.pitch, pose.roll), strict=True)))
    return out


def bitrate_row(
    readings: list[Reading], seconds: float, params: bool, head_delay: float | None = None
) -> dict[str, Any]:
    from lipsynch.client.measurement.bitrate import ws_frame_overhead
    from lipsynch.common import wire

    sent = send(readings, seconds, params, head_delay)
    bits = {"expr": 0, "head": 0, "face_params": 0}
    count = {"expr": 0, "head": 0, "face_params": 0}
    for _, msg in sent:
        size = len(wire.encode(msg))
        bits[msg.TYPE] += 8 * (size + ws_frame_overhead(size))
        count[msg.TYPE] += 1
    start = round(readings[0].t)
    calibrated = min((r.t for r in readings if any(r.weights.values())), default=start + seconds)
    times = np.arange(round(calibrated * 30), round((start + seconds) * 30)) / 30
    shown = shown_channels(sent, times)
    values = CameraExpressions()
    stamps = np.array([r.t for r in readings])
    at = np.clip(np.searchsorted(stamps, times, side="right") - 1, 0, len(readings) - 1)
    wanted = [values.channel_values(readings[i].weights) for i in at]
    errors: list[float] = []
    late = onsets = 0
    frame = 1 / 15
    for name in sorted({n for outs in CHANNELS.values() for n, _ in outs} - {"blink"}):
        est = np.array([w[name] for w in wanted])
        got = shown.get(name, np.zeros(len(times)))
        errors += list(np.abs(got - est))
        armed = False
        for i, value in enumerate(est):
            if value == 0.0:
                armed = True
            elif armed and value >= ONSET:
                armed = False
                onsets += 1
                late += not (got[i : i + int(frame * 30) + 2] > 0).any()  # nothing shown within a frame
    together = bits["expr"] + bits["head"] + bits["face_params"]
    head = head_errors(sent, readings, times)
    return {
        "seconds": seconds,
        "wire": "face_params" if params else "expr + head",
        "expr_ws_bps": round(bits["expr"] / seconds, 1),
        "head_ws_bps": round(bits["head"] / seconds, 1),
        "face_params_ws_bps": round(bits["face_params"] / seconds, 1),
        "expr_head_ws_bps": round(together / seconds, 1),
        "expr_messages": count["expr"],
        "head_messages": count["head"],
        "face_params_messages": count["face_params"],
        "face_params_with_head": sum(1 for _, m in sent if isinstance(m, wire.FaceParams) and m.head),
        "shown_error_p95": round(float(np.quantile(errors, 0.95)), 3) if errors else 0.0,
        "shown_error_max": round(float(max(errors)), 3) if errors else 0.0,
        "onsets": onsets,
        "onsets_late": late,
        "head_error_p95_deg": round(float(np.quantile(head, 0.95)), 2) if head else 0.0,
        "head_error_max_deg": round(float(max(head)), 2) if head else 0.0,
    }


def print_bitrate(rows: dict[str, dict[str, Any]]) -> None:
    print("\nthe camera's expressions and head pose on the wire (default head, 15 frames a second, framed)")
    print(
        f"{'script':>21} {'wire':>11} {'s':>5} {'expr bit/s':>10} {'msgs':>5} {'head bit/s':>10} {'msgs':>5} "
        f"{'params bit/s':>12} {'msgs':>5} {'together':>8} {'shown p95':>9} {'max':>5} {'late onsets':>11} "
        f"{'head p95 deg':>12} {'max':>5}"
    )
    for name, r in rows.items():
        script = name.split(" / ")[0] + (" +20 min" if name.endswith(" s in") else "")
        print(
            f"{script:>21} {r['wire']:>11} {r['seconds']:5.1f} {r['expr_ws_bps']:10.0f} "
            f"{r['expr_messages']:5d} {r['head_ws_bps']:10.0f} {r['head_messages']:5d} "
            f"{r['face_params_ws_bps']:12.0f} {r['face_params_messages']:5d} {r['expr_head_ws_bps']:8.0f} "
            f"{r['shown_error_p95']:9.2f} {r['shown_error_max']:5.2f} "
            f"{r['onsets_late']:5d} of {r['onsets']:<3d} "
            f"{r['head_error_p95_deg']:12.2f} {r['head_error_max_deg']:5.2f}"
        )


def write_call(out: Path) -> tuple[Path, Path]:
    """The conversation's script drawn as a 30 fps video, and its speech (the five test clips joined,
    24.7 s), for `lipsynch loopback --audio DIR/conversation.wav --video DIR/conversation.mp4`."""
    from lipsynch.client.audio.files import read_audio_file
    from lipsynch.client.measurement.camera_roundtrip import drawn_frames, render
    from lipsynch.client.measurement.simulate import write_wav
    from lipsynch.client.video.mp4 import Mp4Writer

    out.mkdir(parents=True, exist_ok=True)
    script = SCRIPTS["conversation"]
    fps = float(json.loads(script.read_text())["fps"])
    frames = render(drawn_frames(script))
    video = out / "conversation.mp4"
    with Mp4Writer(video, fps=fps, width=frames[0].shape[1], height=frames[0].shape[0], audio_rate=None) as w:
        for frame in frames:
            w.write_frame(frame)
    clips = sorted((REPO / "tests" / "data" / "librivox").glob("*.wav"))
    speech = np.concatenate([read_audio_file(p) for p in clips])
    audio = out / "conversation.wav"
    write_wav(audio, [speech])
    return audio, video


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--core", type=int, default=max(os.sched_getaffinity(0)))
    parser.add_argument("--no-tracking", action="store_true", help="skip the tracking rows")
    parser.add_argument("--no-call", action="store_true", help="skip the row beside a running call")
    parser.add_argument("--no-roundtrip", action="store_true")
    parser.add_argument("--no-bitrate", action="store_true")
    parser.add_argument(
        "--photo",
        default=str(REPO / "tests" / "data" / "photos" / "astronaut.jpg"),
        help="also the round trip on a head fitted to this photo ('' for none)",
    )
    parser.add_argument(
        "--real-face-heads",
        action="store_true",
        help="also the round trip on heads fitted to each real talker's clip (a table row each; minutes)",
    )
    parser.add_argument("--json", metavar="PATH")
    parser.add_argument(
        "--head-delay",
        type=float,
        help="how long kept head samples wait for company (the head filter's max_delay; default its own)",
    )
    parser.add_argument(
        "--write-call",
        metavar="DIR",
        help="only write the conversation as a video and its speech into DIR (for a loopback --video)",
    )
    args = parser.parse_args(argv)
    if args.write_call:
        audio, video = write_call(Path(args.write_call))
        print(f"wrote {video} and {audio}")
        return 0
    results: dict[str, object] = {}
    others = set(os.sched_getaffinity(0)) - {args.core} or {args.core}
    print(f"load average {os.getloadavg()[0]:.1f} at the start")
    tracking = [] if args.no_tracking else [("alone", None)]
    tracking += [] if args.no_call or args.no_tracking else [("beside a call", others)]
    frames = frames_to_track(args.frames) if tracking else []
    if tracking:
        os.sched_setaffinity(0, {args.core})
        print(f"tracking at 640x480 on core {args.core}")
        print(f"{'condition':>18} {'frames':>6} {'faces':>6} {'fps':>6} {'ms/frame':>9} {'CPU ms':>7}")
    for name, cores in tracking:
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
        if args.real_face_heads:
            results["roundtrip_real_face_heads"] = real_face_heads(run_roundtrip)
    if not args.no_bitrate:
        os.sched_setaffinity(0, others | {args.core})
        bitrate = {}
        for name, script in SCRIPTS.items():
            readings, seconds = tracked_at_15_fps(script)
            for params in (False, True):
                row = bitrate_row(readings, seconds, params, args.head_delay)
                bitrate[f"{name} / {row['wire']}"] = row
            # the same 20 minutes into a call, where media times in centiseconds pass 2**16
            later = [Reading(r.t + LATER, r.weights, r.pose, r.face) for r in readings]
            for params in (False, True):
                row = bitrate_row(later, seconds, params, args.head_delay)
                bitrate[f"{name} / {row['wire']} / {LATER:.0f} s in"] = row
        results["bitrate"] = bitrate
        print_bitrate(bitrate)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


def real_face_heads(run_roundtrip: Any) -> dict[str, Any]:
    """The round trip on a head fitted to each real talker's clip, printed a row each as it goes."""
    from lipsynch.client.measurement.real_face import fitted_to_frame

    clips = sorted((REPO / "tests" / "data" / "real_face").glob("*.mp4"))
    print(f"\nround trip on heads fitted to {len(clips)} real talkers' frames (p95 of |found - drawn|)")
    names = ("smile", "surprise", "frown", "sadness", "anger")
    print(
        f"{'head':>15} " + " ".join(f"{n:>8}" for n in names) + f" {'yaw':>5} {'pitch':>5} {'roll':>5} blinks"
    )
    out = {}
    for clip in clips:
        rt = run_roundtrip(face=fitted_to_frame(clip))
        out[clip.stem] = rt
        e, h, b = rt["expressions"], rt["head_deg"], rt["blinks"]
        print(
            f"{clip.stem:>15} "
            + " ".join(f"{e[n]['p95']:8.3f}" for n in names)
            + f" {h['yaw']['p95']:5.2f} {h['pitch']['p95']:5.2f} {h['roll']['p95']:5.2f}"
            + f" {b['found']}/{b['drawn']}",
            flush=True,
        )
    return out


def print_roundtrip(title: str, rt: dict[str, Any]) -> None:
    print(f"\nround trip on the {title} ({rt['frames']} frames, {rt['compared']} after calibration)")
    print(f"{'expression':>10} {'mean':>6} {'p95':>6} {'max':>6} {'drawn peak':>11} {'found peak':>11}")
    for name, e in rt["expressions"].items():
        print(
            f"{name:>10} {e['mean']:6.3f} {e['p95']:6.3f} {e['max']:6.3f} {e['drawn_peak']:11.2f} "
            f"{e['found_peak']:11.2f}"
        )
    names = list(rt["expressions"])
    print("read as (the found weight per drawn unit, over the frames drawn with one expression):")
    print(f"{'drawn':>10} " + " ".join(f"{n:>8}" for n in names))
    for name, row in rt.get("confusion", {}).items():
        print(f"{name:>10} " + " ".join(f"{row[n]:8.2f}" for n in names))
    shown = rt.get("shown", {})
    if shown:
        print("as shown (the weights combined into muscle pulls, drawn and found):")
        print(f"{'muscle':>10} " + " ".join(f"{m:>9}" for m in shown))
        print(f"{'mean':>10} " + " ".join(f"{e['mean']:9.3f}" for e in shown.values()))
        print(f"{'p95':>10} " + " ".join(f"{e['p95']:9.3f}" for e in shown.values()))
    print(f"{'head (deg)':>10} {'mean':>6} {'p95':>6} {'max':>6}")
    for axis, e in rt["head_deg"].items():
        print(f"{axis:>10} {e['mean']:6.2f} {e['p95']:6.2f} {e['max']:6.2f}")
    b = rt["blinks"]
    print(f"blinks: {b['found']} of {b['drawn']} found (recall {b['recall']:.2f}), {b['spurious']} spurious")


if __name__ == "__main__":
    raise SystemExit(main())
