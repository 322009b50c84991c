"""The call page as people see it, in a real call with a Python party (real relay, headless Chromium with
a fake microphone, the page's own recogniser): screenshots at a phone's size (390x844) and a desktop's
(1280x800), the phone's in dark too, saved to out/screenshots/ and checked for the basics (the face
inside the window and 4:3, no sideways scrolling, the connection indicator showing a state, its figures
reachable from the keyboard); the self-view moving with the page's own FUs and hidden by its button; and
axe-core runs (light and dark) that find no serious or critical accessibility violation. One page."""

from __future__ import annotations

import asyncio
import json
import shutil
import subprocess
import wave
from pathlib import Path
from typing import Any

import pytest

from .browser import launch_chromium_async as launch_chromium
from .web_support import CLIP, RelayProcess, start, stats, stop, wait_for

pytestmark = pytest.mark.slow
playwright_api = pytest.importorskip("playwright.async_api")

REPO = Path(__file__).resolve().parent.parent
SCREENSHOTS = REPO / "out" / "screenshots"
#: Where scripts/bootstrap.sh installs axe-core from the npm registry (.venv is the install's own folder).
AXE_INSTALLED = REPO / ".venv" / "npm" / "node_modules" / "axe-core" / "axe.min.js"
NPM_TIMEOUT = 120.0
#: The indicator's states once a call is under way (connecting and waiting come before).
CALL_STATES = ("good", "poor", "reconnecting")


@pytest.fixture(scope="module")
def axe(request: Any, tmp_path_factory: Any) -> Path:
    """axe-core's script: as the install step left it, else from the npm registry into pytest's cache."""
    if AXE_INSTALLED.exists():
        return AXE_INSTALLED
    if shutil.which("npm") is None:
        pytest.skip("npm is not installed: scripts/bootstrap.sh installs axe-core with it")
    cache = getattr(request.config, "cache", None)
    folder = Path(cache.mkdir("node-axe-core")) if cache else tmp_path_factory.mktemp("npm")
    script = folder / "node_modules" / "axe-core" / "axe.min.js"
    if not script.exists():
        try:
            done = subprocess.run(
                ["npm", "install", "--no-audit", "--no-fund", "--ignore-scripts", "--no-save",
                 "--prefix", str(folder), "axe-core@4"],
                capture_output=True, text=True, timeout=NPM_TIMEOUT,
            )  # fmt: skip
        except subprocess.TimeoutExpired:
            pytest.skip(f"npm install axe-core took more than {NPM_TIMEOUT:g} s")
        if done.returncode != 0:
            pytest.skip(f"npm install axe-core failed: {done.stderr.strip().splitlines()[-1:]}")
    return script


def looped_clip(path: Path, times: int) -> Path:
    """The test clip `times` over: the Python party talks for the whole test."""
    with wave.open(str(CLIP)) as src:
        params, frames = src.getparams(), src.readframes(src.getnframes())
    with wave.open(str(path), "wb") as out:
        out.setparams(params)
        out.writeframes(frames * times)
    return path


async def layout(page: Any) -> dict[str, Any]:
    """What the basics are checked on: the window, the page's width, the face's box and buffer."""
    return await page.evaluate("""() => {
        const box = (id) => { const r = document.getElementById(id).getBoundingClientRect();
                              return { x: r.x, y: r.y, w: r.width, h: r.height }; };
        const face = document.getElementById('face');
        return { width: innerWidth, height: innerHeight, scroll_width: document.documentElement.scrollWidth,
                 face: box('face'), buffer: [face.width, face.height],
                 inset: window.lipsynch.stats().self_view.inset,
                 badge: box('conn-badge'), state: document.getElementById('conn-badge').dataset.state,
                 label: document.getElementById('conn-label').textContent };
    }""")


def check_basics(shot: dict[str, Any], name: str) -> None:
    face = shot["face"]
    assert shot["scroll_width"] <= shot["width"], f"{name}: the page scrolls sideways: {shot}"
    assert face["w"] >= 0.8 * min(shot["width"], 640) and face["h"] > 100, (
        f"{name}: the face is small: {shot}"
    )
    assert face["x"] >= 0 and face["x"] + face["w"] <= shot["width"], (
        f"{name}: the face leaves the window: {shot}"
    )
    assert face["y"] >= 0 and face["y"] + face["h"] <= shot["height"], (
        f"{name}: the face leaves the window: {shot}"
    )
    assert abs(face["w"] / face["h"] - 4 / 3) < 0.01, f"{name}: the face is stretched: {shot}"
    buffer_w, buffer_h = shot["buffer"]
    assert abs(buffer_w / buffer_h - face["w"] / face["h"]) < 0.02, (
        f"{name}: the buffer's shape is not the face's"
    )
    x, y, w, h = shot["inset"]  # the self-view, in the face's drawing buffer
    assert 0 < x and x + w < buffer_w and 0 < y and y + h < buffer_h and w <= buffer_w / 3, f"{name}: {shot}"
    assert shot["state"] in CALL_STATES and shot["label"], (
        f"{name}: the indicator shows no call state: {shot}"
    )
    assert shot["badge"]["x"] + shot["badge"]["w"] <= shot["width"], (
        f"{name}: the indicator leaves the window"
    )


