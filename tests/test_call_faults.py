"""Calls under faults, against a real relay on 127.0.0.1 and real `lipsynch call` processes.

A peer that stops answering mid-call and is killed, a relay that is killed and restarted, a
relay that is down, a token it refuses, an audio file that cannot be read.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from lipsynch.client.call.participant import Participant, ParticipantOptions
from lipsynch.server.config import ServerConfig
from lipsynch.server.relay import RelayServer
from tests.conftest import free_port

SECRET = b"fault-tests-secret-0123456789abcdef"
CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"


async def start_party(url: str, token: str, *extra: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "lipsynch.client.cli",
        "call",
        "--server",
        url,
        "--room",
        "r1",
        f"--token={token}",
        "--party",
        "A",
        "--headless",
        "--audio",
        str(CLIP),
        *extra,
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.PIPE,
    )


def receiver(url: str, token: str) -> Participant:
    return Participant(ParticipantOptions(url, "r1", token, party="B", idle_end=5.0), source=None)


async def wait_for_audio(party: Participant, packets: int, timeout: float = 20.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while party.receiver.stats.audio < packets:
        assert loop.time() < deadline, f"only {party.receiver.stats.audio} audio packets arrived"
        await asyncio.sleep(0.05)


@pytest.mark.slow
async def test_a_peer_that_stops_answering_is_told_within_5_s_and_the_call_ends_cleanly() -> None:
    # A stopped (SIGSTOP) sends nothing more, not even the close of its socket, as a host gone off
    # the network: the relay's keepalive must notice and B be told within 5 s; then A is killed
    # (a plain kill is noticed at once, the kernel closing its socket: the bench's kill-party row)
    async with RelayServer(ServerConfig(port=0, secret=SECRET)) as server:
        token = server.token_for("r1")
        b = receiver(server.url, token)
        call = asyncio.create_task(b.run())
        a = await start_party(server.url, token)
        try:
            await wait_for_audio(b, 30)
            a.send_signal(signal.SIGSTOP)
            stopped = asyncio.get_running_loop().time()
            while b.receiver.stats.peer_left is None:
                told = asyncio.get_running_loop().time() - stopped
                assert told < 5.0, "B was not told within 5 s that A had gone"
                await asyncio.sleep(0.01)
        finally:
            a.send_signal(signal.SIGKILL)
            await a.wait()
        result = await asyncio.wait_for(call, 15)
        assert result.ended_by == "peer left"
        assert result.peer_left is not None
        assert 30 <= result.received_audio < 150  # the clip is 150 packets: it was cut short


@pytest.mark.slow
async def test_the_call_goes_on_across_a_relay_restart() -> None:
    port = free_port()
    config = ServerConfig(port=port, secret=SECRET, close_timeout=0.3)
    server = RelayServer(config)
    await server.start()
    token = server.token_for("r1")
    b = receiver(server.url, token)
    call = asyncio.create_task(b.run())
    a = await start_party(server.url, token)
    try:
        await wait_for_audio(b, 25)
        await server.stop("restarting")
        before = b.receiver.stats.audio
        server = RelayServer(config)
        await server.start()
        await wait_for_audio(b, before + 25)  # A's audio flows again, through the new relay
        assert b.link.reconnects >= 1
        assert await asyncio.wait_for(a.wait(), 30) == 0
        result = await asyncio.wait_for(call, 20)
        assert result.ended_by in ("peer left", "peer stream ended")
        assert b.receiver.last_media is not None and b.receiver.last_media > 2.5  # the end of the clip came
    finally:
        if a.returncode is None:
            a.kill()
            await a.wait()
        await server.stop()


def run_call(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lipsynch.client.cli", "call", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        env={**os.environ, "LIPSYNCH_TOKEN": ""},
    )


def test_a_relay_that_is_down_gets_a_message_and_a_nonzero_exit() -> None:
    proc = run_call(
        "--server",
        f"ws://127.0.0.1:{free_port()}/ws",
        "--room",
        "r1",
        "--token",
        "t",
        "--headless",
        timeout=30,
    )
    assert proc.returncode == 1
    assert "cannot reach" in proc.stderr and "Traceback" not in proc.stderr


async def test_a_refused_token_gets_a_message_and_a_nonzero_exit() -> None:
    async with RelayServer(ServerConfig(port=0, secret=SECRET)) as server:
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "lipsynch.client.cli",
            "call",
            "--server",
            server.url,
            "--room",
            "r1",
            "--token",
            "wrong-token",
            "--headless",
            stderr=asyncio.subprocess.PIPE,
            stdin=asyncio.subprocess.DEVNULL,
        )
        _, err = await asyncio.wait_for(proc.communicate(), 30)
    assert proc.returncode == 1
    text = err.decode()
    assert "refused" in text and "token" in text and "Traceback" not in text


@pytest.mark.parametrize("content", [b"", b"not audio at all" * 10])
def test_an_unreadable_audio_file_is_named(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "speech.wav"
    bad.write_bytes(content)
    proc = run_call(
        "--server", "ws://127.0.0.1:9/ws", "--room", "r1", "--token", "t", "--headless", "--audio", str(bad)
    )
    assert proc.returncode == 1
    assert str(bad) in proc.stderr and "Traceback" not in proc.stderr


def test_missing_token_and_bad_options_are_explained() -> None:
    proc = run_call("--server", "ws://127.0.0.1:9/ws", "--room", "r1", "--headless")
    assert proc.returncode == 1 and "no token" in proc.stderr
    proc = run_call("--server", "ws://127.0.0.1:9/ws", "--room", "r1", "--token", "t", "--record", "x.mp4")
    assert proc.returncode == 1 and "--record needs --headless" in proc.stderr
