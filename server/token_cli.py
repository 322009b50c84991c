"""Print the token that admits a party to ROOM.

  lipsynch token room1
  lipsynch call --server ws://host:8765/ws --room room1 --token "$(lipsynch token room1)" ...

The token is an HMAC of the room name under the server's secret, so run
this where the server's secret is: it is read as the server reads it,
first match wins: --secret-file F; the LIPSYNCH_SECRET environment
variable; the default secret file $XDG_CONFIG_HOME/lipsynch/secret
(~/.config/lipsynch/secret, created on first use).
"""

from __future__ import annotations

import argparse

from lipsynch.common.errors import InvalidSpec

from .tokens import load_secret, mint_token


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("room", help="room name: 1-64 of A-Z a-z 0-9 . _ -")
    parser.add_argument("--secret-file", metavar="F", help="file holding the server's token secret")


def run(args: argparse.Namespace) -> int:
    from lipsynch.common.errors import InvalidField
    from lipsynch.common.wire import Hello

    try:
        Hello(room=args.room, token="x", party="check")
    except InvalidField:
        raise InvalidSpec(f"room name {args.room!r} must be 1-64 of A-Z a-z 0-9 . _ -") from None
    print(mint_token(load_secret(args.secret_file), args.room))
    return 0
