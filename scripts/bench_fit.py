"""The fit's targets: proportions kept, lips closed and open, size on the wire, render rate.

    .venv/bin/python scripts/bench_fit.py [PHOTO ...] [--json]

For each photo (default: tests/data/photos/astronaut.jpg) it fits the head,
renders the fitted face at 640x480, and prints a table: each proportion
(over the eye distance) measured by the checking detector on the photo and
on the render, and their difference (target within 10 %); the face's size
in the frame against the default head's; the mouth opening in pixels for
p, b, m, rest (target 0) and AA; the .face file's size (target <= 60 kB);
and the render rate of the fitted face (deform + draw + read-back).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT_PHOTO = REPO / "tests" / "data" / "photos" / "astronaut.jpg"


def measure(photo_path: Path, frames: int) -> dict[str, object]:
    from lipsynch.client.face import FaceRenderer
    from lipsynch.client.face.photo import face_from_photo, load_photo
    from lipsynch.client.face.proportions import PROPORTIONS, check_fit
    from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
    from lipsynch.client.measurement.render_benchmark import run_benchmark
    from lipsynch.common.fu import key_positions

    t0 = time.perf_counter()
    face = face_from_photo(photo_path)
    fit_s = time.perf_counter() - t0
    with FaceRenderer(640, 480, model=face.model(), texture=face.texture()) as r:
        fitted = r.render({})
        openings = {}
        for fu in ("p", "b", "m", "rest", "AA"):
            positions = key_positions(fu).positions
            assert positions is not None
            openings[fu] = mouth_opening_px(r.render(positions[0]))
    with FaceRenderer(640, 480) as r:
        default = r.render({})
    check = check_fit(load_photo(photo_path), fitted, default)
    bench = run_benchmark(640, 480, frames, model=face.model(), texture=face.texture())
    return {
        "photo": str(photo_path),
        "fit_seconds": round(fit_s, 2),
        "model_bytes": len(face.data),
        "proportions": check.as_dict(),
        "max_error": max(abs(e) for e in check.errors().values()),
        "face_size_vs_default": check.eye_distance_px / check.default_eye_distance_px,
        "mouth_opening_px": openings,
        "render_fps": round(bench.fps, 1),
        "render_fps_median": round(bench.fps_median, 1),
        "names": list(PROPORTIONS),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("photos", nargs="*", type=Path, default=[DEFAULT_PHOTO])
    parser.add_argument("--frames", type=int, default=200, help="render benchmark frames (default 200)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON, last line")
    args = parser.parse_args()
    results = []
    for path in args.photos:
        print(f"fitting {path}", file=sys.stderr)
        r = measure(path, args.frames)
        results.append(r)
        p = r["proportions"]
        assert isinstance(p, dict)
        print(f"\n{path.name}: fit {r['fit_seconds']} s, model {r['model_bytes']} bytes")
        print(f"{'proportion (/ eye distance)':<30}{'photo':>8}{'render':>8}{'error':>8}{'default':>9}")
        for name in r["names"]:  # type: ignore[attr-defined]
            print(
                f"{name:<30}{p['photo'][name]:>8.3f}{p['render'][name]:>8.3f}"
                f"{100 * p['error'][name]:>7.1f}%{p['default_head'][name]:>9.3f}"
            )
        print(f"{'face size vs the default head':<30}{r['face_size_vs_default']:>24.3f}")
        openings = r["mouth_opening_px"]
        assert isinstance(openings, dict)
        print("mouth opening px              " + "  ".join(f"{k} {v:g}" for k, v in openings.items()))
        print(
            f"render 640x480                {r['render_fps']} fps "
            f"(median frame: {r['render_fps_median']} fps)"
        )
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
