"""Every error lipsynch raises on purpose derives from one base class.

    LipsynchError
    ├── InvalidInput (also ValueError)   bad input from a user or a file
    │   ├── UnknownFu                    an FU name not in the inventory
    │   ├── InvalidDuration              zero, negative or non-finite duration
    │   ├── InvalidFrameRate             fps <= 0 or not finite
    │   ├── InvalidSpec                  a malformed textual spec (--fus, --at, ...)
    │   └── AudioFormatError             unreadable, empty or unsupported audio
    ├── ProtocolError                    a wire message that breaks the contract
    │   ├── MalformedMessage             not msgpack, not a map, bad nesting
    │   ├── UnsupportedVersion           unknown protocol version
    │   └── InvalidField                 a field of the wrong type, range or size
    │       └── InvalidToken             a hello token that cannot be an access token
    ├── DeviceError                      no audio device, no display, no GL context
    ├── CallError                        a call could not start or went away
    │   ├── ConnectFailed                the server is down or unreachable
    │   ├── Refused                      the server refused us (token, room full)
    │   ├── PeerLeft                     the other party ended the call
    │   ├── ListenFailed                 the relay cannot listen on its address
    │   └── ClusterUnavailable           the Redis a relay shares rooms through does not answer
    ├── RenderError                      the renderer failed
    ├── AnalysisError                    the analysis (its own process) failed or died
    └── ModelError                       a recogniser weights file that is missing, corrupt or wrong

The command line catches `LipsynchError` and prints one line, never a
traceback. Subsystems add subclasses here, not elsewhere, so the tree stays
in one place.
"""

from __future__ import annotations


class LipsynchError(Exception):
    """Base of every error lipsynch raises on purpose."""


class InvalidInput(LipsynchError, ValueError):
    """Bad input from a user or a file."""


class UnknownFu(InvalidInput):
    """An FU name that is not in the inventory."""


class InvalidDuration(InvalidInput):
    """A duration that is zero, negative or not finite."""


class InvalidFrameRate(InvalidInput):
    """A frame rate that is not a positive finite number."""


class InvalidSpec(InvalidInput):
    """A textual specification (command-line list, script) that does not parse."""


class AudioFormatError(InvalidInput):
    """Audio that cannot be read, is empty, or is in an unsupported format."""


class ProtocolError(LipsynchError):
    """A wire message that breaks the contract."""


class MalformedMessage(ProtocolError):
    """Bytes that are not a msgpack map of the expected shape."""


class UnsupportedVersion(ProtocolError):
    """A protocol version this build does not speak."""


class InvalidField(ProtocolError):
    """A field of the wrong type, range or size."""


class InvalidToken(InvalidField):
    """A hello token too long or with characters no token has: refused as a bad token, not a bad message."""


class DeviceError(LipsynchError):
    """A device that is missing or failed: audio, display, GL context."""


class CallError(LipsynchError):
    """A call could not start, or went away."""


class ConnectFailed(CallError):
    """The server is down or unreachable."""


class Refused(CallError):
    """The server refused the connection (bad token, room full, bad hello).

    `close_code` is the websocket close code the relay gave, where it gave one: a full room (4003)
    is worth waiting for, a bad token is not.
    """

    def __init__(self, message: str, close_code: int | None = None) -> None:
        super().__init__(message)
        self.close_code = close_code


class PeerLeft(CallError):
    """The other party ended the call."""


class ListenFailed(CallError):
    """The relay server cannot listen on the address it was given."""


class RenderError(LipsynchError):
    """The renderer failed."""


class AnalysisError(LipsynchError):
    """The speech analysis failed, or its process went away."""


class ClusterUnavailable(CallError):
    """The Redis that relay nodes share their rooms through does not answer."""


class ModelError(LipsynchError):
    """A recogniser weights file that is missing, unreadable, corrupt or of another architecture."""
