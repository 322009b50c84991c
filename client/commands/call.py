"""Join a call as one participant: send your audio, FUs and expressions; see and hear the peer.

  lipsynch call --server ws://HOST:8765/ws --room R --token T --audio me.wav --headless --record peer.mp4
  lipsynch call --server ws://HOST:8765/ws --room R --token T --mic

The sender side streams the audio (Opus), the FUs its analysis recognises
and expression events: keys 1-6 in the window (smile, surprise, frown,
sadness, anger, blink), a scripted timeline (--expressions), and automatic
blinks and brow raises from the voice; M in the window mutes the microphone
(nothing of it is sent, the peer shows it muted) and unmutes it. With
--self-view your own face as the peer sees it (driven by the FUs,
expressions and head poses you send, on your own capture clock less the
peer's look-ahead) is shown small in the lower right corner of the window
(or of the --record file); V in the window hides it and shows it again. The
receiver side plays the peer's audio and shows the peer's face posed on the
audio clock: in a GLFW window, or headless (--headless), recorded with
--record. When drawing cannot keep
the frame rate, the face is drawn at a smaller size and stretched (down to
half of each side), and only then are fewer frames shown; the call says
which, and --stats gives the share of frames at each size. A dropped
connection is re-established with backoff and the call goes on; with
several --server URLs (relays sharing rooms through Redis) the next relay
is tried when one fails, so a call survives the loss of its relay. The
access token comes from the service that runs the server (its web
backend, or 'lipsynch token ROOM --party NAME' where the server's keys
are); pass it as --token=TOKEN or in $LIPSYNCH_TOKEN. Without --party,
the party name is the token's.

With a window, the peer's audio plays on the default output device (the
face is posed the device's output latency later, so both stay in step); a
machine without one shows the face and says so.

An expression script is a JSON list of
  {"name": "smile", "start": 1.0, "end": 2.5, "intensity": 0.6}
  {"name": "blink", "points": [[3.0, 0], [3.07, 1], [3.25, 0]]}
with names smile surprise frown sadness anger blink, or a muscle name.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from collections.abc import AsyncIterable, Callable
from pathlib import Path
from typing import TYPE_CHECKING

from lipsynch.common.errors import DeviceError, InvalidSpec

if TYPE_CHECKING:  # the call's packages load only once the command runs
    from lipsynch.client.audio.blocks import AudioBlock
    from lipsynch.client.call.playout_loop import FrameSink
    from lipsynch.client.call.sender import Analysis
    from lipsynch.client.camera.source import CameraFeed


def parse_size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        w, h = int(width), int(height)
    except ValueError:
        raise InvalidSpec(f"size {text!r} is not WIDTHxHEIGHT, e.g. 640x480") from None
    if not sep or not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise InvalidSpec(f"size {text!r} must be WIDTHxHEIGHT between 16 and 4096")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--server",
        required=True,
        metavar="URL",
        action="append",
        help="the relay, e.g. ws://127.0.0.1:8765/ws; several (repeated, or comma-separated) "
        "for relays that share rooms: the next is tried when one fails",
    )
    parser.add_argument("--room", required=True, help="the room to join")
    parser.add_argument(
        "--token",
        default=os.environ.get("LIPSYNCH_TOKEN"),
        help="your access token for the room (default: $LIPSYNCH_TOKEN)",
    )
    parser.add_argument("--party", help="your name in the room (default: the token's, else 'participant')")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--audio", type=Path, metavar="FILE", help="send this recording (in real time)")
    source.add_argument("--mic", action="store_true", help="send the default microphone")
    camera = parser.add_mutually_exclusive_group()
    camera.add_argument(
        "--camera",
        nargs="?",
        const="",
        metavar="DEVICE",
        help="send your expressions and head pose from this camera (default /dev/video0; a number "
        "N is /dev/videoN); only the parameters go, never a picture (needs the camera extra)",
    )
    camera.add_argument(
        "--video",
        type=Path,
        metavar="FILE",
        help="the same from a recording (anything PyAV reads), its frames paced on the audio's media "
        "time: its start is the audio's start",
    )
    parser.add_argument("--headless", action="store_true", help="no window: render off screen")
    parser.add_argument(
        "--record",
        type=Path,
        metavar="OUT.mp4",
        help="with --headless: record the peer's face and audio to an MP4",
    )
    parser.add_argument(
        "--expressions", type=Path, metavar="SCRIPT", help="a JSON expression timeline to send"
    )
    parser.add_argument(
        "--head-script",
        type=Path,
        metavar="SCRIPT",
        help='a JSON list of key head poses to send, [{"t": s, "yaw": deg, "pitch": deg, "roll": deg}, ...]',
    )
    parser.add_argument(
        "--no-auto-expressions",
        action="store_true",
        help="no automatic blinks and brow raises from the voice",
    )
    parser.add_argument("--fps", type=float, default=30.0, help="display frame rate (default 30)")
    parser.add_argument("--size", default="640x480", help="window or video size WxH (default 640x480)")
    parser.add_argument(
        "--wait-peer",
        type=float,
        default=30.0,
        metavar="S",
        help="how long to wait for the other party before giving up (default 30)",
    )
    parser.add_argument(
        "--stats",
        type=Path,
        metavar="PATH",
        help="when the call ends, write this party's figures as JSON (mouth-to-ear and "
        "its timeline, AV sync, stages, display rate: as the loopback's latency.json)",
    )
    parser.add_argument(
        "--probe-every",
        type=int,
        default=25,
        metavar="N",
        help="send a latency probe after every N-th audio packet (default 25)",
    )
    face = parser.add_mutually_exclusive_group()
    face.add_argument(
        "--photo",
        metavar="IMAGE",
        help="send your own face, fitted to this frontal photo, once when the call starts",
    )
    face.add_argument("--model", metavar="FILE.face", help="send this fitted face ('lipsynch model') instead")
    parser.add_argument(
        "--self-view",
        action="store_true",
        help="show your own face as the peer sees it, small in the lower right corner (driven by "
        "what you send; your --photo or --model face, else the default head); V in the window hides "
        "and shows it; needs --audio or --mic, and a window or --record",
    )
    parser.add_argument(
        "--face-wait",
        type=float,
        metavar="S",
        help="at the start of the call, how much longer the peer's audio and face may wait for the "
        "peer's own face to be built (default 1; never mid-call)",
    )


def run(args: argparse.Namespace) -> int:
    from lipsynch.client.call.expression_sources import load_expression_script
    from lipsynch.client.call.head_pose_sender import HeadScript
    from lipsynch.client.call.participant import FACE_WAIT, Participant, ParticipantOptions

    if not args.token:
        raise InvalidSpec("no token: pass --token or set LIPSYNCH_TOKEN ('lipsynch token ROOM' mints one)")
    args.party = _party_for_token(args.token, args.room, args.party)
    if args.record and not args.headless:
        raise InvalidSpec("--record needs --headless (the window shows the call instead)")
    if not args.headless and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise DeviceError(
            "no display for the call window: set DISPLAY, or run with --headless "
            "(and --record OUT.mp4 to keep what you would have seen)"
        )
    if args.fps <= 0:
        raise InvalidSpec(f"--fps must be positive, got {args.fps}")
    if args.probe_every < 1:
        raise InvalidSpec(f"--probe-every must be at least 1, got {args.probe_every}")
    if args.face_wait is not None and not args.face_wait >= 0:
        raise InvalidSpec(f"--face-wait must be at least 0, got {args.face_wait}")
    if args.self_view and not (args.audio or args.mic):
        raise InvalidSpec("--self-view needs --audio or --mic: it shows your face driven by what you send")
    if args.self_view and args.headless and not args.record:
        raise InvalidSpec("--self-view needs a window, or --record with --headless: nothing is drawn")
    width, height = parse_size(args.size)
    script = load_expression_script(args.expressions) if args.expressions else ()
    head_keys = HeadScript.load(args.head_script).keys if args.head_script else ()
    source, analysis = _source(args)

    def say(state: str) -> None:
        print(f"call: {state}", file=sys.stderr, flush=True)

    camera = camera_source(args.camera, args.video, say, sending=source is not None)

    servers = [url.strip() for value in args.server for url in value.split(",") if url.strip()]
    if not servers:
        raise InvalidSpec("--server needs a relay URL, e.g. ws://127.0.0.1:8765/ws")
    options = ParticipantOptions(
        servers,
        args.room,
        args.token,
        party=args.party,
        fps=args.fps,
        auto_expressions=not args.no_auto_expressions,
        script=script,
        head_script=head_keys,
        wait_peer=args.wait_peer,
        probe_every=args.probe_every,
        face_wait=FACE_WAIT if args.face_wait is None else args.face_wait,
        self_view=args.self_view,
    )
    participant: Participant | None = None

    def key(k: str) -> None:
        if participant is not None:
            participant.press_key(k)

    def closed() -> None:
        if participant is not None:
            participant.hang_up()

    sink = _sink(args, width, height, key, closed)
    audio_out = None
    if not args.headless:
        from lipsynch.client.call.audio_out import DeviceAudioOut

        try:
            audio_out = DeviceAudioOut()
        except DeviceError as exc:
            say(f"{exc}: the peer's face is shown, its audio is not played")
    participant = Participant(
        options,
        source=source,
        analysis=analysis,
        sink=sink,
        on_state=say,
        audio_out=audio_out,
        own_face=_own_face(args, say),
        camera=camera,
    )
    if args.stats is not None:
        _check_writable(args.stats)
    result = asyncio.run(participant.run())
    if args.stats is not None:
        from lipsynch.client.call.report import call_report

        args.stats.write_text(json.dumps(call_report(participant), indent=2, allow_nan=False) + "\n")
        say(f"figures written to {args.stats}")
    m2e = participant.latency.mouth_to_ear()
    say(
        f"ended ({result.ended_by or 'by this side'}): sent {result.media_seconds_sent:.1f} s, "
        f"received {result.received_audio} audio packets, showed {result.frames_shown} frames, "
        f"{result.reconnects} reconnects" + (f"; recorded {args.record}" if args.record else "")
    )
    if m2e:
        m2e.sort()
        say(f"mouth-to-ear p50 {1000 * m2e[len(m2e) // 2]:.0f} ms (stamps of the peer's probes)")
    return 0


def camera_source(
    device: str | None, video: Path | None, say: Callable[[str], None], sending: bool = True
) -> CameraFeed | None:
    """The camera's source for `--camera`/`--video`, or None; the tracker's package missing, or a
    video that is not there, stops here with one line. A camera that cannot be opened is said
    once the call runs, and the call goes on from the voice."""
    if device is None and video is None:
        return None
    from lipsynch.client.camera import tracker
    from lipsynch.client.camera.frames import FrameSpec, device_path
    from lipsynch.client.camera.process import CameraProcess

    what = "--video" if video is not None else "--camera"
    if not sending:
        raise InvalidSpec(f"{what} needs --audio or --mic: the camera's expressions go with your voice")
    tracker.require()
    if video is not None and not video.is_file():
        raise InvalidSpec(f"--video {video}: no such file")
    spec = FrameSpec(device=None if video is not None else device_path(device), video=video)
    say(f"expressions and head pose from {spec.describe()} (landmarks only; no picture is sent)")
    return CameraProcess(spec, on_state=say)


def _check_writable(path: Path) -> None:
    """Fail before the call, not after it, when the figures could not be written."""
    if path.is_dir():
        raise InvalidSpec(f"--stats {path} is a folder; give a file name")
    if not path.parent.exists():
        raise InvalidSpec(f"--stats {path}: folder {path.parent} does not exist")


def _party_for_token(token: str, room: str, party: str | None) -> str:
    """The party name to join as; a token for another room or party fails here, not at the server."""
    from lipsynch.server.auth.tokens import ANY_PARTY, unverified_claims

    claims = unverified_claims(token) or {}
    sub, token_room = claims.get("sub"), claims.get("room")
    if isinstance(token_room, str) and token_room != room:
        raise InvalidSpec(f"the token is for room {token_room!r}, not {room!r}")
    if isinstance(sub, str) and sub != ANY_PARTY:
        if party is not None and party != sub:
            raise InvalidSpec(f"the token is for party {sub!r}, not {party!r}")
        return sub
    return party or "participant"


def _own_face(args: argparse.Namespace, say: Callable[[str], None]) -> bytes | None:
    """The `.face` bytes to send, or None; a face that cannot be used leaves the default head."""
    if not (args.photo or args.model):
        return None
    from lipsynch.client.face.photo import own_face
    from lipsynch.common.errors import InvalidInput

    began = time.perf_counter()
    try:
        if args.photo:
            say(f"fitting your face to {args.photo} (before joining the call)")
        face = own_face(args.photo, args.model)
    except InvalidInput as exc:
        say(f"{exc}; the peer will see the default head")
        return None
    assert face is not None
    fitted = f", fitted in {time.perf_counter() - began:.1f} s" if args.photo else ""
    say(f"your face model: {len(face.data)} bytes{fitted}; sent when the peer joins, before any audio")
    return face.data


def _source(
    args: argparse.Namespace,
) -> tuple[AsyncIterable[AudioBlock] | None, Callable[[], Analysis] | None]:
    if not (args.audio or args.mic):
        return None, None
    from lipsynch.client.audio.files import read_audio_file
    from lipsynch.client.audio.sources import FileAudioSource, MicrophoneSource

    if args.audio:
        read_audio_file(args.audio)  # a clear error now, naming the file, rather than mid-call
        source: AsyncIterable[AudioBlock] = FileAudioSource(args.audio, realtime=True)
    else:
        source = MicrophoneSource()
    from lipsynch.client.analysis.process import start_analysis

    return source, start_analysis


def _sink(
    args: argparse.Namespace, width: int, height: int, key: Callable[[str], None], closed: Callable[[], None]
) -> FrameSink | None:
    from lipsynch.client.call.render_process import ProcessSink, SinkSpec

    # The face is drawn in a process of its own: moderngl holds the GIL while it draws.
    if args.headless:
        if not args.record:
            return None
        return ProcessSink(SinkSpec("recording", width, height, args.fps, path=str(args.record)))
    return ProcessSink(
        SinkSpec("window", width, height, args.fps, title=f"lipsynch: {args.room}"),
        on_key=key,
        on_close=closed,
    )
