"""The keys access tokens are signed with, and where the relay and `lipsynch token` find them.

A key file holds one key per line, ``KID SECRET``; blank lines and lines
starting with ``#`` are ignored. The kid (1-64 of A-Z a-z 0-9 . _ -) goes
into a token's header, so the relay finds the key at once; a line holding
only a secret is a key without a kid (the one-line secret files of earlier
versions are such files; at most one per file). A secret is at least 32
bytes (RFC 7518 asks HS256 keys for 256 bits).

Every key in the file verifies tokens; `lipsynch token` signs with the last
one (or ``--kid``). To rotate: append a line with a new kid (the relay
rereads the file when it changes, so calls go on and new tokens work at
once), and delete the old line once the tokens signed with it have
expired. Replace the file atomically (write a copy, then rename it), or
the relay may read it half-written; a file that does not parse is logged
and the keys in use are kept.

Where the keys come from (`load_key_source`), first match wins:

1. ``--key-file F``;
2. the ``LIPSYNCH_SECRET`` environment variable: one key without a kid;
3. the default key file ``$XDG_CONFIG_HOME/lipsynch/secret`` (``~/.config/...``),
   created with one random key, mode 0600, on first use, so that
   ``lipsynch server`` and ``lipsynch token`` agree on one machine with no setup.
"""

from __future__ import annotations

import os
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from lipsynch.common.errors import InvalidInput

SECRET_ENV = "LIPSYNCH_SECRET"
#: HS256 keys shorter than the hash (256 bits) are refused, as RFC 7518 section 3.2 asks.
MIN_KEY_BYTES = 32
_KID_RE = re.compile(r"[A-Za-z0-9._-]{1,64}")
#: The kid of the key written into a new default key file.
FIRST_KID = "k1"


def generate_secret() -> bytes:
    """32 random bytes, hex-encoded so a key file stays printable."""
    return secrets.token_hex(32).encode("ascii")


@dataclass(frozen=True)
class SigningKey:
    """One HS256 key; `kid` None for a key without an id."""

    kid: str | None
    secret: bytes = field(repr=False)


@dataclass(frozen=True)
class KeyRing:
    """The keys a relay accepts tokens under; the last one signs new tokens."""

    keys: tuple[SigningKey, ...]

    def __post_init__(self) -> None:
        if not self.keys:
            raise InvalidInput("no keys: a key file needs at least one 'KID SECRET' line")
        kids = [key.kid for key in self.keys]
        if len(set(kids)) != len(kids):
            raise InvalidInput("two keys have the same kid (or two keys have none)")
        for key in self.keys:
            if len(key.secret) < MIN_KEY_BYTES:
                raise InvalidInput(f"key {key.kid or '(no kid)'} is shorter than {MIN_KEY_BYTES} bytes")
            if key.kid is not None and not _KID_RE.fullmatch(key.kid):
                raise InvalidInput(f"kid {key.kid[:64]!r} must be 1-64 of A-Z a-z 0-9 . _ -")

    @classmethod
    def single(cls, secret: bytes, kid: str | None = None) -> KeyRing:
        return cls((SigningKey(kid, secret),))

    @classmethod
    def parse(cls, text: str, source: str) -> KeyRing:
        """The keys in a key file's text; errors name `source` and the line, never a secret."""
        keys: list[SigningKey] = []
        for number, line in enumerate(text.splitlines(), 1):
            fields = line.split()
            if not fields or fields[0].startswith("#"):
                continue
            if len(fields) > 2:
                raise InvalidInput(f"{source} line {number}: expected 'KID SECRET' or 'SECRET'")
            kid, secret = (fields[0], fields[1]) if len(fields) == 2 else (None, fields[0])
            try:
                keys.append(SigningKey(kid, secret.encode("utf-8")))
                cls(tuple(keys))
            except InvalidInput as exc:
                raise InvalidInput(f"{source} line {number}: {exc}") from None
        if not keys:
            raise InvalidInput(f"{source} holds no key")
        return cls(tuple(keys))

    @property
    def kids(self) -> list[str]:
        """The key ids, for logs (never the secrets)."""
        return [key.kid or "(no kid)" for key in self.keys]

    def signing_key(self, kid: str | None = None) -> SigningKey:
        """The key that signs new tokens: the one named `kid`, else the newest (last)."""
        if kid is None:
            return self.keys[-1]
        for key in self.keys:
            if key.kid == kid:
                return key
        raise InvalidInput(f"no key with kid {kid!r} (the keys are {', '.join(self.kids)})")


def default_key_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "lipsynch" / "secret"


def read_key_file(path: Path) -> KeyRing:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not UTF-8 text"
        raise InvalidInput(f"cannot read key file {path}: {why}") from None
    return KeyRing.parse(text, f"key file {path}")


@dataclass(frozen=True)
class KeySource:
    """Where the keys came from: a file to watch for rotation, or a fixed ring (the environment)."""

    ring: KeyRing
    path: Path | None = None


def load_key_source(key_file: str | os.PathLike[str] | None = None, create_default: bool = True) -> KeySource:
    """The keys: --key-file, else $LIPSYNCH_SECRET, else the default key file (created if missing)."""
    if key_file is not None:
        path = Path(key_file)
        return KeySource(read_key_file(path), path)
    env = os.environ.get(SECRET_ENV, "").strip()
    if env:
        if len(env.encode("utf-8")) < MIN_KEY_BYTES:
            raise InvalidInput(f"{SECRET_ENV} must be at least {MIN_KEY_BYTES} bytes")
        return KeySource(KeyRing.single(env.encode("utf-8")))
    path = default_key_path()
    if not path.exists() and create_default:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as out:
                out.write(FIRST_KID.encode("ascii") + b" " + generate_secret() + b"\n")
        except FileExistsError:
            pass
        except OSError as exc:
            raise InvalidInput(f"cannot create key file {path}: {exc.strerror or exc}") from None
    return KeySource(read_key_file(path), path)
