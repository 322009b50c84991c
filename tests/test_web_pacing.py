"""The page's frame pacing (js/pacing.js) in headless Chromium: how many animation frames draw the face."""

from __future__ import annotations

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


async def test_the_face_is_drawn_30_times_a_second_whatever_the_animation_rate() -> None:
    async with RelayServer(ServerConfig(port=0)) as relay, playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()
            await page.goto(f"http://127.0.0.1:{relay.port}/")
            rates = {hz: await page.evaluate(DRAWN, [1 / hz, None]) for hz in (120, 60, 44, 33, 25)}
            stalled = await page.evaluate(DRAWN, [1 / 60, 5.0])
        finally:
            await browser.close()
    print(rates, stalled)
    for hz in (120, 60):
        assert 29 <= rates[hz]["fps"] <= 30.5 and rates[hz]["burst"] == 1, rates  # every other frame or less
    assert 28 <= rates[44]["fps"] <= 30.5, rates  # two in three (skipping any frame sooner than a period: 22)
    assert rates[33]["fps"] >= 28 and rates[25]["fps"] >= 24, rates  # every frame when they come slower
    assert 29 <= stalled["fps"] <= 30.5 and stalled["burst"] <= 2, stalled  # no burst to catch up a stall
