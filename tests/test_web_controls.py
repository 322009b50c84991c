"""The call page's controls in a real call: headless Chromium (its fake microphones playing a LibriVox
clip) against a real relay and a real Python party. Mute stops the page's audio and FUs at once and the
Python party says so; unmute resumes them; Leave closes with 1000 and the Python party sees the page
leave; Rejoin joins the room again with the same token; the microphone list offers Chromium's fake
microphones and the one chosen is the one captured; a second page, the peer after the rejoin, shows the
first one's mute (its mark, and the mouth at rest). One call for all of it: a page costs seconds."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any
from urllib.request import urlopen

import pytest

from .browser import launch_chromium_async as launch_chromium
from .web_support import (
    CLIP,
    RelayProcess,
    face_opening,
    finish,
    output,
    start,
    stats,
    stop,
    two_windows,
    wait_for,
)

pytestmark = pytest.mark.slow
playwright_api = pytest.importorskip("playwright.async_api")

#: The requirement: nothing the page sends after a click on Mute reaches the relay later than this (s).
MUTE_STOPS_WITHIN = 0.1


def relay_counts(relay: RelayProcess) -> dict[str, float]:
    """Frames the relay received so far, by message type (its /metrics)."""
    text = urlopen(f"{relay.http}/metrics", None, 5).read().decode()
    counts: dict[str, float] = {}
    for line in text.splitlines():
        if line.startswith("lipsynch_messages_received_total{"):
            kind = line.split('type="', 1)[1].split('"', 1)[0]
            counts[kind] = counts.get(kind, 0.0) + float(line.split()[-1])
    return counts


async def counts(relay: RelayProcess) -> dict[str, float]:
    return await asyncio.to_thread(relay_counts, relay)


async def controls(page: Any) -> dict[str, Any]:
    return await page.evaluate("window.lipsynch.call.controls.summary()")  # type: ignore[no-any-return]


async def said(proc: asyncio.subprocess.Process, text: str, timeout: float = 15.0) -> str:
    """Wait until the Python party's output says `text`; its output then."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while text not in (log := output(proc)):
        if loop.time() > deadline or proc.returncode is not None:
            raise AssertionError(f"the Python party never said {text!r}:\n{log}")
        await asyncio.sleep(0.1)
    return log


async def grows(
    relay: RelayProcess, kind: str, by: float, timeout: float = 20.0, first: float | None = None
) -> float:
    """Wait until the relay has received `by` more frames of `kind` than `first` (default: now)."""
    loop = asyncio.get_running_loop()
    if first is None:
        first = (await counts(relay)).get(kind, 0.0)
    deadline = loop.time() + timeout
    while (now := (await counts(relay)).get(kind, 0.0)) < first + by:
        if loop.time() > deadline:
            raise AssertionError(f"the relay got {now - first:.0f} more {kind} frames, expected {by:.0f}")
        await asyncio.sleep(0.1)
    return now


async def after_click(relay: RelayProcess, seconds: float) -> list[tuple[float, dict[str, float]]]:
    """The relay's counts, polled for `seconds` (wall time of each poll, counts)."""
    series = []
    loop = asyncio.get_running_loop()
    until = loop.time() + seconds
    while loop.time() < until:
        series.append((time.time(), await counts(relay)))
        await asyncio.sleep(0.02)
    return series


def settled(series: list[tuple[float, dict[str, float]]], kind: str, since: float) -> float:
    """Seconds after `since` of the first poll that saw the final count of `kind`: by then every frame
    of it had reached the relay."""
    final = series[-1][1].get(kind, 0.0)
    return next(wall for wall, c in series if c.get(kind, 0.0) == final) - since


