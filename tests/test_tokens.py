"""Access tokens without sockets: minting, every refusal reason, key files, the denylist file."""

from __future__ import annotations

import base64
import json
import os
import time

import jwt
import msgpack
import pytest

from lipsynch.common.errors import InvalidInput, InvalidToken
from lipsynch.common.wire import MAX_TOKEN_CHARS, Hello, encode, parse
from lipsynch.server import close_codes
from lipsynch.server.auth.cli import parse_ttl
from lipsynch.server.auth.denylist import FileDenylist, parse_denylist
from lipsynch.server.auth.keys import SECRET_ENV, KeyRing, SigningKey, load_key_source
from lipsynch.server.auth.tokens import (
    CLOCK_SKEW,
    TokenRefused,
    TokenVerifier,
    mint_room_token,
    mint_token,
)
from lipsynch.server.config import ServerConfig
from lipsynch.server.core import Close, RelayCore

K1 = SigningKey("k1", b"first-key-0123456789abcdef0123456789")
K2 = SigningKey("k2", b"second-key-0123456789abcdef012345678")
RING = KeyRing((K1, K2))


def b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode()


def forged(header: dict, claims: dict, signature: bytes = b"\x00" * 32) -> str:
    """A token with any header and claims, and a signature that is not one."""
    return ".".join((b64(json.dumps(header).encode()), b64(json.dumps(claims).encode()), b64(signature)))


def claims(**over) -> dict:
    now = int(time.time())
    return {"room": "r1", "sub": "alice", "iat": now, "nbf": now, "exp": now + 600, "jti": "j1", **over}


def refusal(verifier: TokenVerifier, token: str, room: str = "r1", party: str = "alice") -> str:
    with pytest.raises(TokenRefused) as info:
        verifier.verify(token, room, party)
    return info.value.kind


def test_a_minted_token_carries_every_claim_and_the_kid():
    token = mint_token(K2, "r1", "alice", ttl=90, now=1_800_000_000, jti="abc")
    header = jwt.get_unverified_header(token)
    assert header["alg"] == "HS256" and header["kid"] == "k2"
    payload = jwt.decode(
        token,
        K2.secret,
        algorithms=["HS256"],
        options={"verify_exp": False, "verify_nbf": False, "verify_iat": False},
    )
    assert payload == {
        "room": "r1",
        "sub": "alice",
        "iat": 1_800_000_000,
        "nbf": 1_800_000_000,
        "exp": 1_800_000_090,
        "jti": "abc",
    }
    assert jwt.decode(mint_token(K1, "r1"), K1.secret, algorithms=["HS256"])["sub"] == "*"
    assert mint_token(K1, "r1") != mint_token(K1, "r1")  # a fresh jti each time


def test_a_fresh_token_admits_its_party_and_each_fault_names_its_reason():
    verifier = TokenVerifier(RING)
    now = time.time()
    good = mint_token(K1, "r1", "alice")
    assert verifier.verify(good, "r1", "alice").jti
    assert verifier.verify(mint_token(K2, "r1", None), "r1", "anyone").jti  # any party
    assert refusal(verifier, good, party="eve") == "wrong_party"
    assert refusal(verifier, good, room="r2") == "wrong_room"
    other = SigningKey("k1", b"not-this-servers-key-0123456789abcdef")
    assert refusal(verifier, mint_token(other, "r1", "alice")) == "bad_signature"
    assert refusal(verifier, mint_token(SigningKey("k9", K1.secret), "r1", "alice")) == "bad_signature"
    for i in range(len(good)):  # one character changed anywhere: never admitted
        swapped = good[:i] + ("B" if good[i] != "B" else "C") + good[i + 1 :]
        assert refusal(verifier, swapped) in {
            "bad_signature",
            "malformed",
            "algorithm",
            "claims",
            "wrong_room",
            "wrong_party",
        }, i
    expired = mint_token(K1, "r1", "alice", ttl=60, now=now - 60 - CLOCK_SKEW - 5)
    assert refusal(verifier, expired) == "expired"
    early = mint_token(K1, "r1", "alice", not_before=now + CLOCK_SKEW + 60)
    assert refusal(verifier, early) == "not_yet_valid"
    # Within the documented skew both ways, clocks that disagree a little still admit.
    late = mint_token(K1, "r1", "alice", ttl=60, now=now - 60 - CLOCK_SKEW + 5)
    assert verifier.verify(late, "r1", "alice")
    assert verifier.verify(mint_token(K1, "r1", "alice", not_before=now + CLOCK_SKEW - 5), "r1", "alice")


def test_reasons_are_short_and_say_nothing_of_the_key():
    verifier = TokenVerifier(RING)
    for token in (mint_token(K1, "r1", "bob"), "a.b.c", "not-a-jwt", mint_token(K1, "r2", "alice")):
        with pytest.raises(TokenRefused) as info:
            verifier.verify(token, "r1", "alice")
        reason = info.value.reason
        assert reason.startswith("token ") and len(reason.encode()) <= 123
        assert K1.secret.decode() not in reason and "k1" not in reason and "r2" not in reason


