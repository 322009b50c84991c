"""Mint an access token: who (--party) may join which room (ROOM) until when (--ttl).

  lipsynch token room1 --party alice --ttl 2h
  lipsynch call --server ws://host:8765/ws --room room1 --token="$(lipsynch token room1 --party alice)" ...
  lipsynch token room1 --party alice --url http://host:8765/

With --url (the address of the relay's call page, http:// or https://) it
prints the invite link instead of the bare token: that address with room,
token and name (the party, when --party is given) in its query, anything
already in the query kept. Whoever opens the link joins the room in their
browser; the page takes the token out of the address bar once it has read
it. The link admits for as long as its token does (--ttl): send it only to
the party it names.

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
goes into the server's denylist to revoke it), and with --url the link.
"""

from __future__ import annotations

import argparse
import json
import re
from urllib.parse import parse_qsl, quote, urlencode, urlsplit, urlunsplit

from lipsynch.common.errors import InvalidSpec

from .keys import load_key_source
from .tokens import mint_token

_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400}
MAX_TTL = 366 * 86400
#: The query fields of an invite link that the link itself sets.
INVITE_FIELDS = ("room", "token", "name")


def parse_ttl(text: str) -> float:
    """'90', '90s', '15m', '1h', '7d' -> seconds."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([smhd]?)\s*", text)
    if match is None:
        raise InvalidSpec(f"--ttl {text!r} is not a duration such as 90s, 15m, 1h or 7d")
    seconds = float(match.group(1)) * _UNITS[match.group(2) or "s"]
    if not 1 <= seconds <= MAX_TTL:
        raise InvalidSpec(f"--ttl {text!r} must be between 1 s and 366 days")
    return seconds


def invite_link(page: str, room: str, token: str, party: str | None) -> str:
    """The call page's address `page` with `room`, `token` and `name` (when `party`) in its query.

    Fields the address already has are kept, except those three; everything is percent-encoded
    (a space as %20). `InvalidSpec` when `page` is not an http:// or https:// address with a host.
    """
    hint = "the call page's address, such as http://HOST:8765/"
    try:
        parts = urlsplit(page.strip())
        port = parts.port  # a port that is not a number raises here
    except ValueError as exc:
        raise InvalidSpec(f"--url {page!r} is not {hint} ({exc})") from None
    if parts.scheme not in ("http", "https"):
        given = f"is a {parts.scheme}:// address" if "://" in page else "has no http:// or https://"
        raise InvalidSpec(f"--url {page!r} {given}: give {hint}")
    if not parts.hostname:
        raise InvalidSpec(f"--url {page!r} names no host: give {hint}")
    if port == 0:
        raise InvalidSpec(f"--url {page!r} has port 0: give {hint}")
    if parts.path.rstrip("/") == "/ws":
        raise InvalidSpec(f"--url {page!r} is the relay's websocket: give the page's address, {hint}")
    kept = [(k, v) for k, v in parse_qsl(parts.query, keep_blank_values=True) if k not in INVITE_FIELDS]
    fields = [("room", room), ("token", token)] + ([("name", party)] if party is not None else [])
    query = urlencode(kept + fields, quote_via=quote, safe="")
    return urlunsplit((parts.scheme, parts.netloc, parts.path or "/", query, parts.fragment))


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
    parser.add_argument(
        "--url",
        metavar="URL",
        help="print the invite link instead: the call page's address (http://HOST:PORT/) with the room, "
        "the token and the party's name in its query",
    )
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
    if args.url is not None:
        invite_link(args.url, args.room, "check", args.party)  # a bad address is told before a key is read
    key = load_key_source(args.key_file).ring.signing_key(args.kid)
    token = mint_token(key, args.room, args.party, ttl)
    link = invite_link(args.url, args.room, token, args.party) if args.url is not None else None
    if args.json:
        import jwt

        claims = jwt.decode(token, options={"verify_signature": False})
        minted: dict[str, object] = {"token": token, "kid": key.kid, "claims": claims}
        if link is not None:
            minted["url"] = link
        print(json.dumps(minted, indent=2))
    else:
        print(link if link is not None else token)
    return 0
