"""Headless Chromium for the browser tests: the system's `chromium`, driven by Playwright.

Playwright's own browser download cannot run here (nor on CI), so the tests
launch Debian's Chromium with the flags that make it work without a GPU,
a display or a network: no background services, no first-run dialogs, and a
fresh profile each time. WebGL runs on the CPU, by default through ANGLE's
OpenGL ES backend on the system's Mesa llvmpipe (the renderer the Python side
draws with; Chromium lists llvmpipe as a software GL, hence
`--ignore-gpu-blocklist`), which costs about half the CPU a frame of ANGLE's
Vulkan backend on Chromium's own SwiftShader (scripts/bench_web_face.py
--webgl compares them). `LIPSYNCH_WEBGL=swiftshader` picks SwiftShader.
With `fake_audio` (a WAV file) the page's microphone is that file (Chromium
loops it) and permission prompts are answered yes. `launch_chromium` is for
Playwright's sync API, `launch_chromium_async` for its asyncio API.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = "/usr/bin/chromium"

COMMON_ARGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

#: How WebGL is drawn without a GPU: the flags of each backend.
WEBGL_ARGS = {
    "mesa": ("--use-angle=gl-egl", "--ignore-gpu-blocklist"),
    "swiftshader": ("--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"),
}


def webgl_backend() -> str:
    """The WebGL backend the tests use: `LIPSYNCH_WEBGL` (mesa or swiftshader), mesa by default."""
    name = os.environ.get("LIPSYNCH_WEBGL", "mesa")
    if name not in WEBGL_ARGS:
        raise ValueError(f"LIPSYNCH_WEBGL={name!r}: expected one of {', '.join(WEBGL_ARGS)}")
    return name


def chromium_args(webgl: str | None = None) -> list[str]:
    """The command-line flags for headless Chromium with WebGL on `webgl` (default: `webgl_backend()`)."""
    return [*COMMON_ARGS, *WEBGL_ARGS[webgl or webgl_backend()]]


def launch_chromium(
    playwright: Any,
    *,
    fake_audio: Path | None = None,
    extra_args: tuple[str, ...] = (),
    webgl: str | None = None,
) -> Any:
    """A persistent Chromium context on a fresh user-data-dir (removed when the context closes).

    With `fake_audio` (a WAV file), the page's microphone is that file and
    permission prompts are answered yes.
    """
    args = chromium_args(webgl) + list(extra_args)
    if fake_audio is not None:
        args += [
            "--use-fake-ui-for-media-stream",
            "--use-fake-device-for-media-stream",
            f"--use-file-for-fake-audio-capture={fake_audio}",
        ]
    profile = tempfile.mkdtemp(prefix="lipsynch-chromium-")
    context = playwright.chromium.launch_persistent_context(
        profile,
        executable_path=CHROMIUM,
        headless=True,
        args=args,
        ignore_default_args=["--headless"],
    )
    original_close = context.close

    def close(*args: Any, **kwargs: Any) -> None:
        """Closed, then its profile removed (removed on the close event, Chromium could still be
        writing it, and a folder was left behind)."""
        try:
            original_close(*args, **kwargs)
        finally:
            shutil.rmtree(profile, ignore_errors=True)

    context.close = close
    return context


def chromium_or_skip() -> str:
    """The system Chromium; outside CI a machine without it skips (CI installs it: scripts/bootstrap.sh)."""
    import os

    found = CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (scripts/bootstrap.sh installs it)")
        pytest.skip("chromium is not installed (scripts/bootstrap.sh installs it)")
    return str(found)


async def launch_chromium_async(
    playwright: Any,
    *,
    fake_audio: Path | None = None,
    webgl: str | None = None,
    extra_args: tuple[str, ...] = (),
) -> Any:
    """A persistent headless Chromium context on a fresh profile (close it when done)."""
    args = [*chromium_args(webgl), "--autoplay-policy=no-user-gesture-required", *extra_args]
    if fake_audio is not None:
        args += [
            "--use-fake-ui-for-media-stream",
            "--use-fake-device-for-media-stream",
            f"--use-file-for-fake-audio-capture={fake_audio}",
        ]
    profile = tempfile.mkdtemp(prefix="lipsynch-chromium-")
    context = await playwright.chromium.launch_persistent_context(
        profile,
        executable_path=chromium_or_skip(),
        args=args,
        headless=True,
        viewport={"width": 800, "height": 900},
    )
    original_close = context.close

    async def close() -> None:
        try:
            await original_close()
        finally:
            shutil.rmtree(profile, ignore_errors=True)

    context.close = close
    return context
