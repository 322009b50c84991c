"""A file the relay rereads when it changes (the key file, the jti denylist).

A change is a new (inode, size, modification time): an edit in place or an
atomic replace. Polled, not watched by the kernel, so it works the same on
every file system; the relay polls every `ServerConfig.reload_interval`.
"""

from __future__ import annotations

import os
from pathlib import Path


class WatchedFile:
    """`read_if_changed()` returns the file's text when it changed since the last read, else None."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._stamp: tuple[int, int, int] | None = None

    def read_if_changed(self) -> str | None:
        """The new text, or None when unchanged; raises OSError (or UnicodeDecodeError) when unreadable."""
        st = os.stat(self.path)
        stamp = (st.st_ino, st.st_size, st.st_mtime_ns)
        if stamp == self._stamp:
            return None
        text = self.path.read_text(encoding="utf-8")
        self._stamp = stamp
        return text
