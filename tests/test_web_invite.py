"""The invite link in a browser: the link `lipsynch token --url` prints joins its room, the address bar
then holds no token (a reload of the tab still joins; another tab given the address does not), and an
expired token, a refused one and a full room are told in plain words in the page's alert region."""

from __future__ import annotations

import asyncio
import re
import time
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import pytest
import websockets

from lipsynch.common import wire
from lipsynch.server.auth.cli import invite_link
from lipsynch.server.auth.keys import load_key_source
from lipsynch.server.auth.tokens import mint_token

from .browser import launch_chromium_async as launch_chromium
from .web_support import LIPSYNCH, RelayProcess, stats, wait_for

pytestmark = pytest.mark.slow
playwright_api = pytest.importorskip("playwright.async_api")

#: What the link adds to the page's address: no microphone, and the relay's analyst rather than the page's
#: recogniser (nothing here needs FUs, and the page then joins without loading the recogniser).
PAGE_OPTIONS = "?mic=0&analysis=analyst"
EXPIRED = "This invite link has expired. Ask the person who sent you the link for a new one."


async def lipsynch_token(*args: str) -> str:
    proc = await asyncio.create_subprocess_exec(
        *LIPSYNCH, "token", *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    assert proc.returncode == 0, err.decode()
    return out.decode().strip()


def query(url: str) -> dict[str, list[str]]:
    return parse_qs(urlsplit(url).query)


async def alert(page: Any) -> tuple[str, str]:
    """(kind, text) of the page's alert region: what a screen reader announces."""
    region = page.get_by_role("alert")
    return await region.get_attribute("data-kind"), await region.inner_text()


async def test_the_printed_invite_link_joins_and_the_address_bar_keeps_no_token(tmp_path: Path) -> None:
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        link = await lipsynch_token("r1", "--party", "ada", "--url", f"{relay.http}/{PAGE_OPTIONS}",
                                    "--key-file", str(relay.secret_file))  # fmt: skip
        token = query(link)["token"][0]
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()
            await page.goto(link)
            await wait_for(page, "s.state === 'waiting for the peer'")
            assert token not in page.url and "token" not in query(page.url)
            assert query(page.url) == {"mic": ["0"], "analysis": ["analyst"], "room": ["r1"], "name": ["ada"]}
            assert urlsplit(page.url)[:3] == urlsplit(link)[:3]

            async with websockets.connect(relay.url) as python:  # the other party meets ada in r1
                await python.send(wire.encode(wire.Hello("r1", relay.token_for("r1"), "python")))
                welcome, joined = wire.parse(await python.recv()), wire.parse(await python.recv())
                assert isinstance(welcome, wire.Welcome) and welcome.peer_present
                assert isinstance(joined, wire.PeerJoined) and joined.party == "ada"
                await wait_for(page, "s.state === 'in call' && s.peer === 'python' && s.notice === null")

                await page.reload()  # the tab kept the token: it joins again
                assert token not in page.url
                await wait_for(page, "s.state === 'in call' && s.peer === 'python'")
                assert token not in page.url
                assert await page.evaluate("sessionStorage.getItem('lipsynch.token.r1')") == token

            other = await browser.new_page()  # the address, copied into another tab, carries no token
            await other.goto(page.url)
            await other.locator("#join").wait_for(state="visible")
            assert await other.locator("#join input[name=room]").input_value() == "r1"
            assert await other.locator("#join input[name=token]").input_value() == ""
            assert (await stats(other))["state"] == "asking for the room"
        finally:
            await browser.close()


async def test_an_expired_or_refused_token_and_a_full_room_are_told_in_plain_words(tmp_path: Path) -> None:
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        key = load_key_source(relay.secret_file).ring.signing_key()
        page_url = f"{relay.http}/{PAGE_OPTIONS}"
        expired = mint_token(key, "r1", "ada", ttl=60, now=time.time() - 3600)
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()
            await page.goto(invite_link(page_url, "r1", expired, "ada"))
            s = await wait_for(page, "s.state === 'failed'")
            assert s["notice"] == {"kind": "token_expired", "text": EXPIRED}
            assert await alert(page) == ("token_expired", EXPIRED)
            assert "token expired (4001)" in s["detail"]  # the technical line stays in the messages
            assert expired not in page.url
            await page.reload()  # the refused token was forgotten: the page asks for a new one
            await page.locator("#join").wait_for(state="visible")
            assert await page.locator("#join input[name=room]").input_value() == "r1"

            await page.goto(invite_link(page_url, "r1", mint_token(key, "r1", "bob"), "ada"))
            s = await wait_for(page, "s.state === 'failed'")
            kind, text = await alert(page)
            assert kind == "token_refused"
            assert text.startswith("This invite link was not accepted: it was made out to someone else")

            token = relay.token_for("full")
            hello = wire.Hello("full", token, "python")
            async with websockets.connect(relay.url) as a, websockets.connect(relay.url) as b:
                for ws in (a, b):
                    await ws.send(wire.encode(hello))
                    await ws.recv()
                await page.goto(invite_link(page_url, "full", token, "ada"))
                s = await wait_for(page, "s.state === 'failed'")
            kind, text = await alert(page)
            assert kind == "room_full" and s["notice"]["text"] == text
            assert text.startswith("This call is full: two people are already in it")
            assert "(4003)" in s["detail"]
            kept = await page.evaluate("sessionStorage.getItem('lipsynch.token.full')")
            assert kept == token  # a full room is not the token's fault: a reload tries again

            for text in (EXPIRED, *[n["text"] for n in await explained(page)]):
                assert not re.search(r"\d{3,}|token|relay|JWT", text), text  # plain words: no codes or jargon
        finally:
            await browser.close()


async def explained(page: Any) -> list[dict[str, str]]:
    """The notices `js/notices.js` gives for each way a call stops (the relay that went away included,
    whose 30 s of retrying a test does not wait for)."""
    notices = await page.evaluate("""
      import(new URL('js/notices.js', document.baseURI).href).then(({ explain }) => [
        explain({ phase: 'lost', code: 1006 }),
        explain({ phase: 'lost', code: 1001, reason: 'server shutting down' }),
        explain({ phase: 'unreachable', code: 1006 }),
        explain({ phase: 'refused', code: 4003, reason: 'room r already has two parties' }),
        explain({ phase: 'refused', code: 4001, reason: 'token expired' }),
        explain({ phase: 'refused', code: 4001, reason: 'token has a bad signature' }),
        explain({ phase: 'refused', code: 4001, reason: 'token is for another room' }),
        explain({ phase: 'closed', code: 4011, reason: 'token revoked' }),
        explain({ phase: 'refused', code: 4503, reason: 'server has too many rooms' }),
    ])""")
    kinds = [n["kind"] for n in notices]
    assert kinds == ["relay_gone", "relay_gone", "relay_unreachable", "room_full", "token_expired",
                     "token_refused", "token_refused", "token_refused", "server_busy"]  # fmt: skip
    assert notices[0]["text"].startswith("The connection to the call server was lost and has not come back")
    assert "different room" in notices[6]["text"] and "withdrawn" in notices[7]["text"]
    return notices  # type: ignore[no-any-return]