@pytest.mark.parametrize(
    "token, kind",
    [
        ("not a jwt at all", "malformed"),
        ("eyJhbGciOiJIUzI1NiJ9.e30", "malformed"),
        ("a.b.c", "malformed"),
        (forged({"alg": "none", "typ": "JWT"}, claims(), b""), "algorithm"),
        (forged({"alg": "RS256", "kid": "k1"}, claims(), b"\x01" * 256), "algorithm"),
        (forged({"alg": "ES256"}, claims(), b"\x01" * 64), "algorithm"),
        (forged({"alg": "HS512", "kid": "k1"}, claims()), "algorithm"),
        (forged({"alg": "HS256", "kid": 7}, claims()), "malformed"),
    ],
)
def test_tokens_that_are_not_ours_are_refused(token, kind):
    for ring in (RING, KeyRing((K1,))):  # one key takes a shorter path: the same verdicts
        assert refusal(TokenVerifier(ring), token) == kind


@pytest.mark.parametrize(
    "bad, kind",
    [
        ({"room": 1}, "claims"),
        ({"sub": ["alice"]}, "claims"),
        ({"exp": "tomorrow"}, "claims"),
        ({"nbf": {"t": 1}}, "claims"),
        ({"iat": "now"}, "claims"),
        ({"jti": 5}, "claims"),
        ({"jti": None}, "claims"),
    ],
)
def test_signed_claims_of_the_wrong_type_are_refused(bad, kind):
    token = jwt.encode(claims(**bad), K1.secret, algorithm="HS256", headers={"kid": "k1"})
    assert refusal(TokenVerifier(RING), token) == kind


@pytest.mark.parametrize("missing", ["room", "sub", "exp", "jti"])
def test_a_token_without_a_required_claim_is_refused(missing):
    payload = claims()
    del payload[missing]
    token = jwt.encode(payload, K1.secret, algorithm="HS256")
    with pytest.raises(TokenRefused, match=f"lacks the {missing} claim"):
        TokenVerifier(RING).verify(token, "r1", "alice")


def test_a_kidless_token_is_tried_under_every_key_and_rotation_swaps_keys():
    verifier = TokenVerifier(KeyRing.single(K1.secret))
    old = mint_token(K1.secret, "r1", "alice")
    new = mint_token(K2.secret, "r1", "alice")
    assert refusal(verifier, new) == "bad_signature"
    verifier.keys = KeyRing((SigningKey("a", K1.secret), SigningKey(None, K2.secret)))
    assert verifier.verify(old, "r1", "alice") and verifier.verify(new, "r1", "alice")
    verifier.keys = KeyRing.single(K2.secret)
    assert refusal(verifier, old) == "bad_signature"
    assert verifier.mint("r1", "alice").count(".") == 2


def test_old_room_tokens_are_refused_with_how_to_mint_unless_admitted():
    old = mint_room_token(K1.secret, "r1")
    assert len(old) == 43
    with pytest.raises(TokenRefused, match="lipsynch token ROOM") as info:
        TokenVerifier(RING).verify(old, "r1", "alice")
    assert info.value.kind == "room_token"
    lenient = TokenVerifier(RING, accept_room_tokens=True)
    assert lenient.verify(old, "r1", "anyone").jti is None
    assert lenient.verify(mint_room_token(K2.secret, "r1"), "r1", "x").jti is None
    assert refusal(lenient, old, room="r2") == "bad_signature"
    assert lenient.verify(mint_token(K1, "r1", "alice"), "r1", "alice").jti  # JWTs too


def test_the_hello_takes_a_jwt_and_refuses_what_cannot_be_a_token():
    token = mint_token(K1, "r1", "alice")
    assert parse(encode(Hello("r1", token, "alice"))).token == token
    assert Hello("r1", "x" * MAX_TOKEN_CHARS, "alice")
    for bad in ("", "x" * (MAX_TOKEN_CHARS + 1), "x" * 100_000, "has space", "tok\u00e9n", "a/b+c="):
        with pytest.raises(InvalidToken):
            Hello("r1", bad, "alice")


