"""A browser party makes its own FUs: no analyst in the room, the page's recogniser analyses its microphone
(Chromium's fake device playing a LibriVox clip) and a Python peer receives its FU stream.

The peer here is a bare link that decodes the page's FU batches as a Python receiver does. The page keeps
the first seconds its recogniser analysed (?keep_audio=S), so what it sent is compared with what a
Python sender sends (`NetAnalyzer`, then `SenderCore`'s revision filter and FU stream, then the decoder)
for exactly those samples, and for the WAV itself placed on the page's clock: the face a viewer is shown
from each (`shown_trajectory`, the jaw RMSE between the two) and the FU sequences' edit similarity. The
first must be the same FUs (the exact agreement of the parts is tests/test_web_recogniser.py's); the
second measures Chromium's audio path (its fake device resamples the file) as much as the recogniser.

The bundled weights are used when they make a face worth comparing; a placeholder that decides one FU
for the whole clip would compare nothing, so then the page is given a seeded random network instead
(`random_net`), which changes FU every few frames and is the harder case. Either is exported fresh and
served to the page through a route.
"""

from __future__ import annotations

import asyncio
import base64
import difflib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lipsynch.client.analysis.net_analyzer import NetAnalyzer
from lipsynch.client.analysis.phone_net import BUNDLED, PhoneNet, load
from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.training import web_model
from lipsynch.common import wire
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import CLOSED_FUS
from lipsynch.common.fu_stream import FuStreamDecoder

from .browser import launch_chromium_async as launch_chromium
from .test_web_recogniser import random_net
from .web_support import CLIP, RelayProcess, stats, wait_for

pytestmark = pytest.mark.slow
playwright_api = pytest.importorskip("playwright.async_api")

#: Against a Python sender on the samples the page's recogniser analysed (?keep_audio): the same FUs. Jaw
#: RMSE (degrees) of the faces shown from them, and the FU sequences' edit similarity; measured 0.0 and 1.0.
JAW_BOUND = 0.1
EXACT_SIMILARITY_BOUND = 0.95
#: Against a Python sender on the WAV itself, placed on the page's clock. Chromium's fake device resamples
#: the file (twice: to its rate, then to the capture's 16 kHz) and now and then slips a few tens of samples
#: (in its first 0.3 s, and on a busy machine later too): the capture's correlation with the WAV over the
#: compared span was 0.99 in most runs and 0.67-0.87 in others. The edit similarity hardly cares (measured
#: 0.98-1.0 with the trained weights); the jaw RMSE does: 0.05-0.32 where the capture was faithful
#: (correlation at least FAITHFUL_CAPTURE), 0.55-0.58 where it was not. A mouth that never opens scores
#: 2.44 (docs/design.md section 5.1).
SIMILARITY_BOUND = 0.9
FAITHFUL_CAPTURE = 0.98
JAW_BOUND_FAITHFUL = 0.6  # 0.32 in a suite beside two busy loops, where the device slipped a little
JAW_BOUND_UNFAITHFUL = 1.6  # 1.31 in a busy suite, where the device slipped most
#: The random network amplifies small differences in its input into FU flips (its log-posteriors reach -150
#: and it switches every few frames): measured 0.47-0.71 deg and similarity 0.67-0.92 against the WAV.
JAW_BOUND_RANDOM = 1.5
SIMILARITY_BOUND_RANDOM = 0.6
WAV_FROM = 0.5
FRAME = 320


def python_sender_events(net: PhoneNet, samples: np.ndarray) -> list[FuEvent]:
    """What a Python peer receives from a Python sender analysing `samples` (from sample 0) with `net`."""
    from lipsynch.client.call.sender import SenderCore

    analyzer = NetAnalyzer(net=net)
    sender = SenderCore(auto_expressions=False)
    decoder = FuStreamDecoder()
    out: list[FuEvent] = []
    for s in range(0, len(samples) - FRAME + 1, FRAME):
        block = AudioBlock(samples[s : s + FRAME], s)
        sender.media_time = block.end
        for msg in sender.fus(analyzer.feed(block)):
            out += decoder.decode(msg.records)  # type: ignore[attr-defined]
    return out


def newest(events: list[FuEvent]) -> list[FuEvent]:
    latest: dict[int, FuEvent] = {}
    for e in events:
        latest[e.seq] = e
    return sorted(latest.values(), key=lambda e: e.start)


def fu_sequence(events: list[FuEvent], start: float, end: float) -> list[str]:
    names = ["p" if e.fu in CLOSED_FUS else e.fu for e in newest(events) if start <= e.start < end]
    return [n for i, n in enumerate(names) if i == 0 or n != names[i - 1]]


