"""A two-party call through a local relay: party A sends a recording, party B records what it sees.

  lipsynch loopback --audio speech.wav --headless --out out/loop

starts a relay on 127.0.0.1 (a free port), sends the file from party A in
real time (Opus audio, FU events from the streaming analysis, automatic
expressions), and has party B play it on a virtual audio clock and render
the face headless. It writes DIR/call.mp4 (B's view of A, with A's audio as
B heard it), DIR/latency.json, DIR/latency.png and DIR/bitrate.json, then
checks call.mp4 from its pixels and samples alone. What party A said goes to
DIR/party_a.log; its warnings (a --video it could not read, say) and its
camera's summary are also printed.

  lipsynch loopback --audio a.wav --peer-audio b.wav --headless --out out/duplex

is a conversation: B sends b.wav at the same time, each party in its own
process, and A's view of B goes to DIR/peer/call.mp4 and
DIR/peer/latency.json, with the same figures for that direction.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path

from lipsynch.common.errors import InvalidSpec

from .call import parse_size


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--audio",
        required=True,
        type=Path,
        metavar="FILE",
        help="the recording party A sends (WAV or anything PyAV reads; made 16 kHz mono)",
    )
    parser.add_argument(
        "--peer-audio",
        type=Path,
        metavar="FILE",
        help="party B sends this recording at the same time (a duplex call); A's view of B goes to DIR/peer/",
    )
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="where the results go")
    parser.add_argument(
        "--headless",
        action="store_true",
        help="render without a window (the only mode on a machine without a display)",
    )
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate of the recording (default 30)")
    parser.add_argument("--size", default="640x480", help="video size WxH (default 640x480)")
    parser.add_argument(
        "--expressions",
        type=Path,
        metavar="SCRIPT",
        help="a JSON expression timeline party A sends (see 'lipsynch call --help')",
    )
    parser.add_argument(
        "--head-script",
        type=Path,
        metavar="SCRIPT",
        help="a JSON list of key head poses party A sends (see 'lipsynch call --help')",
    )
    parser.add_argument(
        "--no-auto-expressions",
        action="store_true",
        help="no automatic blinks and brow raises from the voice",
    )
    parser.add_argument("--no-check", action="store_true", help="skip the check of call.mp4 from its pixels")
    camera = parser.add_mutually_exclusive_group()
    camera.add_argument(
        "--video",
        type=Path,
        metavar="FILE",
        help="party A's camera: a recording (paced on A's audio) whose face gives A's expressions "
        "and head pose (needs the camera extra)",
    )
    camera.add_argument(
        "--camera",
        nargs="?",
        const="",
        metavar="DEVICE",
        help="party A's camera: this device (default /dev/video0) gives A's expressions and head pose",
    )
    face = parser.add_mutually_exclusive_group()
    face.add_argument(
        "--photo",
        metavar="IMAGE",
        help="party A's own face, fitted to this photo (before the call) and sent to B when A joins",
    )
    face.add_argument("--model", type=Path, metavar="FILE.face", help="party A's own face from this file")
    parser.add_argument(
        "--face-wait",
        type=float,
        metavar="S",
        help="how much longer B's playout may wait at the start for A's face to be built (default 1)",
    )


def run(args: argparse.Namespace) -> int:
    from lipsynch.client.call.expression_sources import load_expression_script
    from lipsynch.client.measurement.loopback import LoopbackOptions, run_loopback

    if not args.headless:
        raise InvalidSpec(
            "the loopback renders headless only for now: add --headless "
            "(watch a live call with 'lipsynch call' instead)"
        )
    if args.fps <= 0:
        raise InvalidSpec(f"--fps must be positive, got {args.fps}")
    width, height = parse_size(args.size)
    if args.expressions:
        load_expression_script(args.expressions)  # refuse a bad script before the call starts
    if args.head_script:
        from lipsynch.client.call.head_pose_sender import HeadScript

        HeadScript.load(args.head_script)
    if args.face_wait is not None and not args.face_wait >= 0:
        raise InvalidSpec(f"--face-wait must be at least 0, got {args.face_wait}")
    if args.model:
        from lipsynch.client.face import model_file

        model_file.read(args.model)  # a file A could not send stops the loopback before it starts
    if args.video is not None or args.camera is not None:
        from lipsynch.client.camera import tracker

        tracker.require()
    if args.video is not None:
        if not args.video.is_file():
            raise InvalidSpec(f"--video {args.video}: no such file")
    model_path = _fit_photo(args.photo, args.out) if args.photo else args.model
    options = LoopbackOptions(
        args.audio,
        args.out,
        fps=args.fps,
        width=width,
        height=height,
        auto_expressions=not args.no_auto_expressions,
        script_path=args.expressions,
        head_script_path=args.head_script,
        check_mp4=not args.no_check,
        peer_audio=args.peer_audio,
        model_path=model_path,
        face_wait=args.face_wait,
        video=args.video,
        camera=args.camera,
    )
    result = asyncio.run(
        run_loopback(options, progress=lambda line: print(f"loopback: {line}", file=sys.stderr, flush=True))
    )
    print(summary(result.latency, result.bitrate, result.files, result.wall_seconds))
    failed = unchecked(result.latency)
    peer_path = result.files.get("peer/latency.json")
    if peer_path is not None and peer_path.exists():
        failed += unchecked(json.loads(peer_path.read_text()))
    for why in failed:  # the reports are written; a recording that cannot be checked still fails the run
        print(f"lipsynch: error: {why}", file=sys.stderr)
    return 1 if failed else 0


def _fit_photo(photo: str, out: Path) -> Path:
    """Fit A's face here (a bad photo stops the loopback before it starts): DIR/a.face."""
    from lipsynch.client.face import model_file
    from lipsynch.client.face.photo import face_from_photo

    print(f"loopback: fitting party A's face to {photo}", file=sys.stderr, flush=True)
    face = face_from_photo(photo)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "a.face"
    model_file.write(path, face.data)
    return path