async def test_mute_leave_rejoin_and_the_microphone_choice(tmp_path: Path) -> None:
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        token = relay.token_for("c1")
        common = ["--server", relay.url, "--room", "c1", "--token", token, "--headless"]
        # It only receives: every frame the relay counts is the page's.
        party = await start("call", *common, "--party", "py")
        browser = await launch_chromium(pw, fake_audio=CLIP)
        try:
            page, peer = await two_windows(browser)  # a page to rejoin with, visible to draw its face
            await page.goto(f"{relay.http}/?room=c1&token={token}&name=tab")
            flowing = "s.state === 'in call' && s.mic.startsWith('on') && (s.analysis.batches || 0) >= 3"
            await wait_for(page, flowing, 90)

            # Every control is a real button or list with a name.
            group = page.get_by_role("group", name="Call controls")
            for name in ("Mute your microphone", "Leave the call", "Smile (1)", "Surprise (2)", "Frown (3)",
                         "Sadness (4)", "Anger (5)", "Blink (6)"):  # fmt: skip
                assert await group.get_by_role("button", name=name, exact=True).count() == 1, name
            for name in ("Microphone", "Speaker"):
                assert await group.get_by_role("combobox", name=name).count() == 1, name
            mute = page.locator("#mute")
            assert await mute.get_attribute("aria-pressed") == "false"

            # Mute from the keyboard (M): nothing more reaches the relay, and the Python party says so.
            await page.locator("body").press("m")
            series = await after_click(relay, 1.0)
            c = await controls(page)
            assert c["muted"] and await mute.get_attribute("aria-pressed") == "true", c
            click = c["changes"][-1]
            final = series[-1][1]
            before = 1000 * (click["wall"] - click["last_audio_wall"])
            there = 1000 * settled(series, "audio", click["wall"])
            print(
                f"mute: the page's last packet went {before:.0f} ms before the click; {click['packets']} "
                f"packets and {click['fu_batches']} FU batches sent by then, {final.get('audio', 0):.0f} and "
                f"{final.get('fus', 0):.0f} at the relay, all there by its poll {there:.0f} ms later"
            )
            # Nothing sent after the click: the relay's totals are what the page had sent by then ...
            assert final.get("audio", 0) == click["packets"], (final, click)
            assert final.get("fus", 0) == click["fu_batches"], (final, click)
            # ... and every poll from 100 ms after the click on saw those totals.
            late = [(wall, seen) for wall, seen in series if wall >= click["wall"] + MUTE_STOPS_WITHIN]
            media = [(wall, seen.get("audio"), seen.get("fus")) for wall, seen in late]
            assert late and all(a == final.get("audio") and f == final.get("fus") for _, a, f in media), media
            await said(party, "peer muted its microphone")

            # Unmute with the button, from the keyboard: audio and FUs flow again.
            await mute.focus()
            await page.keyboard.press("Enter")
            assert await mute.get_attribute("aria-pressed") == "false"
            await grows(relay, "audio", 25)
            await grows(relay, "fus", 1)
            await said(party, "peer unmuted its microphone")

            # An expression button, from the keyboard.
            expr = (await counts(relay)).get("expr", 0.0)
            await page.get_by_role("button", name="Smile (1)").focus()
            await page.keyboard.press("Space")
            await grows(relay, "expr", 1, first=expr)

            # Leave: close code 1000, and the Python party sees the page go (and ends its call).
            leave = page.locator("#leave")
            await leave.focus()
            await page.keyboard.press("Enter")
            s = await wait_for(page, "s.state === 'closed'")
            c = await controls(page)
            assert c["left"] and c["closes"][-1]["code"] == 1000, c
            assert await leave.inner_text() == "Rejoin"
            assert await leave.get_attribute("aria-label") == "Rejoin the call"
            log = await finish(party, 30)
            assert "peer left (peer said bye: left the call)" in log and "ended (peer left)" in log, log

            # Rejoin with the same token; a second page (no microphone) joins as the peer and hears it.
            await leave.focus()
            await page.keyboard.press("Enter")
            await wait_for(page, "s.state === 'waiting for the peer'", 15)
            await peer.goto(f"{relay.http}/?room=c1&token={token}&name=peer&mic=0")
            await wait_for(page, "s.state === 'in call'", 30)
            await wait_for(peer, "s.audio_packets > 25 && s.fu_events > 0", 30)

            # That page shows this one's mute: the mark, and the mouth at rest while muted.
            opened = await opening_seen(peer)
            await page.locator("body").press("m")
            mark = peer.locator("#peer-mic")
            await mark.and_(peer.locator("[data-muted='true']")).wait_for(timeout=5000)
            assert "muted" in await mark.inner_text()
            muted_at = (await controls(page))["changes"][-1]["media"]
            shut = await openings_after(peer, muted_at)  # once what came before it has been heard
            print(f"the peer page's face: mouth {opened:.0f} px open before the mute, {shut} px while muted")
            assert opened >= 2 and len(shut) <= 5, (opened, shut)  # shut at once, or after a stale frame
            await page.locator("body").press("m")
            await mark.and_(peer.locator("[data-muted='false']")).wait_for(state="attached", timeout=5000)
            await wait_for(peer, f"s.audio_packets > {(await stats(peer))['audio_packets'] + 25}", 15)

            # The microphones: Chromium's fake ones are listed; the one chosen is the one captured.
            c = await wait_for_controls(page, "c.microphones.length >= 3")
            labels = [m["label"] for m in c["microphones"]]
            print("microphones:", labels, "speakers:", [m["label"] for m in c["speakers"]])
            assert "Fake Audio Input 1" in labels and "Fake Audio Input 2" in labels, labels
            chosen = next(m for m in c["microphones"] if m["label"] == "Fake Audio Input 2")
            await page.locator("#mic-select").select_option(chosen["id"])
            c = await wait_for_controls(page, f"c.microphone === {chosen['id']!r}")
            assert c["microphone_label"] == "Fake Audio Input 2", c
            heard = (await stats(peer))["audio_packets"]
            await wait_for(peer, f"s.audio_packets > {heard + 10}", 15)  # captured from it, heard by the peer
            assert c["can_pick_speaker"], c  # Chromium: AudioContext.setSinkId
            speaker = c["speakers"][-1]
            await page.locator("#speaker-select").select_option(speaker["id"])
            await wait_for_controls(page, f"c.speaker_in_use === {speaker['id']!r}")  # the context's output
            s = await wait_for(page, "s.state === 'in call'")
            print("page errors:", s["errors"])
            assert s["errors"] == [], s["errors"]
        finally:
            await browser.close()
            if party.returncode is None:
                await stop(party)


