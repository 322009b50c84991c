"""latency.png: the distributions a person reads to judge a call's latency.

Four panels, drawn with Pillow (no plotting stack): mouth-to-ear over the
call's media time (a delay that grows shows as a rising line), the
mouth-to-ear histogram with its p50/p95 marks, the per-stage breakdown (p50 bars with
p95 whiskers), and the signed AV sync error histogram with the lip-sync
perception bounds of ITU-R BT.1359: audio leading the picture is noticed
from about 45 ms (a pose 45 ms older than the sound: error -45 ms), lagging
from about 125 ms (error +125 ms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from lipsynch.client.receiver.latency import LatencyLog, percentile

WIDTH, PANEL_H, MARGIN = 900, 260, 60
INK, GRID, BAR, MARK, WARN = (30, 30, 30), (215, 215, 215), (70, 120, 190), (200, 60, 40), (235, 160, 40)


def _font() -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=13)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _nice_step(raw: float) -> float:
    """1, 2 or 5 times a power of ten, the nearest above `raw`: ticks a person reads at a glance."""
    power: float = 10 ** math.floor(math.log10(max(raw, 1e-9)))
    for m in (1, 2, 5, 10):
        if m * power >= raw:
            return m * power
    return 10 * power


def _histogram(
    draw: ImageDraw.ImageDraw,
    top: int,
    values: Sequence[float],
    title: str,
    lo: float,
    hi: float,
    marks: dict[str, float],
    bounds: Sequence[float] = (),
) -> None:
    font = _font()
    left, right, bottom = MARGIN, WIDTH - 20, top + PANEL_H - 40
    draw.text((left, top + 4), title, fill=INK, font=font)
    plot_top = top + 28
    draw.line([(left, bottom), (right, bottom)], fill=INK)
    if hi <= lo:
        hi = lo + 1.0
    bins = 40
    counts = [0] * bins
    for v in values:
        k = int((min(max(v, lo), hi) - lo) / (hi - lo) * bins)
        counts[min(k, bins - 1)] += 1
    top_count = max(counts) or 1
    bw = (right - left) / bins
    for k, c in enumerate(counts):
        h = (bottom - plot_top) * c / top_count
        draw.rectangle([left + k * bw + 1, bottom - h, left + (k + 1) * bw - 1, bottom], fill=BAR)

    def x_of(v: float) -> float:
        return left + (min(max(v, lo), hi) - lo) / (hi - lo) * (right - left)

    for b in bounds:
        draw.line([(x_of(b), plot_top), (x_of(b), bottom)], fill=WARN, width=2)
    for i, (name, v) in enumerate(marks.items()):
        if math.isfinite(v):
            draw.line([(x_of(v), plot_top), (x_of(v), bottom)], fill=MARK, width=2)
            draw.text((x_of(v) + 4, plot_top + 14 * i), f"{name} {v:.1f} ms", fill=MARK, font=font)
    step = _nice_step((hi - lo) / 6)
    v = math.ceil(lo / step) * step
    while v <= hi + 1e-9:
        draw.line([(x_of(v), bottom), (x_of(v), bottom + 4)], fill=INK)
        draw.text((x_of(v) - 12, bottom + 6), f"{v:.0f}", fill=INK, font=font)
        v += step
    draw.text((right - 30, bottom + 20), "ms", fill=INK, font=font)


def _over_time(draw: ImageDraw.ImageDraw, top: int, media: Sequence[float], m2e: Sequence[float]) -> None:
    font = _font()
    left, right, bottom = MARGIN, WIDTH - 20, top + PANEL_H - 40
    plot_top = top + 28
    draw.text(
        (left, top + 4),
        "mouth-to-ear over the call (ms against media time, s); orange: 150 ms",
        fill=INK,
        font=font,
    )
    draw.line([(left, bottom), (right, bottom)], fill=INK)
    draw.line([(left, plot_top), (left, bottom)], fill=INK)
    if not media:
        return
    t_hi = max(media[-1], 1.0)
    v_hi = max([250.0] + [v * 1.1 for v in m2e])

    def xy(t: float, v: float) -> tuple[float, float]:
        return left + (right - left) * t / t_hi, bottom - (bottom - plot_top) * min(v, v_hi) / v_hi

    draw.line([xy(0, 150.0), xy(t_hi, 150.0)], fill=WARN, width=1)
    draw.line([xy(t, v) for t, v in zip(media, m2e, strict=True)], fill=BAR, width=2)
    step = _nice_step(v_hi / 5)
    v = 0.0
    while v <= v_hi + 1e-9:
        draw.text((left - 40, xy(0, v)[1] - 7), f"{v:.0f}", fill=INK, font=font)
        v += step
    step = _nice_step(t_hi / 10)
    t = 0.0
    while t <= t_hi + 1e-9:
        draw.line([(xy(t, 0)[0], bottom), (xy(t, 0)[0], bottom + 4)], fill=INK)
        draw.text((xy(t, 0)[0] - 8, bottom + 6), f"{t:.0f}", fill=INK, font=font)
        t += step


def _stages(draw: ImageDraw.ImageDraw, top: int, log: LatencyLog) -> None:
    font = _font()
    rows = [
        ("encode", log.interval("capture", "send")),
        ("network", log.interval("send", "receive")),
        ("jitter buffer", log.interval("receive", "playout")),
        ("render", log.render),
    ]
    rows = [(n, [v * 1000 for v in vals]) for n, vals in rows if vals]
    draw.text((MARGIN, top + 4), "per stage: p50 bar, p95 whisker (ms)", fill=INK, font=font)
    if not rows:
        return
    # A stage can come out below 0 (a packet played at a time stamped before it arrived, one clock
    # read against another under load): the axis then reaches below 0 and the bar starts at 0.
    lo = min(0.0, min(percentile(v, 50) for _, v in rows))
    hi = max(percentile(v, 95) for _, v in rows) * 1.15
    hi = hi if hi > lo else lo + 1.0
    left, right = MARGIN + 70, WIDTH - 20

    def x_of(ms: float) -> float:
        return left + (right - left) * (ms - lo) / (hi - lo)

    for i, (name, vals) in enumerate(rows):
        y = top + 34 + i * 48
        p50, p95 = percentile(vals, 50), percentile(vals, 95)
        draw.text((MARGIN - 50, y + 8), name, fill=INK, font=font)
        x0, x50, x95 = x_of(0.0), x_of(p50), x_of(p95)
        draw.rectangle([min(x0, x50), y, max(x0, x50), y + 26], fill=BAR)
        draw.line([(x50, y + 13), (x95, y + 13)], fill=INK, width=2)
        draw.line([(x95, y + 5), (x95, y + 21)], fill=INK, width=2)
        draw.text((max(x0, x95) + 6, y + 6), f"{p50:.1f} / {p95:.1f}", fill=INK, font=font)


def write_latency_png(path: str | Path, log: LatencyLog) -> None:
    image = Image.new("RGB", (WIDTH, 4 * PANEL_H), "white")
    draw = ImageDraw.Draw(image)
    for k in range(1, 4):
        draw.line([(0, k * PANEL_H), (WIDTH, k * PANEL_H)], fill=GRID, width=2)
    media, seconds = log.timeline()
    m2e = [v * 1000 for v in seconds]
    _over_time(draw, 0, media, m2e)
    top = PANEL_H
    _histogram(
        draw,
        top,
        m2e,
        f"mouth-to-ear latency, {len(m2e)} audio packets",
        0,
        max([250.0] + [v * 1.1 for v in m2e]),
        {"p50": percentile(m2e, 50), "p95": percentile(m2e, 95)},
        bounds=[150.0],
    )
    _stages(draw, top + PANEL_H, log)
    av = [v * 1000 for v in log.av_sync]
    _histogram(
        draw,
        top + 2 * PANEL_H,
        av,
        f"AV sync error (pose minus audio media time), {len(av)} frames; "
        "orange: noticeable (picture late 45 ms, early 125 ms)",
        -60,
        140,
        {"p50": percentile(av, 50), "p95 of |error|": percentile([abs(v) for v in av], 95)},
        bounds=[-45.0, 125.0],
    )
    image.save(path)
