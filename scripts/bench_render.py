"""Render rate of the face, headless: deformation + normals + draw + read-back per frame.

    .venv/bin/python scripts/bench_render.py [--frames 300] [--sizes 640x480,320x240] [--json out.json]
        [--model me.face]     (a fitted face instead of the default head)
        [--scales 1,0.8,0.64,0.5]  (the face drawn at these shares of each side, then stretched)

Prints one row per frame size; `lipsynch face --benchmark` measures the
default size alone.
"""

from __future__ import annotations

import argparse
import json
import sys

from lipsynch.client.commands.face import parse_size
from lipsynch.client.measurement.render_benchmark import run_benchmark


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--sizes", default="640x480,320x240,1280x720")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--model", metavar="FILE.face", help="a fitted face from 'lipsynch model'")
    parser.add_argument(
        "--scales",
        default="1",
        help="comma-separated shares of each side to draw at before stretching (default 1)",
    )
    args = parser.parse_args(argv)
    model = texture = None
    if args.model:
        from lipsynch.client.face.photo import face_from_model

        face = face_from_model(args.model)
        model, texture = face.model(), face.texture()
    results = []
    print(
        f"{'size':>10} {'scale':>5} {'fps':>7} {'deform':>8} {'normals':>8} {'draw+read':>10} {'p95 ms':>7}"
    )
    for spec in args.sizes.split(","):
        width, height = parse_size(spec)
        for scale in (float(s) for s in args.scales.split(",")):
            r = run_benchmark(width, height, args.frames, model=model, texture=texture, scale=scale)
            results.append(r.as_dict())
            print(
                f"{spec:>10} {scale:5.2f} {r.fps:7.1f} {r.deform_ms:8.2f} {r.normals_ms:8.2f} "
                f"{r.draw_read_ms:10.2f} {r.p95_ms:7.2f}",
                flush=True,
            )
    print(f"renderer: {results[0]['renderer'] if results else '?'}", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
