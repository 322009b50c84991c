"""Limits of the wire and the field checks every message runs on construction.

Each check raises `InvalidField` with a message that names the field and
what was wrong, so the relay can refuse a frame with a one-line reason.
"""

from __future__ import annotations

import math
import re
from typing import Final

from ..errors import InvalidField, InvalidToken
from ..fu import FU_NAMES

PROTOCOL_VERSION: Final = 1
SUPPORTED_VERSIONS: Final = frozenset({1})

#: The largest frame either end accepts (bytes).
MAX_MESSAGE_BYTES: Final = 64 * 1024
MAX_AUDIO_PAYLOAD: Final = 8 * 1024
#: A fitted face model (a `.face` file) is at most this many bytes, and travels once per call
#: in chunks of at most `FACE_CHUNK_BYTES`.
MAX_FACE_MODEL_BYTES: Final = 60_000
FACE_CHUNK_BYTES: Final = 16 * 1024
MAX_FACE_CHUNKS: Final = -(-MAX_FACE_MODEL_BYTES // FACE_CHUNK_BYTES)
MAX_SEQ: Final = 2**32 - 1
MAX_REVISION: Final = 2**16 - 1
#: Media times are whole milliseconds below 2^32 on the wire (about 49 days).
MAX_MEDIA_TIME: Final = (2**32 - 1) / 1000.0
MAX_ENVELOPE_POINTS: Final = 64
MAX_STAMPS: Final = 16
MAX_CAPABILITIES: Final = 32
#: A hello token is at most this long: a JWT with the usual claims is 200-400 characters.
MAX_TOKEN_CHARS: Final = 4096
#: A close reason is at most 123 bytes of UTF-8 (RFC 6455); reasons on the wire obey the same bound.
MAX_REASON_BYTES: Final = 123
AUDIO_CODECS: Final = frozenset({"opus", "pcm16"})
AUDIO_RATES: Final = frozenset({8000, 12000, 16000, 24000, 48000})
#: Intensities of an expression envelope travel as 0..255.
INTENSITY_LEVELS: Final = 255
#: An FU batch holds at most this many records, each within 40 bits.
MAX_FU_RECORDS: Final = 512
FU_RECORD_LIMIT: Final = 2**40
#: A head-pose message holds at most this many samples; angles are within +-MAX_HEAD_DEGREES and
#: travel in steps of 1/HEAD_STEPS_PER_DEGREE degree.
MAX_HEAD_SAMPLES: Final = 32
MAX_HEAD_DEGREES: Final = 90.0
HEAD_STEPS_PER_DEGREE: Final = 4


SERVER_RX_PING: Final = "server_rx_ping"
SERVER_RX_PONG: Final = "server_rx_pong"

_ROOM_RE = re.compile(r"[A-Za-z0-9._-]{1,64}")
#: An access token (a JWT: three base64url segments joined by dots) or an old room token.
_TOKEN_RE = re.compile(r"[A-Za-z0-9_.-]+")
_WORD_RE = re.compile(r"[A-Za-z0-9._:+-]{1,64}")
_FU_SET: Final = frozenset(FU_NAMES)


def _int(name: str, value: object, lo: int, hi: int) -> int:
    if type(value) is not int:
        raise InvalidField(f"{name} must be an integer, got {type(value).__name__}")
    if not lo <= value <= hi:
        raise InvalidField(f"{name} must be in {lo}..{hi}, got {value}")
    return value


def _float(name: str, value: object, lo: float, hi: float) -> float:
    if type(value) is not float and type(value) is not int:
        raise InvalidField(f"{name} must be a number, got {type(value).__name__}")
    out = float(value)
    if not math.isfinite(out) or not lo <= out <= hi:
        raise InvalidField(f"{name} must be a finite number in [{lo}, {hi}], got {out}")
    return out


def _str(name: str, value: object, pattern: re.Pattern[str] | None = None, max_len: int = 64) -> str:
    if type(value) is not str:
        raise InvalidField(f"{name} must be a string, got {type(value).__name__}")
    if pattern is not None:
        if not pattern.fullmatch(value):
            raise InvalidField(f"{name} {value[:40]!r} is empty, too long or has characters not allowed")
    elif not value or len(value) > max_len:
        raise InvalidField(f"{name} must be 1..{max_len} characters")
    return value


def _token(name: str, value: object) -> str:
    """A hello token: `InvalidToken` (so the relay refuses it as a bad token) when it cannot be one."""
    if type(value) is not str:
        raise InvalidToken(f"{name} must be a string, got {type(value).__name__}")
    if not value:
        raise InvalidToken(f"{name} is empty")
    if len(value) > MAX_TOKEN_CHARS:
        raise InvalidToken(f"{name} is longer than {MAX_TOKEN_CHARS} characters")
    if not _TOKEN_RE.fullmatch(value):
        raise InvalidToken(f"{name} has characters no token has (A-Z a-z 0-9 _ - .)")
    return value


def _reason(name: str, value: object) -> str:
    if type(value) is not str:
        raise InvalidField(f"{name} must be a string, got {type(value).__name__}")
    if len(value.encode("utf-8", "surrogatepass")) > MAX_REASON_BYTES:
        raise InvalidField(f"{name} is longer than {MAX_REASON_BYTES} bytes")
    return value


def _bool(name: str, value: object) -> bool:
    if type(value) is not bool:
        raise InvalidField(f"{name} must be true or false, got {type(value).__name__}")
    return value


def _media_time(name: str, value: object) -> float:
    return _float(name, value, 0.0, MAX_MEDIA_TIME)


def _stamps(name: str, value: object) -> dict[str, float]:
    if type(value) is not dict:
        raise InvalidField(f"{name} must be a map of name -> wall time")
    if len(value) > MAX_STAMPS:
        raise InvalidField(f"{name} has more than {MAX_STAMPS} entries")
    out: dict[str, float] = {}
    for key, stamp in value.items():
        out[_str(f"{name} key", key, _WORD_RE)] = _float(f"{name}[{key}]", stamp, -1e12, 1e12)
    return out


def _ms(seconds: float) -> int:
    return int(round(seconds * 1000.0))