def test_the_core_refuses_bad_tokens_with_4001_and_a_reason_and_revokes_by_jti(tmp_path):
    denylist_file = tmp_path / "denied"
    denylist_file.write_text("# revoked\n")
    denylist = FileDenylist(denylist_file)
    config = ServerConfig(secret=K1.secret)
    core = RelayCore(config, tokens=TokenVerifier(KeyRing.single(K1.secret), denylist))
    cases = {
        "wrong party": (mint_token(K1.secret, "r1", "bob"), "token is for another party"),
        "100 kB": ("A" * 100_000, "bad token: hello token is longer than 4096 characters"),
        "old": (mint_room_token(K1.secret, "r1"), "old-style"),
    }
    for name, (token, reason) in cases.items():
        conn, _ = core.connect(0.0)
        frame = msgpack.packb({"v": 1, "t": "hello", "room": "r1", "token": token, "party": "alice"})
        (close,) = [a for a in core.receive(conn, frame, 0.0) if isinstance(a, Close)]
        assert close.code == close_codes.BAD_TOKEN and reason in close.reason, name
    a, _ = core.connect(0.0)
    b, _ = core.connect(0.0)
    core.receive(a, encode(Hello("r1", mint_token(K1.secret, "r1", "alice", jti="ja"), "alice")), 0.0)
    core.receive(b, encode(Hello("r1", mint_token(K1.secret, "r1", None, jti="jb"), "bob")), 0.0)
    assert core.admitted(a) and core.admitted(b) and core.revoke(frozenset()) == []
    denylist_file.write_text("# revoked\njb 1800000000 leaked\n")
    os.utime(denylist_file, ns=(1, 1))  # a different stamp even within one clock tick
    new = denylist.refresh()
    assert new == {"jb"} and denylist.refresh() == frozenset()
    actions = core.revoke(new)
    (close,) = [x for x in actions if isinstance(x, Close)]
    assert (close.conn_id, close.code, close.reason) == (b, close_codes.TOKEN_REVOKED, "token revoked")
    assert core.parties[b].closing and not core.parties[a].closing
    assert core.rooms["r1"].parties == [core.parties[a]]
    c, _ = core.connect(0.0)
    again = encode(Hello("r1", mint_token(K1.secret, "r1", None, jti="jb"), "carol"))
    (close,) = [x for x in core.receive(c, again, 0.0) if isinstance(x, Close)]
    assert (close.code, close.reason) == (close_codes.BAD_TOKEN, "token revoked")


def test_denylist_files_ignore_comments_and_keep_entries_when_unreadable(tmp_path):
    assert parse_denylist("a\n  b  2026-01-01 laptop stolen\n# c\n\n") == {"a", "b"}
    path = tmp_path / "d"
    path.write_text("a\n")
    denylist = FileDenylist(path)
    assert denylist.is_revoked("a") and not denylist.is_revoked("b")
    path.unlink()
    assert denylist.refresh() == frozenset() and denylist.is_revoked("a")
    path.write_text("a\nb\n")
    assert denylist.refresh() == {"b"}
    with pytest.raises(InvalidInput, match="cannot read denylist"):
        FileDenylist(tmp_path / "missing")


def test_key_files_name_keys_and_refuse_what_would_be_unsafe():
    ring = KeyRing.parse("# keys\nk1 first-key-0123456789abcdef0123456789\n\nk2  " + "s" * 40 + "\n", "f")
    assert ring.kids == ["k1", "k2"] and ring.signing_key().kid == "k2" and ring.signing_key("k1").kid == "k1"
    assert KeyRing.parse("x" * 64, "f").kids == ["(no kid)"]
    for text, message in [
        ("", "holds no key"),
        ("k1 short", "line 1: key k1 is shorter than 32 bytes"),
        (f"k1 {'a' * 40}\nk1 {'b' * 40}", "line 2: two keys have the same kid"),
        ("a b c", "line 1: expected"),
        (f"bad/kid {'a' * 40}", "line 1: kid"),
    ]:
        with pytest.raises(InvalidInput, match=message) as info:
            KeyRing.parse(text, "f")
        assert "a" * 40 not in str(info.value)
    with pytest.raises(InvalidInput, match="no key with kid"):
        ring.signing_key("k3")


def test_key_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    monkeypatch.delenv(SECRET_ENV, raising=False)
    first = load_key_source()
    path = tmp_path / "cfg" / "lipsynch" / "secret"
    assert first.path == path and (os.stat(path).st_mode & 0o777) == 0o600
    assert first.ring.kids == ["k1"] and load_key_source().ring == first.ring
    monkeypatch.setenv(SECRET_ENV, "from-the-environment-0123456789abc")
    env = load_key_source()
    assert env.path is None and env.ring.signing_key().secret == b"from-the-environment-0123456789abc"
    monkeypatch.setenv(SECRET_ENV, "too-short")
    with pytest.raises(InvalidInput, match="at least 32"):
        load_key_source()
    legacy = tmp_path / "s"
    legacy.write_bytes(b"  an-old-one-line-secret-file-0123456789\n")
    assert load_key_source(legacy).ring.kids == ["(no kid)"]
    with pytest.raises(InvalidInput, match="cannot read key file"):
        load_key_source(tmp_path / "missing")


def test_ttl_durations():
    texts = ("90", "90s", "15m", "1h", "1.5h", "7d")
    assert [parse_ttl(t) for t in texts] == [90, 90, 900, 3600, 5400, 604800]
    for bad in ("", "1w", "-1h", "0", "400d", "1h30m"):
        with pytest.raises(InvalidInput):
            parse_ttl(bad)
