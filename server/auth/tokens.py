"""Access tokens: JWTs (HS256, through PyJWT) that say who may join which room until when.

Claims (`mint_token` writes them all; any web backend's JWT library can too):

- ``room``: the room the token admits to;
- ``sub``: the party's name, which must equal the hello's party; ``"*"`` admits any name;
- ``exp``, ``nbf``, ``iat``: the time window, in seconds since the epoch (``exp`` required);
- ``jti``: the token's id, for revoking it alone (required);
- header ``kid``: which of the relay's keys signed it (optional; without it every key is tried).

The relay admits a hello only when the algorithm is HS256, the signature
checks under one of its keys, the window contains the relay's wall clock
(with `CLOCK_SKEW` seconds of leeway either way, for clocks that disagree a
little), the room and the party match, and the jti is not revoked.
Otherwise it closes with 4001 and a reason that names which check failed
and nothing more (`TokenRefused`). The window is checked at the hello
only: a token that expires during a call does not end it, a revoked one does.

Old-style room tokens (an HMAC of the room name, no expiry, no party) are
refused with a message that says how to mint a new one, unless the relay
runs with ``--accept-room-tokens`` (a transition period).
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import secrets
import time
from dataclasses import dataclass
from typing import Any

import jwt
from jwt import exceptions as jwt_errors
from jwt.utils import base64url_decode

from .denylist import Denylist, NoDenylist
from .keys import KeyRing, SigningKey

ALGORITHM = "HS256"
#: Leeway, in seconds, for `exp`, `nbf` and `iat` against the relay's clock.
CLOCK_SKEW = 30.0
DEFAULT_TTL = 3600.0
#: The `sub` of a token that admits any party name.
ANY_PARTY = "*"
REQUIRED_CLAIMS = ("room", "sub", "exp", "jti")
_ROOM_TOKEN_DOMAIN = b"lipsynch-room:"
_ROOM_TOKEN_CHARS = 43
_ROOM_TOKEN_REFUSED = (
    "old-style room tokens are no longer accepted: mint an access token with 'lipsynch token ROOM'"
)


class TokenRefused(Exception):
    """A token that does not admit this party: `reason` goes into the 4001 close, `kind` into metrics."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind
        self.reason = reason


@dataclass(frozen=True)
class Admission:
    """What an accepted token says: its jti (None for an old room token) and its expiry."""

    jti: str | None
    expires: float | None


def mint_token(
    key: SigningKey | bytes,
    room: str,
    party: str | None = None,
    ttl: float = DEFAULT_TTL,
    now: float | None = None,
    jti: str | None = None,
    not_before: float | None = None,
) -> str:
    """A token for `party` (any party when None) in `room`, valid from now (or `not_before`) for `ttl` s.

    `key` may be a bare secret: a key without a kid.
    """
    if isinstance(key, bytes):
        key = SigningKey(None, key)
    issued = int(time.time() if now is None else now)
    claims: dict[str, Any] = {
        "room": room,
        "sub": ANY_PARTY if party is None else party,
        "iat": issued,
        "nbf": issued if not_before is None else int(not_before),
        "exp": issued + int(round(ttl)),
        "jti": jti or secrets.token_urlsafe(12),
    }
    headers = {"kid": key.kid} if key.kid is not None else None
    return jwt.encode(claims, key.secret, algorithm=ALGORITHM, headers=headers)


def unverified_claims(token: str) -> dict[str, Any] | None:
    """A JWT's claims, unchecked (for a participant to see what its token says), or None."""
    try:
        claims = jwt.decode(token, options={"verify_signature": False})
    except jwt_errors.PyJWTError:
        return None
    return claims if isinstance(claims, dict) else None


def mint_room_token(secret: bytes, room: str) -> str:
    """An old-style room token (for the transition period and its tests)."""
    digest = hmac.new(secret, _ROOM_TOKEN_DOMAIN + room.encode("utf-8"), hashlib.sha256).digest()
    return base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")


def _refused(kind: str, reason: str) -> TokenRefused:
    return TokenRefused(kind, f"token {reason}")


_WRONG_TYPE = (jwt_errors.InvalidSubjectError, jwt_errors.InvalidJTIError, jwt_errors.InvalidIssuedAtError)


def _map_error(exc: jwt_errors.InvalidTokenError) -> TokenRefused:
    """PyJWT's verdict as one of the relay's reasons (none says more than which check failed)."""
    if isinstance(exc, jwt_errors.InvalidSignatureError):
        return _refused("bad_signature", "has a bad signature")
    if isinstance(exc, jwt_errors.ExpiredSignatureError):
        return _refused("expired", "expired")
    if isinstance(exc, jwt_errors.ImmatureSignatureError):
        return _refused("not_yet_valid", "is not yet valid")
    if isinstance(exc, jwt_errors.InvalidAlgorithmError):
        return _refused("algorithm", f"algorithm not accepted: this server takes {ALGORITHM} only")
    if isinstance(exc, jwt_errors.MissingRequiredClaimError):
        return _refused("claims", f"lacks the {exc.claim} claim")
    if isinstance(exc, _WRONG_TYPE):
        return _refused("claims", "has a claim of the wrong type")
    if isinstance(exc, jwt_errors.DecodeError) and "claim" in str(exc):  # exp/nbf/iat not numbers
        return _refused("claims", "has a claim of the wrong type")
    return _refused("malformed", "is not a well-formed JWT")


