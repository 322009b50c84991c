"""The page under bad input and faults: wrong token, room full, relay down, relay restarted mid-call,
no WebCodecs, no WebGL2. A clear message on the page, and reconnection as in the Python client."""

from __future__ import annotations

from pathlib import Path

import pytest
import websockets

from lipsynch.common import wire

from .browser import launch_chromium_async as launch_chromium
from .conftest import free_port
from .web_support import RelayProcess, wait_for

pytestmark = pytest.mark.slow
playwright_api = pytest.importorskip("playwright.async_api")


async def messages(page) -> str:
    return await page.locator("#messages").inner_text()


async def test_refusals_and_an_unreachable_relay_are_told_on_the_page(tmp_path: Path) -> None:
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()
            await page.goto(f"{relay.http}/?room=r1&token=wrong-token&name=tab&mic=0")
            s = await wait_for(page, "s.state === 'failed'")
            assert "server refused the call: token is not a JWT" in s["detail"] and "(4001)" in s["detail"]
            assert "token is not a JWT" in await messages(page)
            assert s["notice"]["kind"] == "token_refused" and "copy the whole link" in s["notice"]["text"]
            assert await page.get_by_role("alert").inner_text() == s["notice"]["text"]
            wrong_room = relay.token_for("another")
            await page.goto(f"{relay.http}/?room=r1&token={wrong_room}&name=tab&mic=0")
            s = await wait_for(page, "s.state === 'failed'")
            assert "(4001)" in s["detail"] and "room" in s["detail"], s
            assert s["notice"]["kind"] == "token_refused" and "for a different room" in s["notice"]["text"]

            token = relay.token_for("full")
            hello = wire.Hello("full", token, "python")
            async with websockets.connect(relay.url) as a, websockets.connect(relay.url) as b:
                for ws in (a, b):
                    await ws.send(wire.encode(hello))
                    await ws.recv()
                await page.goto(f"{relay.http}/?room=full&token={token}&name=tab&mic=0")
                s = await wait_for(page, "s.state === 'failed'")
            assert "already has two parties" in s["detail"] and "(4003)" in s["detail"], s
            assert s["notice"]["kind"] == "room_full", s

            down = f"ws://127.0.0.1:{free_port()}/ws"
            await page.goto(f"{relay.http}/?room=r1&token={token}&name=tab&mic=0&server={down}")
            await wait_for(page, "s.state === 'connecting' && s.detail.includes('trying again')", 5)
            s = await wait_for(page, "s.state === 'failed'", 15)
            assert f"cannot reach the relay at {down}" in s["detail"], s
            assert s["notice"]["kind"] == "relay_unreachable", s
        finally:
            await browser.close()


async def test_a_relay_restart_mid_call_reconnects_the_page(tmp_path: Path) -> None:
    relay = await RelayProcess(tmp_path).start()
    async with playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()
            await page.goto(f"{relay.http}/?room=r1&token={relay.token_for('r1')}&name=tab&mic=0")
            await wait_for(page, "s.state === 'waiting for the peer'")
            await relay.stop()
            await wait_for(page, "s.state === 'reconnecting'", 10)
            relay = await RelayProcess(tmp_path, relay.port).start()  # same port, same secret
            s = await wait_for(page, "s.state === 'waiting for the peer' && s.reconnects === 1", 15)
            assert s["errors"] == [] and s["notice"] is None
        finally:
            await browser.close()
            await relay.stop()


async def test_a_browser_without_webcodecs_or_webgl2_is_told_what_is_missing(tmp_path: Path) -> None:
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        try:
            url = f"{relay.http}/?room=r1&token={relay.token_for('r1')}&name=tab&mic=0"
            page = await browser.new_page()
            await page.add_init_script("delete window.AudioDecoder; delete window.AudioEncoder;")
            await page.goto(url)
            s = await wait_for(page, "s.state === 'unsupported'")
            assert "WebCodecs AudioDecoder" in s["detail"] and "WebCodecs AudioEncoder" in s["detail"]
            assert "lacks WebCodecs AudioDecoder, WebCodecs AudioEncoder" in await messages(page)

            page = await browser.new_page()
            await page.add_init_script("""
                const original = HTMLCanvasElement.prototype.getContext;
                HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
                  return kind === "webgl2" ? null : original.call(this, kind, ...rest);
                };""")
            await page.goto(url)
            s = await wait_for(page, "s.state === 'waiting for the peer' && s.face.startsWith('no face')")
            assert "WebGL2" in s["face"] and "WebGL2" in await messages(page)
        finally:
            await browser.close()