async def opening_seen(page: Any, timeout: float = 5.0) -> float:
    """The widest mouth (pixels) in captures of the page's face until one is open, or `timeout` passes."""
    loop = asyncio.get_running_loop()
    deadline, widest = loop.time() + timeout, 0.0
    while widest < 2 and loop.time() < deadline:
        widest = max(widest, (await face_opening(page))[1])
        await asyncio.sleep(0.05)
    return widest


async def openings_after(page: Any, media: float, timeout: float = 10.0) -> list[float]:
    """The mouth (pixels) in captures of the page's face once it has shown what it got from before
    `media` (posed for `media` or later, or its sound held: nothing left to play), until three in a row
    are shut. A busy page draws seldom: its newest frame may be older than what it was told."""
    loop = asyncio.get_running_loop()
    deadline, found = loop.time() + timeout, []
    heard, still_since = None, loop.time()
    while found[-3:] != [0.0, 0.0, 0.0]:
        posed, px = await face_opening(page)
        now, playing = loop.time(), (await stats(page))["media_time"]
        if playing != heard:
            heard, still_since = playing, now
        if posed >= media - 0.02 or now - still_since >= 0.3:  # a frame's slack: a clock read between frames
            found.append(px)
        if now > deadline:
            raise AssertionError(f"the face never rested after media time {media}: {found} (at {posed})")
        await asyncio.sleep(0.05)
    return found


async def wait_for_controls(page: Any, condition: str, timeout: float = 10.0) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        c = await controls(page)
        if await page.evaluate(f"(c) => Boolean({condition})", c):
            return c
        if loop.time() > deadline:
            raise AssertionError(f"the controls never reached {condition!r}: {c}")
        await asyncio.sleep(0.1)
