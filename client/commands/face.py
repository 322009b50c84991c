"""Render the 3-D muscle face: one pose, a contact sheet of every FU, or the render-rate benchmark.

  lipsynch face --fu AW --position 2 --expression smile:0.6 --out aw.png
  lipsynch face --pose jaw=94,ZMJ=0.5 --out open.png
  lipsynch face --sheet --out sheet.png
  lipsynch face --photo me.jpg --fu AA --out me.png    (the head fitted to a photo)
  lipsynch face --model me.face --sheet --out sheet.png
  lipsynch face --benchmark --json
  lipsynch face --window            (interactive: drag to orbit, keys 1-6 expressions)
  lipsynch face --export-web server/web/static/face   (the model, texture and shaders for face.js)

FU names are those of the paper's Tables 1 and 2 plus p b m h NG rest
(h and NG take their neighbours' positions, so alone they render as rest).
Expressions: smile, surprise, frown, sadness, anger, blink, or any muscle
(ZMJ:0.8), each with an intensity from 0 to 1; several combine by the max rule.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

import numpy as np

from lipsynch.common.errors import InvalidSpec
from lipsynch.common.expressions import combine, expression_pose
from lipsynch.common.fu import check_fu, is_diphthong, key_positions
from lipsynch.common.head_pose import HEAD_KEYS
from lipsynch.common.muscles import PARAMETERS, Pose, full_pose, rest_pose

if TYPE_CHECKING:
    from lipsynch.client.face import FaceModel
    from lipsynch.client.face.photo import OwnFace


def add_arguments(parser: argparse.ArgumentParser) -> None:
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--sheet", action="store_true", help="render every FU's key position(s) as a labelled grid"
    )
    mode.add_argument(
        "--benchmark",
        action="store_true",
        help="measure deformation + draw + read-back frames per second (headless)",
    )
    mode.add_argument("--window", action="store_true", help="show the pose in a window (needs a display)")
    mode.add_argument(
        "--export-web",
        metavar="DIR",
        help="write the face for the browser (face.json, face.bin, face.webp) into DIR",
    )
    parser.add_argument("--fu", default="rest", help="the FU whose key position to render (default rest)")
    parser.add_argument(
        "--position",
        type=int,
        choices=(1, 2),
        default=1,
        help="for a diphthong: its initial (1) or final (2) position",
    )
    parser.add_argument(
        "--expression",
        action="append",
        default=[],
        metavar="NAME[:INTENSITY]",
        help="add an expression or muscle, e.g. smile:0.6 (repeatable)",
    )
    parser.add_argument(
        "--pose",
        metavar="K=V,...",
        help="set parameters directly, e.g. jaw=94,ZMJ=0.5 (the head too: head_yaw=20,head_roll=3)",
    )
    parser.add_argument(
        "--size",
        default="640x480",
        metavar="WxH",
        help="frame size (default 640x480; the sheet has 200x200 cells)",
    )
    parser.add_argument("--yaw", type=float, default=0.0, help="turn the camera about the head, degrees")
    parser.add_argument("--pitch", type=float, default=0.0, help="raise the camera, degrees")
    parser.add_argument("--out", metavar="PNG", help="where to write the image (pose or sheet)")
    parser.add_argument(
        "--photo",
        metavar="IMAGE",
        help="a frontal photo of one face: the head is fitted to it (needs the photo extra)",
    )
    parser.add_argument("--model", metavar="FILE.face", help="a fitted face from 'lipsynch model'")
    parser.add_argument("--frames", type=int, default=300, help="benchmark length in frames (default 300)")
    parser.add_argument("--json", action="store_true", help="benchmark: print the result as JSON, last line")


def parse_size(spec: str) -> tuple[int, int]:
    w, sep, h = spec.lower().partition("x")
    try:
        width, height = int(w), int(h)
    except ValueError:
        raise InvalidSpec(f"--size {spec!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not sep or not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise InvalidSpec(f"--size {spec!r}: expected WIDTHxHEIGHT between 16 and 8192, e.g. 640x480")
    return width, height


def parse_expression(spec: str) -> Pose:
    name, sep, value = spec.partition(":")
    try:
        intensity = float(value) if sep else 1.0
    except ValueError:
        raise InvalidSpec(f"--expression {spec!r}: intensity {value!r} is not a number") from None
    if not 0.0 <= intensity <= 1.0:
        raise InvalidSpec(f"--expression {spec!r}: intensity must be between 0 and 1")
    return expression_pose(name, intensity)


def parse_pose(spec: str) -> Pose:
    out: Pose = {}
    for item in spec.replace(" ", "").split(","):
        if not item:
            continue
        key, sep, value = item.partition("=")
        if not sep or (key not in PARAMETERS and key not in HEAD_KEYS):
            names = ", ".join(PARAMETERS + HEAD_KEYS)
            raise InvalidSpec(f"--pose item {item!r}: NAME=VALUE with NAME in {names}")
        try:
            out[key] = float(value)
        except ValueError:
            raise InvalidSpec(f"--pose item {item!r}: {value!r} is not a number") from None
    return out


def pose_from_args(args: argparse.Namespace) -> Pose:
    fu = check_fu(args.fu)
    positions = key_positions(fu).positions
    if positions is None:
        print(f"note: {fu} takes its neighbours' position; rendering rest", file=sys.stderr)
        base = rest_pose()
    else:
        if args.position == 2 and not is_diphthong(fu):
            raise InvalidSpec(f"--position 2: {fu} has one position (diphthongs: AW AY EY OW OY)")
        base = dict(positions[args.position - 1])
    if args.pose:
        base.update(parse_pose(args.pose))
    head = {k: base.pop(k) for k in HEAD_KEYS if k in base}  # not a muscle: the renderer turns the head
    return combine(full_pose(base), [parse_expression(e) for e in args.expression]) | head


def _progress(done: int, total: int) -> None:
    print(f"\r  {done}/{total}", end="" if done < total else "\n", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    width, height = parse_size(args.size)
    if args.benchmark:
        return _benchmark(args, width, height)
    if args.export_web:
        return _export_web(args)
    from lipsynch.client.video import write_png

    if args.sheet:
        from lipsynch.client.face.sheet import contact_sheet

        if not args.out:
            raise InvalidSpec("--sheet needs --out PATH.png")
        face = _own_face(args)
        print("rendering the contact sheet", file=sys.stderr)
        if face is None:
            write_png(args.out, contact_sheet(progress=_progress))
        else:
            write_png(args.out, contact_sheet(progress=_progress, model=face.model(), texture=face.texture()))
        print(args.out)
        return 0
    pose = pose_from_args(args)
    from lipsynch.client.face import Camera, FaceRenderer

    camera = Camera(yaw_deg=args.yaw, pitch_deg=args.pitch)
    if not args.out and not args.window:
        raise InvalidSpec("give --out PATH.png (or --window, --sheet, --benchmark)")
    face = _own_face(args)
    model = face.model() if face is not None else None
    texture = face.texture() if face is not None else None
    if args.window:
        return _window(pose, width, height, texture, model)
    with FaceRenderer(width, height, camera=camera, texture=texture, model=model) as renderer:
        write_png(args.out, renderer.render(pose))
    print(args.out)
    return 0


def _benchmark(args: argparse.Namespace, width: int, height: int) -> int:
    from lipsynch.client.measurement.render_benchmark import run_benchmark

    if args.frames < 10:
        raise InvalidSpec("--frames must be at least 10")
    print(f"rendering {args.frames} frames at {width}x{height}, headless", file=sys.stderr)
    face = _own_face(args)
    result = run_benchmark(
        width,
        height,
        args.frames,
        progress=_progress,
        model=face.model() if face is not None else None,
        texture=face.texture() if face is not None else None,
    )
    rows = [
        ("renderer", result.renderer),
        ("frames", f"{result.frames}"),
        ("fps", f"{result.fps:.1f}"),
        ("fps from median frame", f"{result.fps_median:.1f}"),
        ("deform ms/frame", f"{result.deform_ms:.2f}"),
        ("normals ms/frame", f"{result.normals_ms:.2f}"),
        ("draw + read ms/frame", f"{result.draw_read_ms:.2f}"),
        ("frame ms p50 / p95", f"{result.p50_ms:.2f} / {result.p95_ms:.2f}"),
    ]
    for name, value in rows:
        print(f"{name:<24} {value}")
    if args.json:
        print(json.dumps(result.as_dict()))
    return 0


def _export_web(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lipsynch.client.face import web_export

    target = Path(args.export_web)
    if target.exists() and not target.is_dir():
        raise InvalidSpec(f"--export-web {args.export_web!r} is not a directory")
    try:
        paths = web_export.write(target, web_export.build())
    except OSError as exc:
        raise InvalidSpec(f"--export-web {args.export_web!r}: {exc.strerror or exc}") from None
    for path in paths:
        print(f"{path}  {path.stat().st_size:,} bytes")
    return 0


def _own_face(args: argparse.Namespace) -> OwnFace | None:
    from lipsynch.client.face.photo import own_face

    if args.photo:
        print(f"fitting the head to {args.photo}", file=sys.stderr)
    return own_face(args.photo, args.model)


def _window(pose: Pose, width: int, height: int, texture: np.ndarray | None, model: FaceModel | None) -> int:
    from lipsynch.client.face import FaceWindow
    from lipsynch.common.expressions import EXPRESSIONS

    with FaceWindow(width, height, title="lipsynch face", texture=texture, model=model) as window:
        shown: dict[str, float] = {}
        while not window.should_close:
            for name in window.poll_expression_keys():
                shown = {} if name in shown else {name: 1.0}
                print(f"expression: {name if shown else 'none'}", file=sys.stderr)
            overlays = [expression_pose(n, v) for n, v in shown.items() if n in EXPRESSIONS]
            window.show(combine(pose, overlays))
            window.wait(1 / 30)
    return 0
