"""A receiver whose drawing cannot keep up: the picture degrades and says so, the sound does not.

Party A is a real `lipsynch call` process sending a clip through a real
relay on 127.0.0.1; party B records with the real renderer, slowed down to
what a machine too slow for 30 fps would give (each frame takes 70 ms).
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.call.participant import Participant, ParticipantOptions
from lipsynch.client.call.sinks import RecordingSink
from lipsynch.client.receiver.render_scale import HOLD
from lipsynch.common.muscles import Pose
from lipsynch.server.config import ServerConfig
from lipsynch.server.relay import RelayServer
from tests.call_bounds import delivered_in_time
from tests.test_call_faults import start_party


class SlowRecordingSink(RecordingSink):
    """The real recording, on a renderer that needs 70 ms a frame (a machine too slow for 30 fps)."""

    def render(self, pose: Pose) -> object:
        began = time.monotonic()
        image = super().render(pose)
        time.sleep(max(0.0, 0.07 - (time.monotonic() - began)))
        return image


@pytest.mark.slow
async def test_a_machine_too_slow_to_draw_shows_fewer_frames_and_keeps_the_sound_on_time(
    tmp_path: Path,
) -> None:
    warnings: list[str] = []
    async with RelayServer(ServerConfig(host="127.0.0.1", port=0)) as server:
        token = server.token_for("r1")
        sink = SlowRecordingSink(tmp_path / "slow.mp4")
        party = Participant(
            ParticipantOptions(server.url, "r1", token, party="B"),
            source=None,
            sink=sink,
            on_state=lambda s: warnings.append(s) if s.startswith("warning") else None,
        )
        receiving = asyncio.create_task(party.run())
        sender = await start_party(server.url, token, "--probe-every", "1")
        await asyncio.wait_for(sender.wait(), 60)
        await asyncio.wait_for(receiving, 30)
    assert party.playout is not None and party.playout.slowdowns >= 1
    assert any("too slowly" in w and "ms late" in w for w in warnings), warnings
    # it first drew the face smaller, which cannot help a renderer slow whatever it draws
    assert any("size to keep 30 frames a second" in w for w in warnings), warnings
    # and went on down while that did not help: a second's worth of 70 ms frames at 0.8, and the next
    # size (a busy machine draws fewer frames, and its call may end before that second is drawn)
    scale = party.playout.render_scale
    assert scale.scale <= 0.64 or scale.frames_at.get(0.8, 0) <= math.ceil(HOLD / 0.07), scale.summary()
    # every second slot of 30 on a quiet machine (15 fps); fewer when others take the CPU, never more
    assert 2.0 <= party.playout.display_fps <= 17.0
    m2e = np.array(party.latency.mouth_to_ear()) * 1000
    assert len(m2e) >= 100
    # The drawing never delays the sound: within the jitter buffer's cap (300 ms) and the stages, and
    # no stream of underruns, wherever this machine got the packets to B in time (`call_bounds`; a
    # starved run's B reads them late whatever it draws: p95 600 ms, 15 underruns beside other tests).
    report = party.latency.report()
    print("network", report["stages_ms"]["network"], "mouth-to-ear", report["mouth_to_ear_ms"])
    if delivered_in_time(report):
        assert np.percentile(m2e, 95) <= 400
        assert party.receiver.underruns_mid_stream() <= 10
