"""The web participant in real calls: real relay on 127.0.0.1, real headless Chromium, real Opus,
the real analysis on a LibriVox recording; pictures checked from pixels, sound from samples."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from urllib.request import urlopen

import numpy as np
import pytest

from lipsynch.client.measurement.reference import load_reference
from lipsynch.common.fu import jaw_opening
from lipsynch.common.timeline import Timeline

from .browser import launch_chromium_async as launch_chromium
from .call_bounds import assert_delay_bounded, in_step_lag
from .web_support import (
    CLIP,
    RelayProcess,
    drawn_sync,
    face_opening,
    finish,
    page_sync,
    play_sync_pattern,
    probe_figures,
    recording_against_drawn,
    screenshot_opening,
    start,
    start_recording,
    stats,
    stop,
    stop_recording,
    two_windows,
    wait_for,
)

pytestmark = pytest.mark.slow
playwright_api = pytest.importorskip("playwright.async_api")

CLIP_SECONDS = 7.1
#: Mouth-to-ear at p95 (ms) in both directions of a call with a Python party: a bound on what would be a
#: bug (a call seconds behind), not the 250 ms target, which `scripts/bench_web.py` measures (194-200 ms
#: at the page, 173 ms at the Python party, WebGL on llvmpipe; 256 ms on a slow machine).
MOUTH_TO_EAR_BOUND = 600
#: The picture's lag behind the sound in a recording of the page (ms): the target is 45; measured 12-37 ms
#: from the page's WebM (20-37 in this test). Two frames (of 30 a second, or of what the page drew when it
#: drew fewer): a picture several frames behind fails.
PAGE_PICTURE_LAG_BOUND = 67
#: The recording's picture against the page's own log of the frames it drew (ms): measured -9 to 4.4 on
#: llvmpipe and SwiftShader, load average 9-14. A page that stalls (0.35-0.6 s gaps between frames, load
#: average 16-20) draws its known case late and out of step (correlation 0.55-0.75): the recording then
#: says the same, and its measure is only as good as those few frames.
RECORDING_ERROR_BOUND = 25
#: A known case measured from the recording (its tones and pictures) against the same measure of the
#: page's log (ms): within a frame. Measured 14-20 ms early on both renderers (the recording's sound is
#: stamped a little late); the late case's shift from the in-step one agrees within 3 ms.
KNOWN_CASE_ERROR_BOUND = 33
#: How far the page draws its known case from the tones (ms): in step within a frame and a half (measured
#: 17-28), or within its longest gap between frames when it stalled; the late one 100 ms later.
PATTERN_LAG_BOUND = 50
#: How late the page's second known case draws its mouth (s): the method must measure it.
PATTERN_LATE = 0.1
#: Two tabs in one room on two cores: two faces, two encoders and two analyses. Measured p95 179-233 ms
#: (scripts/bench_web_tabs.py, load average 3-4 from other work), 343 ms idle on a slower machine and 922
#: in a busy suite; the target (250) is the benchmark's: this bounds a call that has stopped keeping up.
TWO_TABS_MOUTH_TO_EAR_BOUND = 1500
#: The page's display rate beside a Python party (target 25 fps, `scripts/bench_web.py`; measured 26.5-30
#: at 640x480, 18-22 on a busy machine): this bounds a page that has stopped drawing.
DISPLAY_FPS_BOUND = 10
#: Two tabs: measured 22.7-30.3 fps each (the GPU process, drawing both faces, takes 75-80 % of a core),
#: 6.4 on a slower machine; the target (25) is `scripts/bench_web_tabs.py`'s. Catches a page that stopped.
TWO_TABS_FPS_BOUND = 3


def expected_opening(timeline: Timeline, media: float) -> float:
    """The jaw opening (degrees) the model gives the reference alignment at `media`."""
    return jaw_opening(timeline.pose_at(media))


async def test_a_python_party_talks_to_a_browser_party(tmp_path: Path) -> None:
    reference = Timeline(load_reference(CLIP.with_suffix(".phone.json")), 30.0)
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        token = relay.token_for("r1")
        browser = await launch_chromium(pw)  # no fake microphone: the page has none
        party = None
        try:
            page = await browser.new_page()
            await page.goto(f"{relay.http}/?room=r1&token={token}&name=tab")
            await wait_for(page, "s.state === 'waiting for the peer' && s.mic.startsWith('off')")
            messages = await page.locator("#messages").inner_text()
            assert "No microphone" in messages and "still see and hear the peer" in messages
            # A recording of what the page shows and plays, from two known cases (the mouth open while
            # the tone is heard, then PATTERN_LATE after) through the call.
            recorded_at = await start_recording(page)
            patterns = [await play_sync_pattern(page), await play_sync_pattern(page, PATTERN_LATE)]
            party = await start(
                "call",
                "--server",
                relay.url,
                "--room",
                "r1",
                "--token",
                token,
                "--audio",
                str(CLIP),
                "--headless",
                "--party",
                "py",
                "--no-auto-expressions",
                "--probe-every",
                "5",
            )
            try:
                await wait_for(page, "s.audio_packets > 0", timeout=60)
            except AssertionError:
                raise AssertionError(await stop(party)) from None
            # Half the clip untouched (capturing the face stalls the page: that would count as jitter),
            # then captures of the face through the rest and the silence after.
            await asyncio.sleep(CLIP_SECONDS / 2)
            calm = await stats(page)
            shots = []
            loop = asyncio.get_running_loop()
            until = loop.time() + CLIP_SECONDS / 2 + 2.5
            while loop.time() < until:
                shots.append(await face_opening(page))
                await asyncio.sleep(0.12)
            seen = await screenshot_opening(page)  # a real screenshot: the face is there, mouth shut
            s = await stats(page)
            log = await finish(party, 120)
            await asyncio.sleep(1.0)
            silence = [(await face_opening(page))[1] for _ in range(3)]  # the peer has stopped talking
            webm = await stop_recording(page, tmp_path / "page.webm")
        finally:
            await browser.close()
            if party is not None and party.returncode is None:
                await stop(party)
    assert "ended" in log, log
    print("page stats:", json.dumps(s))
    assert s["audio_packets"] >= 340 and s["fu_events"] >= 60, s
    print("before the captures:", json.dumps(calm))
    assert calm["mouth_to_ear_ms"]["count"] >= 20, calm
    assert calm["mouth_to_ear_ms"]["p95"] <= MOUTH_TO_EAR_BOUND, calm
    assert calm["display_fps"] >= DISPLAY_FPS_BOUND, calm
    assert calm["drawing"]["full_buffer"] == [400, 300], calm  # a CPU renderer draws 0.625 of 640x480
    share = calm["drawing"]["scale"]  # smaller when its frames came late (js/render_scale.js), and said
    assert calm["face_buffer"] == [round(400 * share), round(300 * share)], calm
    assert (share < 1) == (calm["drawing"]["note"] is not None), calm
    assert seen == 0
    # Captures of the face mid-word, from pixels: open during vowels, closed in silence.
    expected = np.array([expected_opening(reference, media) for media, _ in shots])
    measured = np.array([px for _, px in shots])
    vowels, closed = measured[expected >= 2.5], measured[expected < 0.25]
    print(f"{len(shots)} captures: open vowels {vowels.tolist()}, closed {closed.tolist()}, after {silence}")
    pairs = list(zip(expected.tolist(), measured.tolist(), strict=True))
    assert measured.max() >= 3, pairs  # the mouth opened mid-word
    assert silence == [0.0, 0.0, 0.0], silence  # and is shut once the peer is silent
    if s["fu_events"] >= 100 and len(vowels) >= 3:  # FUs in time (an idle machine): in step with the words
        assert np.mean(vowels >= 2) >= 0.7, (vowels, closed)
        assert np.corrcoef(expected, measured)[0, 1] > 0.3, pairs
    # The recording, from pixels and samples: the known cases measured as they were made, then the call.
    (in_step, late), call = await asyncio.to_thread(page_sync, webm, recorded_at, patterns)
    drawn = [drawn_sync(pattern) for pattern in patterns]  # (lag ms, correlation, longest gap ms)
    shown = await asyncio.to_thread(recording_against_drawn, webm, recorded_at)
    print("page's recording: known cases", in_step, late, "as drawn", drawn, "call", call)
    print("the recording's picture against the page's log of its frames (lag ms, correlation):", shown)
    # The recording shows what the page drew, when it drew it (its picture against the page's log),
    # unless the page stalled: then the recording is only as good as its few frames (70 ms off the log
    # at correlation 0.72, and 61 ms at 0.42, in quiet runs of the suite), and the page's own log of
    # what it drew (below) is what judges it
    recording_steady = abs(shown[0]) <= RECORDING_ERROR_BOUND and shown[1] > 0.8
    # ... and on its sound's clock: a known case the page drew in step (a stall leaves too few frames to
    # time either measure by: correlation 0.5 and lags 50 ms apart) measures as drawn.
    cases = zip((in_step, late), drawn, strict=True)
    steady = [(known, lag) for known, (lag, corr, _) in cases if corr >= 0.8 and recording_steady]
    assert steady or not recording_steady, drawn
    for known, lag in steady:
        assert abs(known.envelope_lag_ms - lag) <= KNOWN_CASE_ERROR_BOUND, (known, drawn)
        assert known.envelope_correlation > 0.6, (known, drawn)
    if len(steady) == 2:  # the 100 ms between them, as drawn
        shift = late.envelope_lag_ms - in_step.envelope_lag_ms
        assert abs(shift - (drawn[1][0] - drawn[0][0])) <= RECORDING_ERROR_BOUND, (in_step, late, drawn)
    # The page drew the known cases as made: the mouth open with the tone, then PATTERN_LATE after it.
    (in_lag, in_corr, in_gap), (late_lag, late_corr, late_gap) = drawn
    assert in_corr > 0.4 and late_corr > 0.4, drawn
    assert abs(in_lag) <= max(PATTERN_LAG_BOUND, in_gap), drawn
    assert abs(late_lag - 1000 * PATTERN_LATE) <= max(PATTERN_LAG_BOUND, late_gap), drawn
    # the face moved with the voice (from the page's own captures above too: open mid-word, shut after)
    assert call.model_correlation > 0.3 or not recording_steady, call
    # within two of the frames the page drew: 67 ms at 30 fps; a slow machine that drew 13 fps (93 frames
    # in the call) measured 130 ms
    drawn_ms = 1000 * CLIP_SECONDS / max(1, call.frames)
    # Two measures of it, the sound's envelope and the model's opening from the sound: on a busy machine
    # either can miss its peak (the model's at the search's edge, -300 ms at correlation 0.58, beside an
    # envelope's -4; an envelope's 210 ms beside the model's 34, the recording within 1 ms of the page's
    # log). A late picture moves both: 250 and 300 ms when the page stamped its FUs before it had them.
    # Less the recording's own offset against the page's log (up to 25 ms on a steady page).
    lags = (call.model_lag_ms - shown[0], call.envelope_lag_ms - shown[0])
    if recording_steady:
        assert min(abs(lag) for lag in lags) <= max(PAGE_PICTURE_LAG_BOUND, 2 * drawn_ms), (call, shown)


async def test_a_browser_party_talks_to_a_python_party_that_records(tmp_path: Path) -> None:
    mp4, figures = tmp_path / "peer.mp4", tmp_path / "stats.json"
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        token = relay.token_for("r2")
        common = ["--server", relay.url, "--room", "r2", "--token", token]
        analyst = await start("analyst", *common)
        party = await start(
            "call", *common, "--headless", "--record", str(mp4), "--stats", str(figures), "--party", "py"
        )
        browser = await launch_chromium(pw, fake_audio=CLIP)
        try:
            page = await browser.new_page()
            await page.goto(f"{relay.http}/?room=r2&token={token}&name=tab&analysis=analyst")
            await wait_for(page, "s.state === 'in call' && s.mic.startsWith('on') && s.sent_packets > 0", 60)
            await asyncio.sleep(3.0)
            assert (await page.evaluate("window.lipsynch.key('1')"))["name"] == "smile"
            await asyncio.sleep(CLIP_SECONDS - 1.5)
            s = await stats(page)
            sent = await page.evaluate("window.lipsynch.probesSent()")
        finally:
            await browser.close()  # the peer leaves: the Python party ends and writes its MP4
            try:
                log = await finish(party, 120)
            finally:
                analyst_log = await stop(analyst)
        metrics = await asyncio.to_thread(lambda: urlopen(f"{relay.http}/metrics").read().decode())
        expr_relayed = sum(
            float(line.split()[-1])
            for line in metrics.splitlines()
            if "messages_received_total{" in line and 'type="expr"' in line
        )
    assert "ended (peer left)" in log, log
    assert "serving 'tab'" in analyst_log, analyst_log
    assert s["sent_packets"] >= 300, s
    assert expr_relayed >= 1
    report = json.loads(figures.read_text())
    print("Python party:", json.dumps({k: report[k] for k in ("mouth_to_ear_ms", "av_sync_ms", "fu")}))
    # where this machine delivered the page's packets in time (beside two busy loops they were not: p95
    # 807 ms), their delay past the bound is a bug (call_bounds.py)
    assert_delay_bounded(report, MOUTH_TO_EAR_BOUND, what="the page's", at="p95")
    # The page's probes: every 5th packet, each stamped when its block was captured, on the sample clock.
    probes = probe_figures(report, sent)
    print("the page's probes:", json.dumps({k: v for k, v in probes.items() if k != "timeline"}))
    # most of those sent once the peer was there arrive (73 of 126 in a busy suite, where the call's last ones
    # are cut off by its end; on a busy machine the peer joined long after the page started sending)
    assert probes["sent"] >= s["sent_packets"] // 5 - 1, probes
    assert probes["count"] >= 0.4 * probes["sent_in_call"], probes
    assert probes["distinct_captures"] == probes["sent"], probes  # no capture stamp used twice
    low, high = probes["capture_vs_samples_ms"]
    # each stamp on the sample clock: measured within +-3 ms on an idle machine; in a busy suite on a slow
    # one the audio thread itself fell behind by up to 305 ms. Seconds off would be a stamp taken wrongly.
    assert -1000 <= low and high <= 1000, probes
    # sent as soon as captured: 0-2 ms idle; a starved page's audio thread can hold a block a while
    assert 0 <= probes["send_after_capture_ms"][0] <= 250, probes
    assert probes["distinct"] >= 3, probes  # the values move (measured 164-169 ms, 17 distinct in 80)
    assert report["fu"]["emit_latency_ms"]["count"] >= 10, report["fu"]  # about 100 on an idle machine
    from lipsynch.client.measurement.sync_check import check_recording

    check = check_recording(mp4)
    print("Python party's recording:", check)
    assert check.frames >= 150, check
    # The face moved with the voice: then in step (45 ms the target), within two of the frames it drew,
    # by either measure, as for the page's recording above: one can miss its peak (the model's 163 ms at
    # correlation 0.34 beside the envelope's 0 at 0.35, one quiet suite run); a late picture moves both.
    lag = in_step_lag(check.as_dict())
    if lag is not None:
        drawn_ms = 1000.0 / max(report["display_fps"], 1.0)
        assert abs(lag) <= max(45.0, 2 * drawn_ms), check


async def test_two_browser_tabs_in_one_room(tmp_path: Path) -> None:
    async with RelayProcess(tmp_path) as relay, playwright_api.async_playwright() as pw:
        token = relay.token_for("r3")
        analyst = await start("analyst", "--server", relay.url, "--room", "r3", "--token", token)
        browser = await launch_chromium(pw, fake_audio=CLIP)
        try:
            pages = await two_windows(browser)
            for k, page in enumerate(pages):
                await page.goto(f"{relay.http}/?room=r3&token={token}&name=tab{k}&analysis=analyst")
            assert [await page.evaluate("document.visibilityState") for page in pages] == ["visible"] * 2
            for page in pages:
                await wait_for(page, "s.state === 'in call' && s.audio_packets > 100", 60)
            # Each tab gets its peer's FUs (from the analyst serving the peer).
            for page in pages:
                await wait_for(page, "s.fu_events >= 20", 60)
            await asyncio.sleep(2.0)
            calm = [await stats(page) for page in pages]
            openings = []
            for _ in range(20):
                for page in pages:
                    openings.append((await face_opening(page))[1])
            final = [await stats(page) for page in pages]
        finally:
            await browser.close()
            await stop(analyst)
    print("two tabs:", json.dumps(calm))
    print("two tabs:", [s["fu_events"] for s in final], "FU events; mouth openings", openings)
    for s in calm:
        assert s["mouth_to_ear_ms"]["count"] >= 5 and s["audio_packets"] > 100, s
        assert s["mouth_to_ear_ms"]["p95"] <= TWO_TABS_MOUTH_TO_EAR_BOUND, s
        assert s["display_fps"] >= TWO_TABS_FPS_BOUND, s
    for s in final:
        assert s["fu_events"] >= 40, s  # both directions carry FUs all through the call
    assert min(openings) == 0 and max(openings) >= 3, openings
