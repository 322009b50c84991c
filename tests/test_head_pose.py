"""Head pose: the wire message (round trip, refusals, an old peer's decoder), the sender's filter."""

from __future__ import annotations

import importlib
import io
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import msgpack
import pytest

from lipsynch.client.call.head_pose_sender import REFRESH, HeadPoseFilter, HeadPoseQueue, HeadScript
from lipsynch.common.errors import InvalidField, ProtocolError
from lipsynch.common.head_pose import HOLD, head_at
from lipsynch.common.wire import COMPACT_HEAD, PROTOCOL_VERSION, Audio, Expr, HeadPose, encode, parse

#: The last commit before the head message: its decoder is what an old peer runs.
BEFORE_HEAD = "2f3c4c4"
REPO = Path(__file__).resolve().parent.parent

TURN = HeadPose(((12.0, 0.0, 0.0, 0.0), (12.03, 1.25, -0.5, 0.0), (12.4, 20.0, -9.75, 3.5)))


def test_head_pose_round_trips_compactly() -> None:
    data = encode(TURN)
    frame = msgpack.unpackb(data)
    assert frame[0] == PROTOCOL_VERSION * 16 + COMPACT_HEAD
    assert parse(data) == TURN
    assert len(data) <= 17  # 3 samples: a 3-byte start, then a byte a value (two for a large one)
    single = HeadPose(((4000.5, -90.0, 90.0, 0.25),))
    assert parse(encode(single)) == single
    # the map form parses to the same message
    mapped = msgpack.packb(
        {"v": 1, "t": "head", "s": 1200, "p": [[0, 0, 0, 0], [3, 5, -2, 0], [37, 75, -37, 14]]}
    )
    assert parse(mapped) == TURN
    # off the grid: the nearest centisecond and quarter degree
    back = parse(encode(HeadPose(((1.004, 10.1, -0.13, 0.0),))))
    assert isinstance(back, HeadPose) and back.samples == ((1.0, 10.0, -0.25, 0.0),)


@pytest.mark.parametrize(
    "frame",
    [
        [0x14, 1],  # no angles
        [0x14, 0, 0, 0, 0, 10, 1],  # a short step
        [0x14, 0, 361, 0, 0],  # beyond 90 degrees
        [0x14, 0, 300, 0, 0, 10, 100, 0, 0],  # a step that leaves the range
        [0x14, 0, 0, 0, 0, 0, 1, 1, 1],  # two samples at one time
        [0x14, 0, 0.5, 0, 0],  # a float angle
        {"v": 1, "t": "head", "s": 0, "p": [[5, 0, 0, 0]]},  # the first step is not 0
        {"v": 1, "t": "head", "s": 0, "p": []},
        {"v": 1, "t": "head", "s": 0, "p": [[0, 0, 0, 0]] * 33},  # too many samples
        {"v": 1, "t": "head", "s": 0, "p": [[0, 0, 0, 0]], "x": 1},
    ],
)
def test_bad_head_frames_are_refused(frame: object) -> None:
    with pytest.raises(InvalidField):
        parse(msgpack.packb(frame))


def test_head_pose_checks_its_fields() -> None:
    with pytest.raises(InvalidField):
        HeadPose(((1.0, 91.0, 0.0, 0.0),))
    with pytest.raises(InvalidField):
        HeadPose(((1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)))
    with pytest.raises(InvalidField):
        HeadPose(())


