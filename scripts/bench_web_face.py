"""Frame rate of the face in headless Chromium, and the bytes its first load costs.

    .venv/bin/python scripts/bench_web_face.py [--seconds 5] [--size 640x480] [--json out.json]
    .venv/bin/python scripts/bench_web_face.py --split [--webgl swiftshader]   # a frame's parts

Serves server/web/static/ on 127.0.0.1, opens face/test.html in the system
Chromium (WebGL2 through ANGLE on SwiftShader, the CPU) and draws the
render benchmark's poses (a spoken phrase with a smile and blinks, a new
pose every frame) in a requestAnimationFrame loop. Prints the renderer, the
frame rate, the frame intervals, the JavaScript time per frame (deformation,
normals, upload and draw calls), the CPU time all the browser's processes spent per
frame (a figure that other jobs on the machine do not inflate much), and the
bytes of every face file the page loaded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from lipsynch.client.commands.face import parse_size  # noqa: E402
from lipsynch.client.measurement.render_benchmark import benchmark_poses  # noqa: E402
from tests.browser import WEBGL_ARGS, launch_chromium  # noqa: E402
from tests.static_server import serve_static  # noqa: E402

#: What the page's first load fetches for the face (test.html itself excluded).
FACE_FILES = (
    "face.js",
    "model.js",
    "camera.js",
    "redraw.js",
    "target.js",
    "face.json",
    "face.bin",
    "face.webp",
)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    k = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[k]


def descendants_cpu_seconds() -> float:
    """User + system CPU seconds used so far by every process below this one (the browser's)."""
    parents: dict[int, int] = {}
    times: dict[int, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(entry)] = int(fields[1])
        times[int(entry)] = (int(fields[11]) + int(fields[12])) / tick
    mine = {os.getpid()}
    grew = True
    while grew:
        before = len(mine)
        mine |= {pid for pid, parent in parents.items() if parent in mine}
        grew = len(mine) > before
    return sum(times.get(pid, 0.0) for pid in mine - {os.getpid()})


def measure(
    seconds: float, width: int, height: int, webgl: str | None = None, lod: float = 0, whole: bool = False
) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    poses = benchmark_poses(300)
    with serve_static() as url, sync_playwright() as playwright:
        context = launch_chromium(playwright, webgl=webgl)
        try:
            page = context.new_page()
            page.set_viewport_size({"width": width + 40, "height": height + 80})
            page.goto(f"{url}face/test.html?w={width}&h={height}&lod={lod}")
            info = page.evaluate("window.faceReady")
            drawn = page.evaluate(f"window.face.drawn({height})")
            page.evaluate("([poses, w]) => window.measureFps(poses, 1.0, w)", [poses, whole])  # warm up
            before = page.evaluate("window.redrawn()")
            cpu_before = descendants_cpu_seconds()
            run = page.evaluate("([poses, s, w]) => window.measureFps(poses, s, w)", [poses, seconds, whole])
            cpu = descendants_cpu_seconds() - cpu_before
            after = page.evaluate("window.redrawn()")
            loaded = page.evaluate(
                "() => performance.getEntriesByType('resource')"
                ".map(e => [e.name, e.transferSize, e.encodedBodySize])"
            )
        finally:
            context.close()
    files = {
        name.rsplit("/", 1)[-1]: {"transfer": transfer, "body": body}
        for name, transfer, body in loaded
        if name.rsplit("/", 1)[-1] in FACE_FILES
    }
    intervals, render_ms = run["intervals"], run["renderMs"]
    return {
        "renderer": info["renderer"],
        "vertices": info["vertices"],
        "triangles": info["triangles"],
        "lod": lod,
        "triangles_drawn": drawn,
        "width": width,
        "height": height,
        "frames": run["frames"],
        "seconds": run["seconds"],
        "fps": run["frames"] / run["seconds"],
        "interval_ms_p50": percentile(intervals, 50),
        "interval_ms_p95": percentile(intervals, 95),
        "js_ms_p50": percentile(render_ms, 50),
        "js_ms_p95": percentile(render_ms, 95),
        # the mean share of each frame's pixels drawn again (face/redraw.js; 1 with --whole)
        "redrawn_share": (after["share"] * after["frames"] - (before["share"] or 0) * before["frames"])
        / max(after["frames"] - before["frames"], 1),
        # every browser process (page, GPU, compositor), all cores, per frame drawn
        "browser_cpu_ms_per_frame": cpu * 1000 / max(run["frames"], 1),
        "load_average": os.getloadavg()[0],
        "files": files,
        "face_bytes": sum(f["transfer"] for f in files.values()),
    }


#: One frame's parts, each the median over `n` frames, synchronised with the GPU process by a
#: one-pixel readPixels: the muscles' deformation and the normals (JavaScript), a frame with a new
#: pose (deformation, upload, draw and the rasteriser's work), the same pose again (draw and
#: rasteriser only), and the same pose scissored to 2x2 pixels (the vertices and triangles). The whole
#: mesh and the call page's coarser one take turns frame by frame, so that both see the same load.
SPLIT_JS = """
([poses, n, lods]) => {
  const face = window.face, model = face.model, gl = document.getElementById("face").getContext("webgl2");
  const sync = () => gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  const time = (f) => { const t = performance.now(); f(); return performance.now() - t; };
  const parts = lods.map(() => ({ deform: [], normals: [], frame: [], same_pose: [], vertices: [] }));
  const scissored = (pose) => {
    gl.enable(gl.SCISSOR_TEST);
    gl.scissor(0, 0, 2, 2);
    face.render(pose, { whole: true });
    gl.disable(gl.SCISSOR_TEST);
  };
  for (const lod of lods) { face.setLod(lod); face.render(poses[0]); sync(); }
  for (let i = 0; i < n; i++) {
    lods.forEach((lod, k) => {
      const p = poses[i % poses.length], q = poses[(2 * i + k + 1) % poses.length], part = parts[k];
      face.setLod(lod);
      part.deform.push(time(() => model.deform(p)));
      part.normals.push(time(() => model.computeNormals(model.positions)));
      part.frame.push(time(() => { face.render(q, { whole: true }); sync(); }));
      part.same_pose.push(time(() => { face.render(q, { whole: true }); sync(); }));
      part.vertices.push(time(() => { scissored(q); sync(); }));
    });
  }
  const median = (v) => v.sort((a, b) => a - b)[v.length >> 1];
  return parts.map((part, k) => {
    face.setLod(lods[k]);
    const out = {};
    for (const [name, v] of Object.entries(part)) out[name] = Math.round(10 * median(v)) / 10;
    return { lod: lods[k], ...out, triangles: face.drawn(gl.drawingBufferHeight) };
  });
}
"""
SPLIT_SIZES = ((400, 300), (320, 240), (256, 192), (200, 150))


def frame_split(webgl: str | None, frames: int = 40) -> list[dict[str, Any]]:
    """The frame's cost split (SPLIT_JS) at the call page's sizes on a CPU renderer (its default,
    400x300, and the smaller ones it steps down to), with the whole mesh and as the call page draws."""
    from playwright.sync_api import sync_playwright

    poses = benchmark_poses(120)
    rows = []
    with serve_static() as url, sync_playwright() as playwright:
        context = launch_chromium(playwright, webgl=webgl)
        try:
            for width, height in SPLIT_SIZES:
                page = context.new_page()
                page.set_viewport_size({"width": width + 40, "height": height + 80})
                page.goto(f"{url}face/test.html?w={width}&h={height}")
                page.evaluate("window.faceReady")
                split = page.evaluate(SPLIT_JS, [poses, frames, [0, 1.6]])
                rows += [{"size": f"{width}x{height}", **r} for r in split]
                page.close()
        finally:
            context.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=5.0, help="length of the measured loop (default 5)")
    parser.add_argument("--size", default="640x480", help="canvas size (default 640x480)")
    parser.add_argument(
        "--webgl",
        choices=sorted(WEBGL_ARGS),
        default=None,
        help="WebGL backend (default: tests/browser.py's, mesa unless LIPSYNCH_WEBGL says)",
    )
    parser.add_argument(
        "--lod",
        type=float,
        default=0,
        metavar="PIXELS",
        help="draw as the call page does, vertices within PIXELS merged (face.js LOD_PIXELS, 1.6;"
        " default 0: the whole mesh)",
    )
    parser.add_argument(
        "--whole",
        action="store_true",
        help="draw every frame whole (as before the face kept its last frame and drew only what changed)",
    )
    parser.add_argument("--json", metavar="PATH", help="also write the result as JSON")
    parser.add_argument(
        "--split",
        action="store_true",
        help="instead: a frame's cost split at the call page's sizes, whole mesh and coarser (SPLIT_JS)",
    )
    args = parser.parse_args(argv)
    if args.split:
        rows = frame_split(args.webgl)
        print(f"load average {os.getloadavg()[0]:.1f}; ms, medians; frame = deform + upload + draw + GPU")
        heads = ("size", "mesh", "triangles", "deform", "normals", "frame", "same pose", "2x2")
        print(" ".join(f"{h:<9}" if i < 2 else f"{h:>9}" for i, h in enumerate(heads)))
        for r in rows:
            mesh = "coarser" if r["lod"] else "whole"
            cells = (r["triangles"], r["deform"], r["normals"], r["frame"], r["same_pose"], r["vertices"])
            print(f"{r['size']:<9} {mesh:<9} " + " ".join(f"{c:>9}" for c in cells))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
        return 0
    if not 0.5 <= args.seconds <= 600:
        print("bench_web_face: --seconds must be between 0.5 and 600", file=sys.stderr)
        return 2
    width, height = parse_size(args.size)
    r = measure(args.seconds, width, height, args.webgl, args.lod, args.whole)
    mesh = f"{r['vertices']} vertices, {r['triangles']} triangles"
    rows = [
        ("renderer", r["renderer"]),
        ("mesh", mesh if not args.lod else f"{mesh}, as the call page draws it {r['triangles_drawn']}"),
        ("canvas", f"{width}x{height}"),
        ("frames / seconds", f"{r['frames']} / {r['seconds']:.2f}"),
        ("fps", f"{r['fps']:.1f}"),
        ("frame interval p50 / p95", f"{r['interval_ms_p50']:.1f} / {r['interval_ms_p95']:.1f} ms"),
        ("JS per frame p50 / p95", f"{r['js_ms_p50']:.1f} / {r['js_ms_p95']:.1f} ms"),
        ("share of a frame drawn", f"{r['redrawn_share']:.2f} (mean; 1: every frame whole)"),
        ("browser CPU per frame", f"{r['browser_cpu_ms_per_frame']:.1f} ms (all its processes and cores)"),
        ("machine load average", f"{r['load_average']:.1f}"),
    ]
    rows += [(f"  {name}", f"{f['transfer']:,} bytes") for name, f in sorted(r["files"].items())]
    rows.append(("face, first load", f"{r['face_bytes']:,} bytes"))
    for name, value in rows:
        print(f"{name:<26} {value}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
