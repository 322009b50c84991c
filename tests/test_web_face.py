"""The face in the browser (server/web/static/face/) against the Python model and renderer.

Real parts throughout: the committed export against a fresh one, the page
in the system's headless Chromium (WebGL2 on the CPU, tests/browser.py) served over HTTP
from 127.0.0.1, and the Python `FaceRenderer` on Mesa through EGL.

The head fitted to the test photo is checked the same way, built in a second page of the same
browser from the wire frames that carry its `.face` file (face/fitted.js, js/peer_face.js) and
drawn against the Python renderer given the same file's model and texture; its renders are saved
to out/web_fitted/.

Image tolerance, per pose at 640x480: the mean over pixels of the largest
channel difference at most 1.0 (of 255), and at most 0.05 % of the pixels
differing by more than 24 (the two rasterisers may place a triangle's edge
pixel on either side); the mouth opening measured from pixels within 1.5 px.
"""

from __future__ import annotations

import base64
import hashlib
import io
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lipsynch.client.cli import main
from lipsynch.client.face import FaceModel, FaceRenderer, web_export
from lipsynch.client.measurement.mouth_pixels import mouth_opening_px
from lipsynch.client.measurement.render_benchmark import benchmark_poses
from lipsynch.common import wire
from lipsynch.common.expressions import combine, expression_pose
from lipsynch.common.fu import key_positions
from lipsynch.common.muscles import Pose, full_pose, rest_pose

from .browser import launch_chromium, webgl_backend
from .static_server import serve_static

WIDTH, HEIGHT = 640, 480
MEAN_DIFF_MAX = 1.0
OUTLIER_LEVEL = 24
OUTLIER_SHARE_MAX = 0.0005
MOUTH_PX_TOLERANCE = 1.5
#: The face's part of the page's first load (the page's whole first load must stay under 2 MB).
FACE_BYTES_MAX = 1_200_000
#: Where the fitted head's renders are saved, the page's beside Python's (not committed).
FITTED_RENDERS = Path(__file__).resolve().parent.parent / "out" / "web_fitted"


def fu_pose(fu: str) -> Pose:
    positions = key_positions(fu).positions
    assert positions is not None
    return full_pose(dict(positions[0]))


POSES: dict[str, Pose] = {
    "rest": rest_pose(),
    "AA": fu_pose("AA"),
    "UW": fu_pose("UW"),  # rounded lips (the W-like pucker)
    "TH": fu_pose("TH"),  # the tongue's tip between the teeth
    "f": fu_pose("f"),  # the lower lip under the upper incisors
    "v": fu_pose("v"),  # the same, the jaw a little open and the tucked lip held against the incisors
    "smile": combine(rest_pose(), [expression_pose("smile", 1.0)]),
    "blink": combine(rest_pose(), [expression_pose("blink", 1.0)]),
    "AW+smile": combine(fu_pose("AW"), [expression_pose("smile", 0.6)]),
}
#: Poses with the head turned (`common.head_pose`): the page turns it as the Python renderer does.
HEAD_POSES: dict[str, Pose] = {
    "AA yaw+25": {**fu_pose("AA"), "head_yaw": 25.0},
    "smile pitch-15 roll+10": {**POSES["smile"], "head_pitch": -15.0, "head_roll": 10.0},
}


@pytest.fixture(scope="module")
def site() -> Iterator[str]:
    with serve_static() as url:
        yield url


@pytest.fixture(scope="module")
def playwright() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as driver:
        yield driver


@pytest.fixture(scope="module")
def browser(playwright: Any) -> Iterator[Any]:
    context = launch_chromium(playwright)
    try:
        yield context
    finally:
        context.close()


def open_face(browser: Any, site: str, query: str = f"w={WIDTH}&h={HEIGHT}") -> tuple[Any, dict[str, Any]]:
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{site}face/test.html?{query}")
    info = page.evaluate("window.faceReady")
    assert not errors, errors
    return page, info


