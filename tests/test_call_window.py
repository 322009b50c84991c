"""A live call in a GLFW window (under Xvfb): real relay, real `lipsynch call` processes on both ends."""

from __future__ import annotations

import asyncio
import os
import re
import sys
from pathlib import Path

import pytest

from lipsynch.server.config import ServerConfig
from lipsynch.server.relay import RelayServer

CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"


async def read_until(process: asyncio.subprocess.Process, text: bytes) -> bytes:
    """`process`'s standard error up to and including the line that holds `text` (all of it if it ends)."""
    assert process.stderr is not None
    lines = []
    while line := await process.stderr.readline():
        lines.append(line)
        if text in line:
            break
    return b"".join(lines)


async def party(
    url: str, token: str, name: str, *extra: str, env: dict[str, str]
) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "lipsynch.client.cli",
        "call",
        "--server",
        url,
        "--room",
        "w",
        f"--token={token}",
        "--party",
        name,
        *extra,
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.PIPE,
        env=env,
    )


@pytest.mark.slow
@pytest.mark.parametrize("face", ["default", "fitted+self-view"])
async def test_the_window_shows_the_peer_for_the_length_of_its_speech(
    xvfb: str, face: str, request: pytest.FixtureRequest
) -> None:
    """With the default head; and with the speaker's own fitted face sent once and drawn by the viewer
    while the viewer talks too, its own face in a corner (--self-view): one call for both, each drawn
    in the same window by its own part of the sink."""
    env = {**os.environ, "DISPLAY": xvfb}
    fitted = face == "fitted+self-view"
    own = ["--model", str(request.getfixturevalue("face_file"))] if fitted else []
    talks = ["--audio", str(CLIP), "--self-view"] if fitted else []
    async with RelayServer(ServerConfig(port=0)) as server:
        token = server.token_for("w")
        viewer = await party(server.url, token, "B", "--fps", "30", *talks, env=env)
        # B talks too: A starts once B's analysis is ready, or a busy machine can end A's 3 s before
        # B's first word, and B then waits for a peer that has left
        said = await asyncio.wait_for(read_until(viewer, b"waiting for the peer"), 60) if talks else b""
        speaker = await party(server.url, token, "A", "--headless", "--audio", str(CLIP), *own, env=env)
        _, speaker_err = await asyncio.wait_for(speaker.communicate(), 60)
        _, viewer_err = await asyncio.wait_for(viewer.communicate(), 60)
        viewer_err = said + viewer_err
    assert speaker.returncode == 0, speaker_err.decode()
    assert viewer.returncode == 0, viewer_err.decode()
    text = viewer_err.decode()
    shown = re.search(r"received (\d+) audio packets, showed (\d+) frames", text)
    assert shown is not None, text
    packets, frames = int(shown.group(1)), int(shown.group(2))
    assert packets == 150, text + speaker_err.decode()  # the whole 3 s clip
    # the window kept drawing through the speech: at least 2 frames a second (its rate is a benchmark's,
    # `lipsynch face --benchmark`; 36-90 frames here, 8 on a machine with four times its cores' work)
    assert frames >= 6
    from lipsynch.client.audio.sources import list_devices

    if not any(d.get("max_output_channels", 0) > 0 for d in list_devices()):
        assert "its audio is not played" in text  # no sound card, and it says so