def _direction(title: str, latency: dict[str, object]) -> list[str]:
    m2e = latency["mouth_to_ear_ms"]
    av = latency["av_sync_ms"]
    assert isinstance(m2e, dict) and isinstance(av, dict)
    lines = [
        f"{title}",
        f"  mouth-to-ear latency  p50 {m2e['p50']:.0f} ms   p95 {m2e['p95']:.0f} ms   p99 {m2e['p99']:.0f} ms"
        f"   (growth over the call {latency.get('latency_growth_ms')} ms)",
        f"  AV sync error         p50 {av['p50']:.1f} ms   p95 {av['p95']:.1f} ms;"
        f"  display {latency.get('display_fps', 0.0):.1f} fps",
    ]
    check = latency.get("mp4_check")
    if isinstance(check, dict):
        lines.append(_check_line("from the MP4 alone", check))
        segments = check.get("segments")
        for name, part in segments.items() if isinstance(segments, dict) else ():
            lines.append(_check_line(f"  {name}", part))
    return lines


def _check_line(title: str, check: dict[str, object]) -> str:
    if "error" in check:
        return f"  {title:<20}  not checked: {check['error']}"
    return (
        f"  {title:<20}  picture lag {check['model_lag_ms']:+.1f} ms behind the sound "
        f"(vs the audio envelope {check['envelope_lag_ms']:+.1f} ms)"
    )


def unchecked(latency: dict[str, object]) -> list[str]:
    """The recordings of one direction that could not be checked, with why."""
    check = latency.get("mp4_check")
    if not isinstance(check, dict):
        return []
    segments = check.get("segments")
    parts = [check, *(segments.values() if isinstance(segments, dict) else ())]
    return [str(part["error"]) for part in parts if isinstance(part, dict) and "error" in part]


def summary(
    latency: dict[str, object], bitrate: dict[str, object], files: dict[str, Path], wall: float
) -> str:
    lines = _direction("B's view of A (call.mp4)", latency)
    peer_path = files.get("peer/latency.json")
    if peer_path is not None and peer_path.exists():
        lines += _direction("A's view of B (peer/call.mp4)", json.loads(peer_path.read_text()))
    lines.append(
        f"bitrate               FU + expressions {bitrate['fu_expr_bps']:.0f} bit/s, "
        f"audio {bitrate['audio_bps']:.0f} bit/s "
        f"(paper's key-frame bound {bitrate['paper_keyframe_bound_bps']:.0f} bit/s)"
        + (f"; face model {bitrate['model_bytes']} bytes once" if bitrate.get("model_bytes") else "")
    )
    lines.append(f"took {wall:.1f} s; files:")
    lines += [f"  {path}" for path in files.values()]
    return "\n".join(lines)
