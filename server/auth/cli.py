"""Mint an access token: who (--party) may join which room (ROOM) until when (--ttl).

  lipsynch token room1 --party alice --ttl 2h
  lipsynch call --server ws://host:8765/ws --room room1 --token="$(lipsynch token room1 --party alice)" ...

Without --party the token admits any party name in the room (simple setups,
one token for both parties). The token is a JWT signed HS256 with claims
room, sub (the party, "*" for any), iat, nbf, exp and jti, and the signing
key's kid in its header: a web backend can mint the same with its own JWT
library and the key file's secret (see the README).

It is signed with the newest key (the last line of the key file) or --kid's,
read as the server reads its keys, first match wins: --key-file F; the
LIPSYNCH_SECRET environment variable; the default key file
$XDG_CONFIG_HOME/lipsynch/secret (~/.config/lipsynch/secret, created on
first use). With --json it prints the token's claims too (its jti is what
goes into the server's denylist to revoke it).
"""

from __future__ import annotations

import argparse
import json
import re

from lipsynch.common.errors import InvalidSpec

from .keys import load_key_source
from .tokens import mint_token

_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400}
MAX_TTL = 366 * 86400


def parse_ttl(text: str) -> float:
    """'90', '90s', '15m', '1h', '7d' -> seconds."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([smhd]?)\s*", text)
    if match is None:
        raise InvalidSpec(f"--ttl {text!r} is not a duration such as 90s, 15m, 1h or 7d")
    seconds = float(match.group(1)) * _UNITS[match.group(2) or "s"]
    if not 1 <= seconds <= MAX_TTL:
        raise InvalidSpec(f"--ttl {text!r} must be between 1 s and 366 days")
    return seconds


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("room", help="room name: 1-64 of A-Z a-z 0-9 . _ -")
    parser.add_argument("--party", metavar="NAME", help="the party's name (default: any party in the room)")
    parser.add_argument(
        "--ttl",
        default="1h",
        metavar="DURATION",
        help="how long the token admits: 90s, 15m, 1h, 7d (default 1h)",
    )
    parser.add_argument(
        "--key-file", "--secret-file", dest="key_file", metavar="F", help="the server's key file (see above)"
    )
    parser.add_argument("--kid", metavar="KID", help="sign with this key of the key file (default: the last)")
    parser.add_argument("--json", action="store_true", help="print the token and its claims as JSON")


def run(args: argparse.Namespace) -> int:
    from lipsynch.common.errors import InvalidField
    from lipsynch.common.wire import Hello

    try:
        Hello(room=args.room, token="x", party=args.party or "check")
    except InvalidField:
        if args.party is not None and not 1 <= len(args.party) <= 64:
            raise InvalidSpec("--party must be 1-64 characters") from None
        raise InvalidSpec(f"room name {args.room!r} must be 1-64 of A-Z a-z 0-9 . _ -") from None
    ttl = parse_ttl(args.ttl)
    key = load_key_source(args.key_file).ring.signing_key(args.kid)
    token = mint_token(key, args.room, args.party, ttl)
    if args.json:
        import jwt

        claims = jwt.decode(token, options={"verify_signature": False})
        print(json.dumps({"token": token, "kid": key.kid, "claims": claims}, indent=2))
    else:
        print(token)
    return 0
