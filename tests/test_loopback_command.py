"""Party A's command line in the loopback: every room and every token reach it intact."""

from __future__ import annotations

import random
import string
from pathlib import Path

from lipsynch.client.cli import command_parser
from lipsynch.client.measurement.loopback import LoopbackOptions, sender_command
from lipsynch.server.auth.tokens import mint_room_token
from lipsynch.server.config import ServerConfig
from lipsynch.server.core import RelayCore


def test_every_room_and_token_parse_back() -> None:
    rng = random.Random(11)
    core = RelayCore(ServerConfig())
    _, parser = command_parser("call")
    alphabet = string.ascii_letters + string.digits + "._-"
    leading_dash = 0
    for _ in range(400):
        room = "".join(rng.choice(alphabet) for _ in range(rng.randint(1, 64)))
        # Access tokens (JWTs) begin with "eyJ"; old room tokens and values a web backend might
        # hand out can begin with '-' (a shape the relay would refuse, but argv must carry it intact).
        token = rng.choice([core.token_for(room), mint_room_token(core.config.secret, room),
                            "-" + core.token_for(room)])  # fmt: skip
        leading_dash += token.startswith("-") or room.startswith("-")
        argv = sender_command(
            LoopbackOptions(audio=Path("a.wav"), out=Path("out"), room=room), "ws://127.0.0.1:1/ws", token
        )
        assert argv[1:5] == ["-m", "lipsynch.client.cli", "call", "--server"]
        ns = parser.parse_args(argv[4:])
        assert (ns.room, ns.token, ns.audio) == (room, token, Path("a.wav"))
    assert leading_dash >= 10  # the case that broke: a token or room beginning with '-'