def clip_phase(received: np.ndarray, clip: np.ndarray) -> int:
    """Where in the (looping) clip the page's capture began: received[n] ~ clip[(n + phase) % len(clip)]."""
    r = np.zeros(len(clip))
    r[: min(len(clip), len(received))] = received[: len(clip)]
    corr = np.fft.irfft(np.conj(np.fft.rfft(r)) * np.fft.rfft(clip.astype(np.float64)), len(clip))
    return int(np.argmax(corr))


async def peer(url: str, room: str, token: str, got: dict[str, Any], ready: asyncio.Event) -> None:
    """A Python party that only listens: the page's audio packets and FU events."""
    from lipsynch.client.call.link import CallLink, LinkClosed

    link = CallLink(
        url,
        wire.Hello(room, token, "py", capabilities=("audio:opus", "fu", "expr", "probe")),
        reconnect=False,
    )
    decoder = FuStreamDecoder()
    await link.connect()
    ready.set()
    try:
        while True:
            try:
                msg = await link.recv()
            except LinkClosed:
                return
            if isinstance(msg, wire.Audio):
                got["audio"] += 1
            elif isinstance(msg, wire.FuBatch):
                got["fus"] += decoder.decode(msg.records)
                got["batches"] += 1
            elif isinstance(msg, wire.Expr):
                got["expr"] += 1
    finally:
        await link.close()


def compare(page: list[FuEvent], python: list[FuEvent], start: float, end: float) -> dict[str, float]:
    """Jaw and lip RMSE between the faces shown from two FU streams over [start, end) of media time, and
    their FU sequences' edit similarity there."""
    from lipsynch.client.measurement.shown import SAMPLE_RATE_HZ, mouth_error, shown_trajectory

    skip = int(start * SAMPLE_RATE_HZ)
    error = mouth_error(shown_trajectory(page, end)[skip:], shown_trajectory(python, end)[skip:])
    pa, pb = fu_sequence(page, start, end), fu_sequence(python, start, end)
    similarity = difflib.SequenceMatcher(a=pa, b=pb, autojunk=False).ratio()
    return {
        "jaw_rmse_deg": round(error.jaw_rmse, 4),
        "lip_rmse": round(error.lip_rmse, 4),
        "edit_similarity": round(similarity, 4),
        "page_fus": len(pa),
        "python_fus": len(pb),
    }


async def test_a_browser_party_sends_its_own_fus(tmp_path: Path) -> None:
    clip = read_audio_file(CLIP)
    bundled = load(BUNDLED)
    if len(python_sender_events(bundled, clip)) >= 20:
        net, which = bundled, "bundled"
    else:
        net, which = random_net(), "random (the bundled weights are a placeholder)"
    # a fresh export, through a route (the committed one's freshness is test_web_recogniser's)
    export_dir = tmp_path / "recogniser"
    web_model.write(export_dir, web_model.build(net, source=which))
    seconds = len(clip) / 16000
    got: dict[str, Any] = {"audio": 0, "fus": [], "batches": 0, "expr": 0}
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        token = relay.token_for("rec")
        ready = asyncio.Event()
        listener = asyncio.create_task(peer(relay.url, "rec", token, got, ready))
        await asyncio.wait_for(ready.wait(), 20)
        browser = await launch_chromium(pw, fake_audio=CLIP)
        try:
            page = await browser.new_page()

            async def serve(route: Any) -> None:
                await route.fulfill(body=(export_dir / route.request.url.rsplit("/", 1)[-1]).read_bytes())

            await page.route("**/recogniser/*", serve)
            await page.goto(f"{relay.http}/?room=rec&token={token}&name=tab&keep_audio=15")
            joined = "s.state === 'in call' && s.analysis.by === 'page' && s.sent_packets > 0"
            s = await wait_for(page, joined, 60)
            shown = await page.locator("#analysis").inner_text()
            # the whole clip once, then the recogniser's latency and a few batches' worth
            await wait_for(page, f"s.sent_packets * 0.02 >= {seconds + 1.0}", 60)
            await asyncio.sleep(0.5)
            s = await stats(page)
            kept = await page.evaluate("window.lipsynch.analysedAudio()")
        finally:
            await browser.close()
            listener.cancel()
            await asyncio.gather(listener, return_exceptions=True)
    print("weights:", which, "| page shows:", shown)
    print("page stats:", json.dumps({k: s[k] for k in ("analysis", "sent_packets", "capture")}))
    assert "this page" in shown and "recogniser" in shown
    assert s["analysis"]["by"] == "page" and s["analysis"]["frames"] > 0
    assert got["batches"] >= 3 and got["fus"], got["batches"]

    # What the page's recogniser analysed, and what a Python sender sends for exactly that audio.
    analysed = np.frombuffer(base64.b64decode(kept), "<i2")
    duration = min(len(analysed) / 16000, max(e.start for e in got["fus"])) - 0.2
    exact = compare(got["fus"], python_sender_events(net, analysed), 0.1, duration)
    print("page against a Python sender on the samples the page analysed:", json.dumps(exact))
    # The WAV on the page's clock: what a Python sender sends for it. Compared from WAV_FROM (Chromium's
    # fake device settles in its first 0.3 s: a few tens of samples' jitter) to where its loop begins
    # again, or over the next loop where the first is too short.
    phase = clip_phase(analysed, clip)
    heard = np.resize(np.roll(clip, -phase), len(analysed))
    begin, seam = WAV_FROM, (len(clip) - phase) / 16000
    if seam - begin < 2.0:
        # The capture began near the end of the clip's loop: compare the next loop instead, placed anew
        # (the device may slip where the loop begins again).
        offset = int(seam * 16000)
        again = clip_phase(analysed[offset:], clip)
        heard[offset:] = np.resize(np.roll(clip, -again), len(analysed) - offset)
        begin, seam = seam + WAV_FROM, min(len(analysed) / 16000, seam + (len(clip) - again) / 16000)
    window = slice(int(begin * 16000), int(seam * 16000))
    x, y = analysed[window].astype(np.float64), heard[window].astype(np.float64)
    level, fit = float(x @ y / (y @ y)), float(np.corrcoef(x, y)[0, 1])
    print(
        f"the page's capture began {phase} samples ({phase / 16:.1f} ms) into the clip; over "
        f"{begin:.2f}-{seam:.2f} s its level is {level:.3f} of the WAV's, correlation {fit:.4f}"
    )
    figures = {
        "seconds": [round(begin, 2), round(seam, 2)],
        **compare(got["fus"], python_sender_events(net, heard), begin, seam),
        "batches": got["batches"],
        "blinks": got["expr"],
        "rtf": s["analysis"].get("rtf"),
    }
    print("page against a Python sender on the WAV:", json.dumps(figures))
    random = net is not bundled
    assert exact["jaw_rmse_deg"] <= JAW_BOUND and exact["edit_similarity"] >= EXACT_SIMILARITY_BOUND, exact
    assert figures["edit_similarity"] >= (SIMILARITY_BOUND_RANDOM if random else SIMILARITY_BOUND), figures
    if random:
        assert figures["jaw_rmse_deg"] <= JAW_BOUND_RANDOM, figures
    elif fit >= FAITHFUL_CAPTURE:  # the fake device delivered the WAV as it is: then the faces agree closely
        assert figures["jaw_rmse_deg"] <= JAW_BOUND_FAITHFUL, figures
    else:
        assert figures["jaw_rmse_deg"] <= JAW_BOUND_UNFAITHFUL, (fit, figures)


