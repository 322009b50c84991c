"""The render-rate measure: deformation + normals + draw + read-back, frame by frame.

Poses come from the paper's interpolation over a spoken phrase (so every
frame differs, as in a call), with a blink and a smile mixed in.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from lipsynch.client.face.model import FaceModel
from lipsynch.client.face.renderer import FaceRenderer
from lipsynch.common.expressions import combine, expression_pose
from lipsynch.common.muscles import Pose
from lipsynch.common.timeline import Timeline, parse_fu_spec, spans_from_durations

PHRASE = (
    "rest:0.2 n:0.1 AW:0.4 w:0.1 IY:0.25 m:0.12 UW:0.3 v:0.1 AA:0.3 l:0.1 OW:0.35 "
    "s:0.15 EY:0.3 p:0.1 AE:0.3 t:0.1 rest:0.2"
)


@dataclass(frozen=True)
class RenderBenchmark:
    width: int
    height: int
    frames: int
    seconds: float
    fps: float  # frames / wall seconds over the whole run
    fps_median: float  # 1000 / median frame time: less sensitive to other processes on the machine
    deform_ms: float  # mean per frame: muscles, jaw, lids
    normals_ms: float
    draw_read_ms: float  # upload, draw, and read the pixels back
    p50_ms: float
    p95_ms: float
    renderer: str
    scale: float = 1.0  # the share of each side drawn before the frame is stretched (receiver.render_scale)

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def benchmark_poses(count: int, fps: float = 30.0) -> list[Pose]:
    timeline = Timeline(spans_from_durations(parse_fu_spec(PHRASE)), fps)
    length = timeline.spans[-1].end
    poses = []
    for i in range(count):
        t = (i / fps) % length
        pose = timeline.pose_at(t)
        overlays = [expression_pose("smile", 0.5 + 0.5 * np.sin(t))]
        if (i % 90) < 6:
            overlays.append(expression_pose("blink", 1.0 - abs(i % 90 - 3) / 3))
        poses.append(combine(pose, overlays))
    return poses


def run_benchmark(
    width: int = 640,
    height: int = 480,
    frames: int = 300,
    warmup: int = 10,
    progress: Callable[[int, int], None] | None = None,
    model: FaceModel | None = None,
    texture: np.ndarray | None = None,
    scale: float = 1.0,
) -> RenderBenchmark:
    """`model` and `texture`: a fitted face instead of the default head; `scale`: drawn smaller and
    stretched (the read-back is then of the stretched frame, as a window shows it)."""
    poses = benchmark_poses(frames + warmup)
    with FaceRenderer(width, height, model=model, texture=texture) as renderer:
        renderer.set_scale(scale)
        model = renderer.model
        for pose in poses[:warmup]:
            renderer.render(pose)
        deform = normals = draw = 0.0
        per_frame = []
        start = time.perf_counter()
        for i, pose in enumerate(poses[warmup:]):
            t0 = time.perf_counter()
            positions = model.deform(pose)
            t1 = time.perf_counter()
            n = model.normals(positions)
            t2 = time.perf_counter()
            renderer.draw_and_read(positions, n)
            t3 = time.perf_counter()
            deform += t1 - t0
            normals += t2 - t1
            draw += t3 - t2
            per_frame.append(t3 - t0)
            if progress is not None and (i + 1) % 50 == 0:
                progress(i + 1, frames)
        seconds = time.perf_counter() - start
        name = renderer.gl_renderer
    ms = np.array(per_frame) * 1000
    return RenderBenchmark(
        width,
        height,
        frames,
        seconds,
        frames / seconds,
        1000.0 / float(np.percentile(ms, 50)),
        deform / frames * 1000,
        normals / frames * 1000,
        draw / frames * 1000,
        float(np.percentile(ms, 50)),
        float(np.percentile(ms, 95)),
        name,
        renderer.scale,
    )
