"""Revoked tokens: a denylist of `jti` values the relay consults at every hello and polls for news.

`Denylist` is what the relay needs of a source: `is_revoked(jti)` at a
hello (an in-memory lookup, no I/O), and `refresh()`, called every
`ServerConfig.reload_interval` seconds, which learns of revocations since
the last call and returns them, so that parties already in a call with a
revoked token are disconnected (close code 4011). `FileDenylist` is the
file source, `MemoryDenylist` one for a program that embeds the relay
(`RelayServer(config, denylist=...)`); a shared store (a Redis set, for a
relay of several nodes) fits the same two methods.

A denylist file holds one jti per line; anything after the first word, blank
lines and lines starting with ``#`` are ignored (so ``JTI EXPIRY # who``
lines are fine). Entries may be deleted once their token has expired.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Protocol

from lipsynch.common.errors import InvalidInput

from .watched_file import WatchedFile

log = logging.getLogger("lipsynch.server")


class Denylist(Protocol):
    def is_revoked(self, jti: str) -> bool:
        """Whether the token with this jti is revoked (no I/O: called for every hello)."""
        ...

    def refresh(self) -> frozenset[str]:
        """Learn of new revocations (cheap, non-blocking); returns the jtis revoked since the last call."""
        ...


class NoDenylist:
    """No token is revoked."""

    def is_revoked(self, jti: str) -> bool:
        return False

    def refresh(self) -> frozenset[str]:
        return frozenset()


class MemoryDenylist:
    """Revocations made in this process (`revoke(jti)`): for a relay embedded in another program."""

    def __init__(self) -> None:
        self._revoked: set[str] = set()
        self._new: set[str] = set()

    def revoke(self, jti: str) -> None:
        if jti not in self._revoked:
            self._revoked.add(jti)
            self._new.add(jti)

    def is_revoked(self, jti: str) -> bool:
        return jti in self._revoked

    def refresh(self) -> frozenset[str]:
        new, self._new = frozenset(self._new), set()
        return new


def parse_denylist(text: str) -> frozenset[str]:
    out: set[str] = set()
    for line in text.splitlines():
        fields = line.split(maxsplit=1)
        if fields and not fields[0].startswith("#"):
            out.add(fields[0])
    return frozenset(out)


class FileDenylist:
    """The jtis listed in a file, reread when the file changes."""

    def __init__(self, path: Path) -> None:
        self._file = WatchedFile(path)
        self._warned = False
        try:
            self._revoked = parse_denylist(self._file.read_if_changed() or "")
        except (OSError, UnicodeDecodeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not UTF-8 text"
            raise InvalidInput(f"cannot read denylist {path}: {why}") from None

    @property
    def path(self) -> Path:
        return self._file.path

    def __len__(self) -> int:
        return len(self._revoked)

    def is_revoked(self, jti: str) -> bool:
        return jti in self._revoked

    def refresh(self) -> frozenset[str]:
        try:
            text = self._file.read_if_changed()
        except (OSError, UnicodeDecodeError) as exc:
            # A denylist being replaced, or gone: keep what it said rather than un-revoke everything.
            if not self._warned:
                log.warning("denylist %s unreadable (%s): keeping its %d entries", self.path, exc, len(self))
            self._warned = True
            return frozenset()
        self._warned = False
        if text is None:
            return frozenset()
        revoked = parse_denylist(text)
        new = revoked - self._revoked
        self._revoked = revoked
        if new:
            log.info("denylist %s: %d new revocations, %d in all", self.path, len(new), len(revoked))
        return new
