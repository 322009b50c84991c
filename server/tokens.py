"""Room tokens: an HMAC of the room name under the server secret.

The server stores no tokens, only the secret; a token is
``base64url(HMAC-SHA256(secret, "lipsynch-room:" + room))`` without padding
(43 characters, 256 bits: not guessable). `lipsynch token ROOM` mints one.

Where the secret comes from (`load_secret`), first match wins:

1. ``--secret-file F``: the file's bytes (surrounding whitespace stripped);
2. the ``LIPSYNCH_SECRET`` environment variable;
3. the default secret file ``$XDG_CONFIG_HOME/lipsynch/secret`` (``~/.config/...``),
   created with a random secret, mode 0600, on first use, so that
   ``lipsynch server`` and ``lipsynch token`` agree on one machine with no setup.

An in-process server (the loopback call) needs none of this: `ServerConfig`
defaults to a fresh random secret and `RelayServer.token_for(room)` mints.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import secrets
from pathlib import Path

from lipsynch.common.errors import InvalidInput

SECRET_ENV = "LIPSYNCH_SECRET"
_DOMAIN = b"lipsynch-room:"
MIN_SECRET_BYTES = 16


def generate_secret() -> bytes:
    """32 random bytes, hex-encoded so a secret file stays printable."""
    return secrets.token_hex(32).encode("ascii")


def mint_token(secret: bytes, room: str) -> str:
    """The token that admits a party to `room` on a server holding `secret`."""
    digest = hmac.new(secret, _DOMAIN + room.encode("utf-8"), hashlib.sha256).digest()
    return base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")


def verify_token(secret: bytes, room: str, token: str) -> bool:
    """Constant-time comparison of `token` with the room's token."""
    return hmac.compare_digest(mint_token(secret, room).encode("ascii"), token.encode("utf-8", "replace"))


def default_secret_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "lipsynch" / "secret"


def _read_secret(path: Path) -> bytes:
    try:
        secret = path.read_bytes().strip()
    except OSError as exc:
        raise InvalidInput(f"cannot read secret file {path}: {exc.strerror or exc}") from None
    if len(secret) < MIN_SECRET_BYTES:
        raise InvalidInput(f"secret file {path} holds fewer than {MIN_SECRET_BYTES} bytes")
    return secret


def load_secret(secret_file: str | os.PathLike[str] | None = None, create_default: bool = True) -> bytes:
    """The server secret: --secret-file, else $LIPSYNCH_SECRET, else the default secret file."""
    if secret_file is not None:
        return _read_secret(Path(secret_file))
    env = os.environ.get(SECRET_ENV, "").strip()
    if env:
        if len(env) < MIN_SECRET_BYTES:
            raise InvalidInput(f"{SECRET_ENV} must be at least {MIN_SECRET_BYTES} characters")
        return env.encode("utf-8")
    path = default_secret_path()
    if not path.exists() and create_default:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as out:
                out.write(generate_secret() + b"\n")
        except FileExistsError:
            pass
        except OSError as exc:
            raise InvalidInput(f"cannot create secret file {path}: {exc.strerror or exc}") from None
    return _read_secret(path)