@pytest.fixture(scope="module")
def face_page(browser: Any, site: str) -> Iterator[tuple[Any, dict[str, Any]]]:
    page, info = open_face(browser, site)
    yield page, info
    page.close()


@pytest.fixture(scope="module")
def python_renderer() -> Iterator[FaceRenderer]:
    with FaceRenderer(WIDTH, HEIGHT) as renderer:
        yield renderer


def capture(page: Any, pose: Pose | None, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    data = base64.b64decode(page.evaluate("p => window.capture(p)", pose))
    return np.frombuffer(data, np.uint8).reshape(height, width, 3)


def compare(browser_rgb: np.ndarray, python_rgb: np.ndarray) -> tuple[float, float]:
    """(mean of the largest channel difference, share of pixels differing by more than OUTLIER_LEVEL)."""
    diff = np.abs(browser_rgb.astype(np.int16) - python_rgb.astype(np.int16)).max(axis=2)
    return float(diff.mean()), float((diff > OUTLIER_LEVEL).mean())


def test_committed_assets_equal_a_fresh_export() -> None:
    fresh = web_export.build()
    committed = web_export.read(web_export.STATIC_FACE)
    stale = "stale: run lipsynch face --export-web server/web/static/face"
    assert committed.description == fresh.description, stale
    assert committed.binary == fresh.binary, stale
    assert np.array_equal(committed.texture, fresh.texture), stale
    # what the page builds a peer's fitted head from
    assert committed.fitted == fresh.fitted, stale
    assert committed.fitted_binary == fresh.fitted_binary, stale
    assert np.array_equal(committed.hair, fresh.hair), stale


def test_export_decodes_to_the_model() -> None:
    face = web_export.read(web_export.STATIC_FACE)
    model = FaceModel()
    assert np.array_equal(web_export.array(face, "positions"), model.rest_positions)
    assert np.array_equal(web_export.array(face, "triangles"), model.triangles)
    indices = web_export.array(face, "field_indices")
    # the muscles' fields, then the articulators' (added after the muscles' combination)
    assert np.array_equal(indices, np.concatenate([f.indices for f in model.fields + model.articulators]))
    additive = [f["name"] for f in face.description["fields"] if f["additive"]]
    assert additive == [f.name for f in model.articulators] == ["TONGUE", "LIPTUCK"]
    curve = face.description["jaw"]["curve_degrees"]
    assert curve[0] == 0.0 and curve[-1] > curve[1] > 0.0


def test_export_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "face"
    assert main(["face", "--export-web", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "face.bin" in printed and "face.webp" in printed
    written = web_export.read(out)
    committed = web_export.read(web_export.STATIC_FACE)
    assert written.binary == committed.binary
    assert np.array_equal(written.texture, committed.texture)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["face", "--export-web", str(blocker)]) != 0
    err = capsys.readouterr().err
    assert "is not a directory" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_renderer_string_and_counts(face_page: tuple[Any, dict[str, Any]]) -> None:
    _, info = face_page
    model = FaceModel()
    assert info["vertices"] == model.mesh.vertex_count
    assert info["triangles"] == model.triangles.shape[0]
    # the flags ask ANGLE for a renderer on the CPU: Mesa's llvmpipe, or SwiftShader
    assert ("SwiftShader" if webgl_backend() == "swiftshader" else "llvmpipe") in info["renderer"], info


@pytest.mark.parametrize(
    "pose",
    [
        *POSES.values(),
        {"jaw": 200.0, "ZMJ": 1.7, "OO": -0.5},  # out of range: clamped alike
        {"jaw": math.nan, "ILI": math.inf, "BLINK": 0.4},  # not finite: relaxed alike
        {"MENT": 0.3},  # missing keys relaxed
    ],
    ids=[*POSES, "clamped", "not-finite", "partial"],
)
def test_browser_deformation_equals_the_model(face_page: tuple[Any, dict[str, Any]], pose: Pose) -> None:
    page, _ = face_page
    data = base64.b64decode(page.evaluate("p => window.deformed(p)", pose))
    positions = np.frombuffer(data, np.float32).reshape(-1, 3)
    expected = FaceModel().deform(pose)
    assert positions.shape == expected.shape
    assert float(np.abs(positions - expected).max()) < 1e-5


@pytest.mark.parametrize("name", [*POSES, *HEAD_POSES])
def test_browser_image_matches_the_python_renderer(
    face_page: tuple[Any, dict[str, Any]], python_renderer: FaceRenderer, name: str, tmp_path: Path
) -> None:
    page, _ = face_page
    pose = {**POSES, **HEAD_POSES}[name]
    web = capture(page, pose)
    python = python_renderer.render(pose)
    mean, outliers = compare(web, python)
    assert web.std() > 20  # a face, not a blank canvas
    assert mean <= MEAN_DIFF_MAX, f"{name}: mean difference {mean:.2f}"
    assert outliers <= OUTLIER_SHARE_MAX, f"{name}: {outliers:.3%} of pixels differ by > {OUTLIER_LEVEL}"
    opening_web, opening_python = mouth_opening_px(web), mouth_opening_px(python)
    assert abs(opening_web - opening_python) <= MOUTH_PX_TOLERANCE, (opening_web, opening_python)


def test_the_poses_look_different(face_page: tuple[Any, dict[str, Any]]) -> None:
    """The comparison above is meaningful: the poses themselves differ far beyond its tolerance."""
    page, _ = face_page
    rest, aa = capture(page, POSES["rest"]), capture(page, POSES["AA"])
    assert mouth_opening_px(rest) == 0.0
    assert mouth_opening_px(aa) > 10
    mean, outliers = compare(rest, aa)
    assert outliers > 10 * OUTLIER_SHARE_MAX
    smile, blink = capture(page, POSES["smile"]), capture(page, POSES["blink"])
    assert compare(rest, smile)[1] > 3 * OUTLIER_SHARE_MAX and compare(rest, blink)[1] > 3 * OUTLIER_SHARE_MAX


def test_the_page_shows_what_was_drawn(face_page: tuple[Any, dict[str, Any]]) -> None:
    """The composited canvas (a screenshot) is the frame read back from WebGL, pixel for pixel."""
    from PIL import Image

    page, _ = face_page
    drawn = capture(page, POSES["AW+smile"])
    page.evaluate("new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")
    with Image.open(io.BytesIO(page.locator("#face").screenshot())) as image:
        shown = np.asarray(image.convert("RGB"))
    assert shown.shape == drawn.shape
    assert np.array_equal(shown, drawn)


def test_the_face_comes_back_after_a_lost_context(browser: Any, site: str) -> None:
    page, _ = open_face(browser, site)
    try:
        before = capture(page, POSES["AA"])
        page.evaluate("""() => new Promise((done) => {
            const canvas = document.getElementById("face");
            const lose = canvas.getContext("webgl2").getExtension("WEBGL_lose_context");
            canvas.addEventListener("webglcontextlost", () => {
                window.renderPose({jaw: 95});  // ignored while lost, no exception
                setTimeout(() => lose.restoreContext(), 0);
            }, {once: true});
            canvas.addEventListener("webglcontextrestored", () => setTimeout(done, 0), {once: true});
            lose.loseContext();
        })""")
        after = capture(page, POSES["AA"])
    finally:
        page.close()
    assert np.array_equal(before, after)


def test_pose_from_the_url_and_another_size(browser: Any, site: str) -> None:
    pose: Pose = {"jaw": 96.0, "OO": 0.7, "FRONT_IN": 0.8}
    page, _ = open_face(browser, site, "w=320&h=240&jaw=96&OO=0.7&FRONT_IN=0.8")
    try:
        web = capture(page, None, 320, 240)
    finally:
        page.close()
    with FaceRenderer(320, 240) as renderer:
        python = renderer.render(pose)
    mean, outliers = compare(web, python)
    assert mean <= MEAN_DIFF_MAX and outliers <= 2 * OUTLIER_SHARE_MAX, (mean, outliers)
    assert abs(mouth_opening_px(web) - mouth_opening_px(python)) <= MOUTH_PX_TOLERANCE


#: The call page's sizes on a CPU renderer (its default, 400x300, and the smallest it steps down to) with
#: the share of the image tolerance's outliers each may have against the whole mesh at that size.
COARSE_SIZES = {(400, 300): 1, (200, 150): 10}


@pytest.mark.parametrize("size", list(COARSE_SIZES))
def test_the_call_pages_coarser_mesh_looks_the_same(browser: Any, site: str, size: tuple[int, int]) -> None:
    """Drawn small, the call page draws fewer triangles (face.js LOD_PIXELS, the same vertices and muscles):
    at its default size within the image tolerance of the whole mesh, at its smallest within ten times the
    outliers (a pixel or two along the lids' edges); the mouth opening as wide either way."""
    width, height = size
    pages = [open_face(browser, site, f"w={width}&h={height}&lod={lod}")[0] for lod in (0, 1.6)]
    try:
        counts = [page.evaluate(f"window.face.drawn({height})") for page in pages]
        for name in ("rest", "AA", "UW", "f", "smile", "blink", "AW+smile"):
            whole, coarse = (capture(page, POSES[name], width, height) for page in pages)
            mean, outliers = compare(coarse, whole)
            allowed = COARSE_SIZES[size] * OUTLIER_SHARE_MAX
            assert mean <= MEAN_DIFF_MAX and outliers <= allowed, (name, mean, outliers)
            assert abs(mouth_opening_px(coarse) - mouth_opening_px(whole)) <= MOUTH_PX_TOLERANCE, name
    finally:
        for page in pages:
            page.close()
    assert counts[0] == 34700 and counts[1] < 0.8 * counts[0], counts


@pytest.mark.parametrize("lod", [0, 1.6])
def test_drawing_only_what_changed_gives_the_whole_frame(browser: Any, site: str, lod: float) -> None:
    """The canvas keeps its last frame and a new pose draws only the rectangle it changes (face/redraw.js):
    along a spoken phrase with a smile and blinks, then a turned head and back, each frame equals the same
    pose drawn whole, pixel for pixel; a talking face with its head still draws well under all of it."""
    width, height = 400, 300
    page = open_face(browser, site, f"w={width}&h={height}&lod={lod}")[0]
    try:
        spoken = benchmark_poses(45)
        turned = [{**pose, "head_yaw": 10.0} for pose in spoken[30:32]]
        poses = [*spoken[:30], *turned, *spoken[32:]]
        kept, whole, shares = [], [], []
        for pose in poses:
            before = page.evaluate("window.redrawn()")
            kept.append(capture_frame(page, pose, width, height, whole=False))
            after = page.evaluate("window.redrawn()")
            shares.append(after["share"] * after["frames"] - (before["share"] or 0) * before["frames"])
            whole.append(capture_frame(page, pose, width, height, whole=True))
        for i, (a, b) in enumerate(zip(kept, whole, strict=True)):
            assert np.array_equal(a, b), (i, int(np.abs(a.astype(int) - b.astype(int)).max()))
        assert len({a.tobytes() for a in kept}) > 10  # the face moved
        talking = [s for i, s in enumerate(shares) if 1 <= i < 30]
        assert max(talking) < 0.6 and float(np.mean(talking)) < 0.4, talking
        assert shares[30] == 1.0 and shares[32] == 1.0  # the head turned, and turned back: drawn whole
    finally:
        page.close()


def capture_frame(page: Any, pose: Pose, width: int, height: int, *, whole: bool) -> np.ndarray:
    data = base64.b64decode(page.evaluate("([p, w]) => window.capture(p, w)", [pose, whole]))
    return np.frombuffer(data, np.uint8).reshape(height, width, 3)


def test_unknown_pose_parameter_is_an_error(face_page: tuple[Any, dict[str, Any]]) -> None:
    page, _ = face_page
    message = page.evaluate(
        "() => { try { window.renderPose({nose: 1, jaw: 92}); return null; }"
        " catch (e) { return e.message; } }"
    )
    assert message == "unknown pose parameter(s): nose"


def test_animation_loop_keeps_drawing(face_page: tuple[Any, dict[str, Any]]) -> None:
    """A requestAnimationFrame loop with a new pose each frame keeps running (the rate: bench_web_face.py)."""
    page, _ = face_page
    run = page.evaluate("([poses, s]) => window.measureFps(poses, s)", [benchmark_poses(60), 1.0])
    assert run["frames"] >= 2  # (how many: bench_web_face.py; a loaded machine gives few)
    assert 0.9 <= run["seconds"] <= 10.0
    assert len(run["renderMs"]) == run["frames"] + 1  # one render per animation frame, none dropped
    assert max(run["renderMs"]) < 1000


def test_first_load_of_the_face_is_small(face_page: tuple[Any, dict[str, Any]]) -> None:
    page, _ = face_page
    loaded = page.evaluate(
        "() => performance.getEntriesByType('resource').map(e => [e.name.split('/').pop(), e.transferSize])"
    )
    sizes = dict(loaded)
    for name in ("face.js", "model.js", "face.json", "face.bin", "face.webp"):  # its code, model, texture
        assert sizes.get(name, 0) > 0, f"{name} was not loaded"
    total = sum(size for name, size in sizes.items() if name != "test.html")
    assert total <= FACE_BYTES_MAX, f"the face's files weigh {total:,} bytes"


def test_without_webgl2_the_error_names_it(playwright: Any, site: str) -> None:
    context = launch_chromium(playwright, extra_args=("--disable-webgl2",))
    try:
        page = context.new_page()
        page.goto(f"{site}face/test.html")
        message = page.evaluate("window.faceReady.then(() => null, e => e.message)")
        shown = page.inner_text("#status")
    finally:
        context.close()
    assert message is not None and "WebGL2 is not available" in message
    assert "WebGL2" in shown


# ------------------------------------------------------------------ the peer's fitted face


@pytest.fixture(scope="module")
def fitted_page(browser: Any, site: str, fitted_face: Any) -> Iterator[tuple[Any, dict[str, Any]]]:
    """The test photo's fitted head as a peer's face chunks bring it to the page: wire frames, PeerFace,
    fitted.js, the face drawn from then on."""
    page, _ = open_face(browser, site)
    frames = [base64.b64encode(wire.encode(c)).decode() for c in wire.face_chunks(fitted_face.data)]
    result = page.evaluate("f => window.receiveFrames(f)", frames)
    yield page, result
    page.close()


@pytest.fixture(scope="module")
def fitted_renderer(fitted_face: Any) -> Iterator[FaceRenderer]:
    with FaceRenderer(WIDTH, HEIGHT, model=fitted_face.model(), texture=fitted_face.texture()) as renderer:
        yield renderer


def test_the_peers_fitted_face_is_built_from_its_chunks(
    fitted_page: tuple[Any, dict[str, Any]], fitted_face: Any
) -> None:
    page, result = fitted_page
    assert result["state"] == "fitted" and not result["said"], result
    # the texture composed as Python composes it (the painted head's layers are stored in 8 bits)
    atlas = np.frombuffer(base64.b64decode(page.evaluate("window.fittedAtlas()")), np.uint8)
    expected = fitted_face.texture()
    diff = np.abs(atlas.reshape(expected.shape).astype(np.int16) - expected).max(axis=2)
    assert diff.max() <= 2 and diff.mean() < 0.5, (diff.max(), diff.mean())
    model = fitted_face.model()
    # the warped mesh, muscles, jaw joint, lids; every kind of muscle, each sized by the warp
    poses = {name: POSES[name] for name in ("rest", "AA", "TH", "smile", "v", "blink")}
    poses |= {e: combine(rest_pose(), [expression_pose(e, 1.0)]) for e in ("surprise", "sadness", "anger")}
    for name, pose in poses.items():
        data = base64.b64decode(page.evaluate("p => window.deformed(p)", pose))
        positions = np.frombuffer(data, np.float32).reshape(-1, 3)
        assert float(np.abs(positions - model.deform(pose)).max()) < 1e-5, name


#: The poses the fitted head is drawn in: the jaw, the lips' sphincter, the lip tuck with the jaw open,
#: the expression muscles (each muscle's warped ends, the jaw's joint), and the head turned about its
#: own neck (the lids about the eyes' moved centres: the positions check above).
FITTED_POSES = ("rest", "AA", "UW", "v", "smile", "smile pitch-15 roll+10")


@pytest.mark.parametrize("name", FITTED_POSES)
def test_the_fitted_head_matches_the_python_renderer(
    fitted_page: tuple[Any, dict[str, Any]], fitted_renderer: FaceRenderer, name: str
) -> None:
    from PIL import Image

    page, _ = fitted_page
    pose = {**POSES, **HEAD_POSES}[name]
    web = capture(page, pose)
    python = fitted_renderer.render(pose)
    FITTED_RENDERS.mkdir(parents=True, exist_ok=True)
    file = name.replace(" ", "_")
    Image.fromarray(web).save(FITTED_RENDERS / f"{file}_page.png")
    Image.fromarray(python).save(FITTED_RENDERS / f"{file}_python.png")
    mean, outliers = compare(web, python)
    assert mean <= MEAN_DIFF_MAX, f"{name}: mean difference {mean:.2f}"
    assert outliers <= OUTLIER_SHARE_MAX, f"{name}: {outliers:.3%} of pixels differ by > {OUTLIER_LEVEL}"
    opening_web, opening_python = mouth_opening_px(web), mouth_opening_px(python)
    assert abs(opening_web - opening_python) <= MOUTH_PX_TOLERANCE, (opening_web, opening_python)


def test_the_fitted_head_is_not_the_default_one(
    fitted_page: tuple[Any, dict[str, Any]], face_page: tuple[Any, dict[str, Any]]
) -> None:
    """The check above is meaningful: the fitted head differs from the default far beyond its tolerance."""
    mean, outliers = compare(capture(fitted_page[0], POSES["smile"]), capture(face_page[0], POSES["smile"]))
    assert mean > 10 * MEAN_DIFF_MAX and outliers > 10 * OUTLIER_SHARE_MAX, (mean, outliers)


def test_a_peer_that_joins_again_with_its_face_is_shown_it_at_once(
    fitted_page: tuple[Any, dict[str, Any]], fitted_face: Any
) -> None:
    """A peer that leaves and joins again sends its .face again: the page kept the head it built from
    that file, and draws it again without building it (the default head in between)."""
    page, _ = fitted_page
    atlas = page.evaluate("window.fittedAtlas()")
    messages = [wire.PeerJoined("py", "p2"), *wire.face_chunks(fitted_face.data)]
    frames = [base64.b64encode(wire.encode(m)).decode() for m in messages]
    result = page.evaluate("f => window.receiveFrames(f)", frames)
    assert result["state"] == "fitted" and not result["said"], result
    assert set(result["steps"]) == {"kept", "use"}, result["steps"]  # not built again
    assert page.evaluate("window.fittedAtlas()") == atlas
    deformed = base64.b64decode(page.evaluate("p => window.deformed(p)", POSES["AA"]))
    expected = fitted_face.model().deform(POSES["AA"])
    assert float(np.abs(np.frombuffer(deformed, np.float32).reshape(-1, 3) - expected).max()) < 1e-5


#: What the page fetched of the export's files for a fitted head so far (test.html imports fitted.js itself).
FITTED_FETCHED = """() => performance.getEntriesByType("resource").map((e) => e.name.split("/").pop())
  .filter((name) => ["fitted.json", "fitted.bin", "head_hair.webp"].includes(name))"""


def test_a_peer_that_announces_its_face_has_the_build_made_ready_before_its_chunks(
    browser: Any, site: str
) -> None:
    """A peer_joined whose face is "default" costs nothing of a fitted head; one saying a face comes has
    the export's files fetched for its workers before any chunk."""
    page, _ = open_face(browser, site)
    try:
        for face in ("default", "fitted"):
            frame = base64.b64encode(wire.encode(wire.PeerJoined("py", "p1", face=face))).decode()
            assert page.evaluate("f => window.receiveFrames([f])", [frame])["state"] == "default"
            if face == "default":
                page.wait_for_timeout(1000)  # past the idle wait (250 ms): nothing was asked for
                assert page.evaluate(FITTED_FETCHED) == []
        page.wait_for_function(f"() => ({FITTED_FETCHED})().length === 3", timeout=20_000)
    finally:
        page.close()


def test_a_damaged_face_file_is_refused_with_its_reason(
    fitted_page: tuple[Any, dict[str, Any]], fitted_face: Any
) -> None:
    page, _ = fitted_page
    altered = bytearray(fitted_face.data)
    altered[200] ^= 1
    cases = {
        "checksum mismatch": bytes(altered),
        "is truncated": fitted_face.data[:-1],
        "no LSFACE header": b"PNG" + fitted_face.data[3:],
    }
    for worker in (True, False):  # built in a worker (the page's way where it can), or in the page
        for reason, data in cases.items():
            message = page.evaluate(
                "([d, w]) => window.useFitted(d, { worker: w }).then(() => null, e => e.message)",
                [base64.b64encode(data).decode(), worker],
            )
            assert message is not None and reason in message, (reason, message, worker)
    data = base64.b64encode(fitted_face.data).decode()
    expected = fitted_face.model().deform(POSES["AA"])
    for worker in (True, False):  # and the good file built either way is the same head
        built = page.evaluate("([d, w]) => window.useFitted(d, { worker: w })", [data, worker])
        assert built["where"] == ("worker" if worker else "page"), built
        deformed = base64.b64decode(page.evaluate("p => window.deformed(p)", POSES["AA"]))
        assert float(np.abs(np.frombuffer(deformed, np.float32).reshape(-1, 3) - expected).max()) < 1e-5
    # where the page is not a secure context (http to a LAN address) it has no crypto.subtle: its own SHA-256
    digest = page.evaluate(
        """async d => { const { sha256Js } = await import("./fitted.js");
            return Array.from(sha256Js(Uint8Array.from(atob(d), c => c.charCodeAt(0)))); }""",
        base64.b64encode(fitted_face.data).decode(),
    )
    assert bytes(digest) == hashlib.sha256(fitted_face.data).digest()


@contextmanager
def relay_in_a_thread() -> Iterator[Any]:
    """A real relay on 127.0.0.1, its event loop in a thread of its own."""
    import asyncio
    import threading

    from lipsynch.server import RelayServer, ServerConfig

    loop = asyncio.new_event_loop()
    started: list[Any] = []
    ready = threading.Event()

    async def serve() -> None:
        async with RelayServer(ServerConfig(port=0)) as relay:
            started.extend([relay, asyncio.Event()])
            ready.set()
            await started[1].wait()

    thread = threading.Thread(target=loop.run_until_complete, args=(serve(),), name="relay", daemon=True)
    thread.start()
    assert ready.wait(20), "the relay did not start"
    try:
        yield started[0]
    finally:
        loop.call_soon_threadsafe(started[1].set)
        thread.join(10)
        loop.close()


#: Installed in the call page before the peer's face comes: what was drawn when the first audio frame played.
FIRST_HEARD_HOOK = """() => {
  const call = window.lipsynch.call;
  const started = call.audio.onStarted;
  window.firstHeard = null;
  call.audio.onStarted = (report, wall) => {
    const face = call.peerFace;
    if (window.firstHeard === null && report.kind === "audio")
      window.firstHeard = { state: face.state, fitted: call.face.model !== face.defaultModel };
    started(report, wall);
  };
}"""


def test_the_call_page_shows_the_fitted_face_a_caller_sends(browser: Any, fitted_face: Any) -> None:
    """Through a real relay: a caller that sends its .face as the page joins, then its audio at once (as a
    Python caller with --photo does); the call page builds the face and draws it instead of the default
    head, and the start of playout waits for it: the first frame heard is drawn with the fitted face."""
    import time

    from PIL import Image
    from websockets.sync.client import connect

    from lipsynch.client.media.opus import OpusEncoder

    encoder = OpusEncoder()
    tone = (8000 * np.sin(2 * np.pi * 220 * np.arange(320) / 16000)).astype(np.int16)
    with relay_in_a_thread() as relay:
        with connect(f"ws://127.0.0.1:{relay.port}/ws", max_size=None) as caller:
            hello = wire.Hello(
                "r", relay.token_for("r"), "py", capabilities=("audio:opus", "fu"), face="fitted"
            )
            caller.send(wire.encode(hello))
            assert isinstance(wire.parse(caller.recv(10)), wire.Welcome)
            page = browser.new_page()
            try:
                page.goto(
                    f"http://127.0.0.1:{relay.port}/?room=r&token={relay.token_for('r')}&name=tab&mic=0"
                )
                while not isinstance(wire.parse(caller.recv(20)), wire.PeerJoined):
                    pass
                # the page's start, in ms from its navigation: the peer there and the first frame drawn
                started = {
                    what: page.wait_for_function(
                        f"() => window.lipsynch?.call && {done} ? performance.now() : 0",
                        polling="raf",
                        timeout=30_000,
                    ).json_value()
                    for what, done in (
                        ("in_call", "window.lipsynch.call.state === 'in call'"),
                        ("first_frame", "window.lipsynch.call.posed !== null"),
                    )
                }
                page.wait_for_function(
                    "() => window.lipsynch.call && window.lipsynch.call.audio", timeout=30_000
                )
                page.evaluate(FIRST_HEARD_HOOK)
                page.keyboard.press("Shift")  # a key: the page may start its sound (autoplay)
                page.wait_for_function("() => window.lipsynch.call.ctx.state === 'running'", timeout=10_000)
                for chunk in wire.face_chunks(fitted_face.data):
                    caller.send(wire.encode(chunk))
                start = time.monotonic()
                for seq in range(100):  # 2 s of sound, paced, from right after the face
                    time.sleep(max(0.0, start + seq * 0.02 - time.monotonic()))
                    caller.send(wire.encode(wire.Audio(seq, seq * 0.02, encoder.encode(tone))))
                page.wait_for_function(
                    "() => { const f = window.lipsynch.stats().peer_face; return f && f.state !== 'building'"
                    " && f.state !== 'default'; }",
                    timeout=60_000,
                )
                page.wait_for_function(
                    "() => window.firstHeard !== null && window.lipsynch.call.audio.jitter?.played > 50",
                    timeout=30_000,
                )
                first = page.evaluate("window.firstHeard")
                held = page.evaluate("window.lipsynch.call.audio.jitter")
                s = page.evaluate("window.lipsynch.stats()")
                shown = page.locator("#face").screenshot()
            finally:
                page.close()
    assert s["peer_face"]["state"] == "fitted", s["peer_face"]
    print(
        "the page built the caller's face in",
        s["peer_face"]["build_ms"],
        "ms; its start was held for",
        round(1000 * held["start_held"]),
        "ms; its steps (ms):",
        s["peer_face"]["build_steps_ms"],
        "; the page in the call at",
        round(started["in_call"]),
        "ms and its first frame drawn at",
        round(started["first_frame"]),
        "ms",
    )
    if held["hold_expired"]:  # built more than FACE_WAIT after the start was due: the wait ended there
        assert held["start_held"] == pytest.approx(1.0, abs=0.05) and s["peer_face"]["build_ms"] > 900
    else:  # the first words with the caller's own face
        assert first == {"state": "fitted", "fitted": True}, (first, held)
        assert 0.0 <= held["start_held"] < 1.0
    FITTED_RENDERS.mkdir(parents=True, exist_ok=True)
    (FITTED_RENDERS / "call_page.png").write_bytes(shown)
    with Image.open(io.BytesIO(shown)) as image:
        assert np.asarray(image.convert("RGB")).std() > 20  # a face drawn, not a blank canvas