@pytest.fixture(scope="module")
def old_wire(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The `common` package as it was before the head message, imported under another name."""
    git = shutil.which("git")
    if git is None or not (REPO / ".git").exists():
        pytest.skip("needs the project's git history")
    done = subprocess.run([git, "archive", BEFORE_HEAD, "common"], cwd=REPO, capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"commit {BEFORE_HEAD} is not in this history")
    root = tmp_path_factory.mktemp("old")
    with tarfile.open(fileobj=io.BytesIO(done.stdout)) as tar:
        tar.extractall(root, filter="data")
    (root / "common").rename(root / "old_common")
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module("old_common.wire"), importlib.import_module("old_common.errors")
    finally:
        sys.path.remove(str(root))
        for name in [m for m in sys.modules if m == "old_common" or m.startswith("old_common.")]:
            del sys.modules[name]


def test_an_old_peer_skips_the_head_message(old_wire) -> None:  # type: ignore[no-untyped-def]
    """An old decoder refuses the frame with its ProtocolError, which its link logs and skips
    (`Link.recv`, `link.js`), and reads the frames around it as before."""
    wire_v1, errors_v1 = old_wire
    assert not hasattr(wire_v1, "HeadPose")
    before = encode(Expr(3, "smile", ((1.0, 0.0), (1.2, 0.8))))
    after = encode(Audio(50, 1.0, b"\x01\x02"))
    heads = [encode(TURN), msgpack.packb({"v": 1, "t": "head", "s": 0, "p": [[0, 4, 0, 0]]})]
    assert wire_v1.parse(before).name == "smile"
    for data in heads:
        with pytest.raises(errors_v1.ProtocolError):
            wire_v1.parse(data)
    assert wire_v1.parse(after).seq == 50
    assert issubclass(errors_v1.ProtocolError, errors_v1.LipsynchError)
    assert ProtocolError.__name__ == errors_v1.ProtocolError.__name__


# -- the sender's filter -----------------------------------------------------------------------


def _run(script: HeadScript, seconds: float, head: HeadPoseQueue | None = None) -> list[HeadPose]:
    head = head or HeadPoseQueue()
    out: list[HeadPose] = []
    for k in range(int(seconds * 50) + 1):  # the send loop's 20 ms ticks
        t = k * 0.02
        for sample in script.advance(t):
            head.put(*sample)
        out += head.take(t)
    return out + head.flush()


def test_a_still_head_sends_nothing_and_one_held_away_is_refreshed() -> None:
    assert _run(HeadScript([(0.0, 0.3, -0.2, 0.0)]), 10.0) == []
    held = _run(HeadScript([(0.0, 20.0, 0.0, 0.0)]), 10.0)
    times = [s[0] for m in held for s in m.samples]
    assert REFRESH < HOLD  # the receiver never lets go of a head held away
    assert times[0] == 0.0 and len(times) == 1 + int(10.0 // REFRESH)  # the first, then every REFRESH s
    assert all(REFRESH <= b - a <= REFRESH + 0.1 for a, b in zip(times, times[1:], strict=False))


def test_jitter_within_the_dead_band_sends_nothing() -> None:
    f = HeadPoseFilter(dead_band=1.5)
    out = [m for k in range(300) for m in f.push(k / 30, (-1) ** k * 0.7, 0.5 * (k % 3 - 1), 0.0)]
    out += f.flush()
    assert out == []


def test_at_most_thirty_samples_a_second_are_taken() -> None:
    f = HeadPoseFilter(dead_band=0.0)
    msgs = [m for k in range(120) for m in f.push(k / 60, 10.0 * (k % 4 > 1), 0.0, 0.0)] + f.flush()
    times = [s[0] for m in msgs for s in m.samples]
    assert f.samples_in == 60 and 50 <= len(times) <= 60
    assert min(b - a for a, b in zip(times, times[1:], strict=False)) >= 0.03 - 1e-9  # whole cs


def test_a_turning_head_is_followed_within_the_dead_band_for_a_few_bytes() -> None:
    script = HeadScript(
        [(0, 0, 0, 0), (1, 0, 0, 0), (1.8, 20, 0, 0), (3.5, 20, 0, 0), (4.0, 20, -10, 0), (4.5, 20, 8, 0),
         (5.0, 20, 0, 0), (6.5, -15, 0, 5), (8.5, -15, 0, 5), (9.5, 0, 0, 0), (12, 0, 0, 0)]
    )  # fmt: skip
    msgs = _run(script, 12.0)
    received = [s for m in msgs for s in parse(encode(m)).samples]  # type: ignore[union-attr]
    worst = max(
        max(abs(a - b) for a, b in zip(head_at(received, k / 100), script.at(k / 100), strict=True))
        for k in range(1200)
    )
    assert worst <= 4.5  # within twice the dead band (a prediction that was close, and its correction)
    bits = sum(len(encode(m)) + 6 for m in msgs) * 8 / 12.0  # with the websocket header and mask
    assert bits < 250


def test_the_relay_passes_head_poses_on_byte_for_byte() -> None:
    from lipsynch.server.config import ServerConfig
    from lipsynch.server.core import RelayCore, Wake

    from .test_server_core import SECRET, call

    core = RelayCore(ServerConfig(secret=SECRET), wall_clock=lambda: 1_800_000_000.0)
    a, b = call(core)
    frame = encode(TURN)
    assert core.receive(a, frame, 0.5) == [Wake(b)]
    queued = core.parties[b].queue.pop()
    assert queued is not None and queued.data == frame
    assert core.metrics.messages_in["head"] == 1


def test_a_peer_that_joins_again_gets_the_head_afresh() -> None:
    head = HeadPoseQueue()
    head.put(1.0, 20.0, 0.0, 0.0)
    assert [m.samples for m in head.take(1.2)] == [((1.0, 20.0, 0.0, 0.0),)]
    head.put(1.5, 20.0, 0.0, 0.0)
    assert head.take(1.7) == []  # unchanged: nothing
    head.restart()
    assert [m.samples for m in head.take(1.8)] == [((1.5, 20.0, 0.0, 0.0),)]