async def screenshot(page: Any, name: str) -> dict[str, Any]:
    await page.evaluate("new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")
    began = asyncio.get_running_loop().time()
    shot = await layout(page)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    await page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))
    print(name, f"({asyncio.get_running_loop().time() - began:.1f} s)", json.dumps(shot))
    check_basics(shot, name)
    return shot


async def axe_run(page: Any, script: Path) -> list[dict[str, Any]]:
    """axe-core's violations of the page as it is (WCAG 2.x A and AA rules, and its best practices)."""
    began = asyncio.get_running_loop().time()
    if not await page.evaluate("typeof window.axe !== 'undefined'"):
        await page.add_script_tag(path=str(script))
    result = await page.evaluate("""() => axe.run(document, { resultTypes: ['violations'] }).then((r) =>
        r.violations.map((v) => ({ id: v.id, impact: v.impact, help: v.help,
                                   nodes: v.nodes.map((n) => n.target.join(' ')).slice(0, 5) })))""")
    print(f"axe-core ran in {asyncio.get_running_loop().time() - began:.1f} s")
    return result  # type: ignore[no-any-return]


def serious(violations: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [v for v in violations if v["impact"] in ("serious", "critical")]


async def test_the_call_page_at_a_phone_and_a_desktop_light_and_dark(tmp_path: Path, axe: Path) -> None:
    talk = looped_clip(tmp_path / "talk.wav", 4)
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        token = relay.token_for("look")
        clock = asyncio.get_running_loop().time
        began = clock()
        # the Python party starts first: it waits for the page, and its start overlaps the browser's
        common = ("--server", relay.url, "--room", "look", "--token", token)
        party = await start(
            "call", *common, "--audio", str(talk), "--headless", "--party", "py", "--probe-every", "5"
        )
        browser = await launch_chromium(pw, fake_audio=CLIP)
        try:
            page = await browser.new_page()
            await page.set_viewport_size({"width": 1280, "height": 800})
            await page.goto(f"{relay.http}/?room=look&token={token}&name=tab")
            try:
                # the indicator's own figures too: it judges from 2 s of played sound and 5 probes on
                # (a loaded machine's page was in call, its tooltip still without them)
                joined = "s.state === 'in call' && s.audio_packets > 50 && s.mouth_to_ear_ms.count > 3"
                joined += " && s.connection && s.connection.frames > 0 && s.connection.m2e_p95_ms !== null"
                s = await wait_for(
                    page, f"{joined} && s.self_view && s.self_view.fus > 5 && s.self_view.ready", 60
                )
            except AssertionError:
                raise AssertionError(await stop(party)) from None
            print(f"in call after {clock() - began:.1f} s")
            desktop = await screenshot(page, "call-1280x800-light")
            announced = await page.locator("#conn-announce").inner_text()
            assert announced.startswith(("Good connection", "Poor connection")), announced

            # the indicator's figures from the keyboard: focus shows them, Escape hides them
            await page.locator("#conn-badge").focus()
            await page.keyboard.press("Shift+Tab")
            await page.keyboard.press("Tab")
            tooltip = page.locator("#conn-figures")
            assert await tooltip.is_visible()
            figures = await tooltip.inner_text()
            assert "mouth to ear" in figures.lower() and "loss" in figures, figures
            assert await page.locator("#conn-badge").get_attribute("aria-describedby") == "conn-figures"
            await page.keyboard.press("Escape")
            assert not await tooltip.is_visible()

            light = await axe_run(page, axe)
            print(f"first screenshot and axe run after {clock() - began:.1f} s")
            await page.set_viewport_size({"width": 390, "height": 844})
            phone = await screenshot(page, "call-390x844-light")
            await page.emulate_media(color_scheme="dark")
            await screenshot(page, "call-390x844-dark")
            dark = await axe_run(page, axe)

            # the self-view moves with the page's own FUs, and its button hides and shows it
            before = await stats(page)
            toggle = page.locator("#self-view-toggle")
            assert await toggle.get_attribute("aria-pressed") == "true"
            await toggle.click()
            assert await toggle.get_attribute("aria-pressed") == "false"
            hidden = await stats(page)
            await asyncio.sleep(0.5)
            assert (await stats(page))["self_view"]["frames"] == hidden["self_view"]["frames"]  # not drawn
            await toggle.press("Enter")
            assert await toggle.get_attribute("aria-pressed") == "true"
            after = await stats(page)
            print(f"done after {clock() - began:.1f} s")
        finally:
            await browser.close()
            await stop(party)
    print(
        "page:",
        json.dumps({k: after[k] for k in ("connection", "self_view", "display_fps", "mouth_to_ear_ms")}),
    )
    print("axe, light at 1280x800:", json.dumps(light))
    print("axe, dark at 390x844:", json.dumps(dark))
    assert not serious(light) and not serious(dark), (serious(light), serious(dark))
    assert before["self_view"]["poses"] >= 5 and before["self_view"]["fus"] > 5, before["self_view"]
    # a phone's window gives the face its width; a desktop's, what its height allows
    assert phone["face"]["w"] <= 390 and desktop["face"]["w"] > 640, (phone["face"], desktop["face"])
    assert s["display_fps"] > 0
