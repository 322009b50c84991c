"""The page's frame pacing (js/pacing.js) in headless Chromium: how many animation frames draw the face."""

from __future__ import annotations

from typing import Any

import pytest

from lipsynch.server import RelayServer, ServerConfig

from .browser import launch_chromium_async as launch_chromium

playwright_api = pytest.importorskip("playwright.async_api")

#: Drawn frames a second for animation frames every `interval` s (with a little jitter), over 10 s.
DRAWN = """async ([interval, stallAt]) => {
  const { FramePace } = await import(new URL("./js/pacing.js", location.href).href);
  const pace = new FramePace(30);
  let drawn = 0, burst = 0, run = 0, t = 0, k = 0;
  while (t < 10) {
    const stall = stallAt !== null && Math.abs(t - stallAt) < interval / 2 ? 0.2 : 0;
    t += interval * (1 + 0.1 * Math.sin(k++ * 1.7)) + stall;
    if (pace.due(t)) { drawn++; run++; burst = Math.max(burst, run); } else run = 0;
  }
  return { fps: drawn / t, burst };
}"""


async def in_page(script: str, *calls: object) -> list[Any]:
    """`script` evaluated in the relay's page once with each argument of `calls`, in turn."""
    async with RelayServer(ServerConfig(port=0)) as relay, playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()
            await page.goto(f"http://127.0.0.1:{relay.port}/")
            return [await page.evaluate(script, arg) for arg in calls]
        finally:
            await browser.close()


async def test_the_face_is_drawn_30_times_a_second_whatever_the_animation_rate() -> None:
    hzs = (120, 60, 44, 33, 25)
    *measured, stalled = await in_page(DRAWN, *([1 / hz, None] for hz in hzs), [1 / 60, 5.0])
    rates = dict(zip(hzs, measured, strict=True))
    print(rates, stalled)
    for hz in (120, 60):
        assert 29 <= rates[hz]["fps"] <= 30.5 and rates[hz]["burst"] == 1, rates  # every other frame or less
    assert 28 <= rates[44]["fps"] <= 30.5, rates  # two in three (skipping any frame sooner than a period: 22)
    assert rates[33]["fps"] >= 28 and rates[25]["fps"] >= 24, rates  # every frame when they come slower
    assert 29 <= stalled["fps"] <= 30.5 and stalled["burst"] <= 2, stalled  # no burst to catch up a stall


#: The sizes js/render_scale.js chooses for frames shown every `interval` s, one change at a time.
SCALES = """async (phases) => {
  const { RenderScale } = await import(new URL("./js/render_scale.js", location.href).href);
  const scale = new RenderScale(30);
  const seen = [];
  for (const [interval, seconds] of phases) {
    const at = [];
    for (let t = 0; t < seconds; t += interval) {
      const k = scale.shown(interval);
      if (k !== null) at.push([Math.round(t * 10) / 10, k]);
    }
    seen.push(at);
  }
  return { seen, summary: scale.summary(), note: scale.describe() };
}"""


async def test_the_face_is_drawn_smaller_while_its_frames_come_late() -> None:
    on_time, late, edge = await in_page(
        SCALES,
        [[1 / 30, 20]],
        # 20 fps: a size smaller each second to the smallest; then on time: back up, one size at a time
        [[0.05, 6], [1 / 30, 20]],
        # on the edge: 30 fps at a smaller size, 23 at the larger; a failed growth waits twice as long
        [[0.05, 1.5], [1 / 30, 6], [0.044, 0.5], [1 / 30, 6]],
    )
    print(on_time, late, edge)
    assert on_time["seen"] == [[]] and on_time["note"] is None and on_time["summary"]["frames_at"] == {"1": 1}
    down, up = late["seen"]
    assert [k for _, k in down] == [0.8, 0.64, 0.5] and 1 <= down[0][0] <= 2.5, down
    assert [k for _, k in up] == [0.64, 0.8, 1], up
    assert up[0][0] + 6 - down[-1][0] >= 3.9, late  # 4 s after the last step down, not at once
    assert late["note"] is None and late["summary"]["changes"] == 6
    grown, fell, regrown = edge["seen"][1:]
    assert [k for _, k in grown] == [1], edge  # 0.8 -> 1 after the 4 s hold
    assert [k for _, k in fell] == [0.8], edge  # too slow there: back to 0.8 ...
    assert regrown == [], edge  # ... and it waits 8 s now, not 4, before trying again
    assert "80 % size" in edge["note"], edge