class TokenVerifier:
    """Checks a hello's token against the current keys and denylist; `keys` may be replaced at any time."""

    def __init__(
        self,
        keys: KeyRing,
        denylist: Denylist | None = None,
        clock_skew: float = CLOCK_SKEW,
        accept_room_tokens: bool = False,
    ) -> None:
        self.denylist: Denylist = denylist if denylist is not None else NoDenylist()
        self.clock_skew = clock_skew
        self.accept_room_tokens = accept_room_tokens
        self._jwt = jwt.PyJWT(options={"require": list(REQUIRED_CLAIMS), "enforce_minimum_key_length": True})
        self.keys = keys

    @property
    def keys(self) -> KeyRing:
        return self._keys

    @keys.setter
    def keys(self, ring: KeyRing) -> None:
        # A PyJWK binds its secret to HS256: no header can have it used under another algorithm.
        self._keys = ring
        self._by_kid = {key.kid: self._jwk(key) for key in ring.keys}
        self._single = list(self._by_kid.values()) if len(ring.keys) == 1 else []

    @staticmethod
    def _jwk(key: SigningKey) -> jwt.PyJWK:
        k = base64.urlsafe_b64encode(key.secret).rstrip(b"=").decode("ascii")
        return jwt.PyJWK({"kty": "oct", "k": k, "alg": ALGORITHM})

    def mint(self, room: str, party: str | None = None, ttl: float = DEFAULT_TTL) -> str:
        return mint_token(self._keys.signing_key(), room, party, ttl)

    def verify(self, token: str, room: str, party: str) -> Admission:
        """The admission `token` grants `party` in `room`, or `TokenRefused` saying which check failed."""
        if token.count(".") != 2:
            return self._room_token(token, room)
        candidates = self._candidates(token)
        claims: dict[str, Any] | None = None
        for index, key in enumerate(candidates):
            try:
                claims = self._jwt.decode(token, key, algorithms=[ALGORITHM], leeway=self.clock_skew)
                break
            except jwt_errors.InvalidSignatureError as exc:
                if index == len(candidates) - 1:
                    raise _map_error(exc) from None
            except jwt_errors.InvalidTokenError as exc:
                raise _map_error(exc) from None
            except jwt_errors.PyJWTError:
                raise _refused("malformed", "is not a well-formed JWT") from None
        if claims is None:
            raise _refused("bad_signature", "has a bad signature")
        token_room, sub, jti, exp = claims["room"], claims["sub"], claims["jti"], claims["exp"]
        if type(token_room) is not str:
            raise _refused("claims", "has a claim of the wrong type")
        if token_room != room:
            raise _refused("wrong_room", "is for another room")
        if sub != ANY_PARTY and sub != party:
            raise _refused("wrong_party", "is for another party")
        if self.denylist.is_revoked(jti):
            raise _refused("revoked", "revoked")
        return Admission(jti, float(exp))

    def _candidates(self, token: str) -> list[jwt.PyJWK]:
        """The keys to try: the one the header's kid names, or every key when it names none.

        With one key there is nothing to choose: PyJWT's own checks (algorithm, header,
        signature) give the same verdicts, a few microseconds sooner.
        """
        if len(self._single) == 1:
            return self._single
        kid = self._header_kid(token)
        if kid is None:
            return list(self._by_kid.values())
        key = self._by_kid.get(kid)
        if key is None:
            raise _refused("bad_signature", "has a bad signature")
        return [key]

    @staticmethod
    def _header_kid(token: str) -> str | None:
        """The header's kid, to pick the key (PyJWT checks the whole token again, signature and all)."""
        try:
            header = json.loads(base64url_decode(token.partition(".")[0]))
        except (ValueError, binascii.Error):
            raise _refused("malformed", "is not a well-formed JWT") from None
        if not isinstance(header, dict):
            raise _refused("malformed", "is not a well-formed JWT")
        if header.get("alg") != ALGORITHM:
            raise _refused("algorithm", f"algorithm not accepted: this server takes {ALGORITHM} only")
        kid = header.get("kid")
        if kid is not None and type(kid) is not str:
            raise _refused("malformed", "is not a well-formed JWT")
        return kid

    def _room_token(self, token: str, room: str) -> Admission:
        if len(token) != _ROOM_TOKEN_CHARS:
            raise _refused("malformed", "is not a JWT (mint one with 'lipsynch token ROOM')")
        if not self.accept_room_tokens:
            raise TokenRefused("room_token", _ROOM_TOKEN_REFUSED)
        given = token.encode("ascii", "replace")
        for key in self._keys.keys:
            if hmac.compare_digest(mint_room_token(key.secret, room).encode("ascii"), given):
                return Admission(None, None)
        raise _refused("bad_signature", "has a bad signature")
