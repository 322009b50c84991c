"""The page's recogniser (server/web/static/js/recogniser.js) agrees with the Python one (`NetAnalyzer`).

Golden vectors are made here, at test time, from the weights under test (so nothing stale can be
committed): four seconds of a LibriVox clip, the Python features, log-posteriors, FU events and the
Python sender's FU stream over them. The JS runs on the same samples in Node (tests/recogniser_node.mjs)
and in headless Chromium from the relay (tests/recogniser_replay.js), on two sets of weights: the
bundled ones and a seeded random network of another size (the bundled weights may say little: a
placeholder decides one FU for a whole clip, where a random network changes FU every few frames).

Tolerances: the features are computed in double precision on both sides and rounded to float32, so
they may differ by one float32 step (2e-6 at the magnitudes of a log power); the network's sums are
float32 in numpy (BLAS, its own order) and double in JS, both rounded to float32 after each layer,
so log-posteriors differ by a few float32 steps of their own magnitude: at most 1e-4 absolute (the
issue's bound; measured 1e-6 to 4e-6 on the bundled weights, 4.6e-5 on the random network, whose
log-posteriors reach -150; the features came out bit for bit the same). FU events, the decoder's frames
(on Python's log-posteriors) and the sender's FU records must be identical.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lipsynch.client.analysis.features import log_mel
from lipsynch.client.analysis.fu_decoder import DecoderSettings, FixedLagDecoder
from lipsynch.client.analysis.net_analyzer import NetAnalyzer
from lipsynch.client.analysis.phone_net import BUNDLED, NetMeta, PhoneNet, _expected_shapes, load
from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.training import web_model
from lipsynch.common.events import FuEvent
from lipsynch.server.web.static_files import inventory

from .web_support import CLIP

STATIC = Path(web_model.STATIC_RECOGNISER).parent
NODE_RUNNER = Path(__file__).parent / "recogniser_node.mjs"
REPLAY = (Path(__file__).parent / "recogniser_replay.js").read_text()
#: Log-posteriors, absolute (see the module docstring).
LOGP_TOLERANCE = 1e-4
#: Features, absolute: one float32 step at |x| < 32 is 3.8e-6.
FEATURE_TOLERANCE = 4e-6
BLOCK = 320


def random_net(seed: int = 3) -> PhoneNet:
    """A seeded random network with the bundled classes and normalisation, smaller, another lookahead."""
    base = load(BUNDLED)
    meta = NetMeta(base.meta.classes, 32, (1, 2, 4, 1), 3, base.meta.bands)
    rng = np.random.default_rng(seed)
    weights: dict[str, np.ndarray] = {}
    for name, shape in _expected_shapes(meta).items():
        if name in ("mean", "std", "prior"):
            weights[name] = base.w[name]
        elif name.endswith("b"):
            weights[name] = rng.normal(0.0, 0.1, shape)
        else:
            weights[name] = rng.normal(0.0, np.sqrt(2.0 / np.prod(shape[:-1])), shape)
    weights["out_w"] *= 1.5
    return PhoneNet(meta, {k: np.asarray(v, np.float32) for k, v in weights.items()})


def event_tuple(e: FuEvent | dict[str, Any]) -> tuple[Any, ...]:
    if isinstance(e, dict):
        return (e["fu"], e["start"], e["end"], e["seq"], e["revision"], e["emitted_at"])
    return (e.fu, e.start, e.end, e.seq, e.revision, e.emitted_at)


def python_golden(
    net: PhoneNet, samples: np.ndarray, settings: DecoderSettings | None = None
) -> dict[str, Any]:
    """What the Python recogniser and sender make of `samples` in 20 ms blocks."""
    from lipsynch.client.call.sender import SenderCore

    feats = log_mel(samples)
    logp = net.forward(feats)
    analyzer = NetAnalyzer(net=net, settings=settings)
    sender = SenderCore(auto_expressions=False)
    per_block, records = [], []
    for s in range(0, len(samples), BLOCK):
        block = AudioBlock(samples[s : s + BLOCK], s)
        events = analyzer.feed(block)
        per_block.append([event_tuple(e) for e in events])
        sender.media_time = block.end
        records.append([r for m in sender.fus(events) for r in m.records])  # type: ignore[attr-defined]
    finish = analyzer.finish()
    decoder = FixedLagDecoder(net.meta.classes, net.log_prior, settings)
    return {
        "features": feats,
        "logp": logp,
        "per_block": per_block,
        "records": records,
        "finish": [event_tuple(e) for e in finish],
        "finish_records": [r for m in sender.fus(finish) for r in m.records],  # type: ignore[attr-defined]
        "close_records": [r for m in sender.close_stream() for r in m.records],  # type: ignore[attr-defined]
        "decoded": decoder.feed(logp[net.meta.lookahead :]) + decoder.finish(),
        "states": list(decoder.states),
    }


def compare(name: str, py: dict[str, Any], js: dict[str, Any]) -> dict[str, Any]:
    """The agreement figures of one run; asserts the bounds."""
    frames = len(py["features"])
    features = np.array(js["features"], np.float32)[:frames]  # then the padding finish feeds
    logp = np.array(js["logp"], np.float32)[:frames]  # then the rows of finish's padding
    assert features.shape == py["features"].shape and logp.shape == py["logp"].shape, name
    figures = {
        "features_max_abs": float(np.abs(features - py["features"]).max()),
        "logp_max_abs": float(np.abs(logp - py["logp"]).max()),
        "logp_min": float(py["logp"].min()),
        "events": sum(map(len, py["per_block"])) + len(py["finish"]),
        "js_ms_per_s": round(js["ms"] / js["seconds"], 1),
    }
    print(name, json.dumps(figures))
    assert figures["features_max_abs"] <= FEATURE_TOLERANCE, (name, figures)
    assert figures["logp_max_abs"] <= LOGP_TOLERANCE, (name, figures)
    assert js["states"] == py["states"], name
    assert js["decoded"] == py["decoded"], name  # the decoder on Python's rows: the same FU every frame
    assert [[event_tuple(e) for e in b] for b in js["per_block"]] == py["per_block"], name
    assert [event_tuple(e) for e in js["finish"]] == py["finish"], name
    assert js["records"] == py["records"], name  # the sender's FU stream, batch by batch
    assert js["finish_records"] == py["finish_records"] and js["close_records"] == py["close_records"], name
    return figures


@pytest.fixture(scope="module")
def samples() -> np.ndarray:
    audio = read_audio_file(CLIP)
    return np.ascontiguousarray(audio[8000 : 8000 + 4 * 16000])  # four seconds of speech


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[PhoneNet, Path]]:
    folder = tmp_path_factory.mktemp("recogniser")
    out = {}
    for name, net in (("bundled", load(BUNDLED)), ("random", random_net())):
        web_model.write(folder / name, web_model.build(net, source=name))
        out[name] = (net, folder / name)
    return out


def golden_input(
    samples: np.ndarray,
    logp: np.ndarray,
    recogniser: str,
    speed_seconds: float = 0,
    settings: DecoderSettings | None = None,
    simd: bool = True,
) -> dict:
    return {
        "simd": simd,
        "recogniser": recogniser,
        "samples": samples.tolist(),
        "block": BLOCK,
        "python_logp": logp.tolist(),
        "inventory": json.loads(inventory()),
        "speed_seconds": speed_seconds,
        "decoder": asdict(settings) if settings else None,
    }


def node(tmp_path: Path, data: dict) -> subprocess.CompletedProcess[str]:
    """tests/recogniser_replay.js in Node on `data`; its output in tmp_path / "out.json"."""
    found = shutil.which("node")
    if found is None:
        pytest.skip("node is not installed")
    (tmp_path / "in.json").write_text(json.dumps(data))
    return subprocess.run(
        [found, str(NODE_RUNNER), str(STATIC), str(tmp_path / "in.json"), str(tmp_path / "out.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("name", "pose_weight", "simd"),
    [("bundled", None, True), ("bundled", None, False), ("random", None, True), ("random", 0.5, False)],
)
def test_node_runs_the_recogniser_as_python(
    name: str, pose_weight: float | None, simd: bool, samples: np.ndarray, exports: dict, tmp_path: Path
) -> None:
    """Both ways the page multiplies (WebAssembly SIMD in float32, plain JS in double) agree with numpy."""
    net, folder = exports[name]
    settings = None if pose_weight is None else DecoderSettings(pose_weight=pose_weight)
    py = python_golden(net, samples, settings)
    where = folder.resolve().as_uri() + "/"
    done = node(tmp_path, golden_input(samples, py["logp"], where, settings=settings, simd=simd))
    assert done.returncode == 0, done.stderr
    js = json.loads((tmp_path / "out.json").read_text())
    assert js["simd"] is simd  # Node 18+ runs WebAssembly SIMD: the path asked for is the one measured
    label = f"node, {name} weights, {'SIMD' if simd else 'plain JS'}"
    figures = compare(label + (f", pose_weight {pose_weight}" if settings else ""), py, js)
    if name == "random":  # the comparison had something to compare
        assert figures["events"] >= 20, figures


def test_node_refuses_a_truncated_export(exports: dict, samples: np.ndarray, tmp_path: Path) -> None:
    _, folder = exports["random"]
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    data = (broken / web_model.BINARY_NAME).read_bytes()
    (broken / web_model.BINARY_NAME).write_bytes(data[: len(data) // 2])
    done = node(tmp_path, golden_input(samples[:3200], np.zeros((10, 40)), broken.resolve().as_uri() + "/"))
    assert done.returncode != 0 and not (tmp_path / "out.json").exists()
    assert "RecogniserError: the recogniser's weights cannot be unpacked" in done.stderr, done.stderr


def test_the_committed_export_is_fresh() -> None:
    fresh = web_model.build()
    committed = web_model.read(web_model.STATIC_RECOGNISER)
    stale = "stale: run python -m lipsynch.client.training.web_model --out server/web/static/recogniser"
    assert committed.description == fresh.description, stale
    assert committed.binary == fresh.binary, stale


def test_the_export_holds_the_weights_as_they_are() -> None:
    net = random_net(5)
    built = web_model.build(net)
    for name in web_model.array_names(net):
        want = net.log_prior if name == "log_prior" else net.w[name]
        assert np.array_equal(web_model.array(built, name), want), name
    d = built.description
    assert d["net"]["channels"] == 32 and d["net"]["dilations"] == [1, 2, 4, 1] and d["net"]["lookahead"] == 3
    assert d["decoder"] == asdict(DecoderSettings())
    assert d["pose_distances"]["states"] == list(FixedLagDecoder(net.meta.classes, net.log_prior).states)
    assert d["fus"][d["net"]["classes"].index("SIL")] == "rest"
    assert set(d["closure"]["fus"]) == {"p", "b", "m"}


def test_the_export_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "recogniser"
    assert web_model.main(["--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "recogniser.json" in printed and "weights.bin" in printed
    written = web_model.read(out)
    assert written.binary == web_model.build().binary
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert web_model.main(["--out", str(blocker)]) != 0
    err = capsys.readouterr().err
    assert "is not a directory" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


playwright_api = pytest.importorskip("playwright.async_api")


async def test_chromium_runs_the_recogniser_as_python(samples: np.ndarray, exports: dict) -> None:
    """In the page served by the relay, on fresh exports of both networks (through a route: the committed
    export's freshness is the test above's)."""
    from lipsynch.server import RelayServer, ServerConfig

    from .browser import launch_chromium_async as launch_chromium

    results = {}
    async with RelayServer(ServerConfig(port=0)) as relay, playwright_api.async_playwright() as pw:
        browser = await launch_chromium(pw)
        try:
            page = await browser.new_page()

            async def serve(route: Any) -> None:
                name, file = route.request.url.split("/")[-2:]
                await route.fulfill(body=(exports[name][1] / file).read_bytes())

            await page.route("**/test-recogniser/*/*", serve)
            await page.goto(f"http://127.0.0.1:{relay.port}/")
            for name, speed in (("bundled", 10.0), ("random", 0.0)):
                where = f"test-recogniser/{name}/"
                py = python_golden(exports[name][0], samples)
                js = await page.evaluate(REPLAY, golden_input(samples, py["logp"], where, speed))
                assert js["simd"], "Chromium's page should multiply in WebAssembly SIMD"
                results[name] = compare(f"chromium, {name} weights", py, js)
                if js["speed"]:
                    took, audio = js["speed"]["ms"] / 1000, js["speed"]["seconds"]
                    print(
                        f"chromium: {audio:.0f} s of audio in {took:.2f} s (real-time factor "
                        f"{took / audio:.3f}, one thread, {exports[name][0].meta.channels} channels)"
                    )
        finally:
            await browser.close()
    assert results["random"]["events"] >= 20, results
