"""A Python caller that mutes (the window's M): nothing of its microphone goes while muted, the peer is
told, shows the mark and rests the mouth; unmuted, the sound goes on. Two participants, a real relay."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from lipsynch.client.audio.sources import FileAudioSource
from lipsynch.client.call.participant import Participant, ParticipantOptions
from lipsynch.common.muscles import JAW, rest_pose
from lipsynch.server.config import ServerConfig
from lipsynch.server.relay import RelayServer

from .web_support import CLIP

SECRET = b"0123456789abcdef0123456789abcdef"


async def until(condition: Callable[[], bool], timeout: float = 15.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not condition():
        if loop.time() > deadline:
            raise AssertionError("never happened")
        await asyncio.sleep(0.02)


async def test_a_muted_python_caller_sends_nothing_and_its_peer_is_told() -> None:
    async with RelayServer(ServerConfig(port=0, secret=SECRET)) as server:
        token = server.token_for("mute")
        states: list[str] = []
        b = Participant(
            ParticipantOptions(server.url, "mute", token, party="B", idle_end=0.5),
            source=None,
            on_state=states.append,
        )
        b_task = asyncio.create_task(b.run())
        a = Participant(
            ParticipantOptions(server.url, "mute", token, party="A", auto_expressions=False),
            source=FileAudioSource(CLIP, realtime=True),
        )
        a_task = asyncio.create_task(a.run())
        try:
            await until(lambda: b.receiver.stats.audio >= 25)
            a.press_key("mute")  # what the window's M asks for
            await until(lambda: a.muted)
            sent = a.link.messages_sent.get("audio", 0)
            await until(lambda: b.receiver.peer_mute.muted)
            heard = b.receiver.stats.audio
            await asyncio.sleep(0.5)
            assert a.link.messages_sent.get("audio", 0) == sent  # nothing after the mute
            assert b.receiver.stats.audio == heard
            assert any(s.startswith("peer muted its microphone") for s in states), states
            assert b.receiver.pose_for(b.receiver.clock.media_time())[JAW] == rest_pose()[JAW]
            a.toggle_mute()
            await until(lambda: not b.receiver.peer_mute.muted and b.receiver.stats.audio >= heard + 10)
            assert any(s.startswith("peer unmuted its microphone") for s in states), states
        finally:
            a.hang_up()
            await asyncio.wait_for(a_task, 10)
            await asyncio.wait_for(b_task, 10)