async def analyst_link(url: str, room: str, token: str) -> Any:
    """A stand-in analyst in `room` (it analyses nothing): the relay tells it whom it serves."""
    from lipsynch.client.call.link import CallLink

    hello = wire.Hello(room, token, "analyst", capabilities=("analyst", "fu", "expr"))
    link = CallLink(url, hello, reconnect=False)
    await link.connect()
    return link


async def paired_with(link: Any, timeout: float) -> str | None:
    """The party the relay paired the stand-in analyst with within `timeout`, or None."""
    try:
        while True:
            msg = await asyncio.wait_for(link.recv(), timeout)
            if isinstance(msg, wire.PeerJoined):
                return str(msg.party)
    except TimeoutError:
        return None


async def test_the_page_asks_for_an_analyst_only_when_its_recogniser_cannot_run(tmp_path: Path) -> None:
    """A page whose recogniser loads asks for none; one whose export is missing (or that is told to with
    ?analysis=analyst) asks for the analyst, and says so."""
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        links = []
        try:
            seen = {}
            cases = (("own", "", False), ("gone", "", True), ("told", "&analysis=analyst", False))
            for room, query, broken in cases:
                token = relay.token_for(room)
                links.append(link := await analyst_link(relay.url, room, token))
                page = await browser.new_page()
                if broken:
                    await page.route("**/recogniser/*", lambda route: route.fulfill(status=404, body="gone"))
                await page.goto(f"{relay.http}/?room={room}&token={token}&name=tab-{room}&mic=0{query}")
                s = await wait_for(page, "s.state === 'waiting for the peer'", 30)
                shown = await page.locator("#analysis").inner_text()
                paired = await paired_with(link, 3.0 if room == "own" else 10.0)
                seen[room] = (s["analysis"]["by"], shown, paired)
        finally:
            for link in links:
                await link.close()
            await browser.close()
    print(json.dumps(seen))
    assert seen["own"][0] == "page" and seen["own"][1].startswith("this page") and seen["own"][2] is None
    assert seen["gone"][0] == "analyst" and "cannot run" in seen["gone"][1] and "404" in seen["gone"][1]
    assert seen["gone"][2] == "tab-gone"
    assert seen["told"][0] == "analyst" and "asked for" in seen["told"][1] and seen["told"][2] == "tab-told"
