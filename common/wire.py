"""The wire messages of a call: typed dataclasses, msgpack maps, validated on receipt.

Every websocket frame is one binary msgpack map with the protocol version
under ``"v"`` and the message type under ``"t"``. `encode(msg)` and
`parse(data)` are symmetric; `parse` checks every field (types, ranges,
sizes, nesting, unknown keys) and raises a `ProtocolError` subclass whose
message names the problem, so the server can refuse a bad frame with a
one-line reason and the other party never sees it.

Compactness. The FU + expression stream must stay near 1 kbit/s, so those
two messages use one-letter keys, omit fields that hold their default, and
carry media times as integer milliseconds (FU durations and envelope steps
as millisecond deltas). Their times therefore round-trip to the nearest
millisecond: ``parse(encode(m)) == m`` exactly for times on the millisecond
grid, within 0.5 ms otherwise. Audio keeps its media time as a float64, as
the jitter buffer orders and paces packets by it.

Measurement probes. `Ping` and `Pong` carry a map of named wall-clock
stamps. The server adds its receive wall time to every probe it relays,
under `SERVER_RX_PING` or `SERVER_RX_PONG`; no other message type carries
stamps (media messages are stamped in media time only).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Final, TypeAlias

import msgpack  # type: ignore[import-untyped]

from .errors import InvalidField, InvalidInput, MalformedMessage, UnsupportedVersion
from .events import ExpressionEvent, FuEvent
from .expressions import EXPRESSIONS, check_expression_name
from .fu import FU_NAMES
from .muscles import PARAMETERS

PROTOCOL_VERSION: Final = 1
SUPPORTED_VERSIONS: Final = frozenset({1})

#: The largest frame either end accepts (bytes).
MAX_MESSAGE_BYTES: Final = 64 * 1024
MAX_AUDIO_PAYLOAD: Final = 8 * 1024
MAX_SEQ: Final = 2**32 - 1
MAX_REVISION: Final = 2**16 - 1
#: Media times are whole milliseconds below 2^32 on the wire (about 49 days).
MAX_MEDIA_TIME: Final = (2**32 - 1) / 1000.0
MAX_ENVELOPE_POINTS: Final = 64
MAX_STAMPS: Final = 16
MAX_CAPABILITIES: Final = 32
#: A close reason is at most 123 bytes of UTF-8 (RFC 6455); reasons on the wire obey the same bound.
MAX_REASON_BYTES: Final = 123
AUDIO_CODECS: Final = frozenset({"opus", "pcm16"})
AUDIO_RATES: Final = frozenset({8000, 12000, 16000, 24000, 48000})
#: Intensities of an expression envelope travel as 0..255.
INTENSITY_LEVELS: Final = 255

#: A compact frame is a msgpack array led by ``version * 16 + code``; its codes:
COMPACT_AUDIO: Final = 1
COMPACT_FUS: Final = 2
COMPACT_EXPR: Final = 3
MAX_FU_RECORDS: Final = 512
FU_RECORD_LIMIT: Final = 2**40

SERVER_RX_PING: Final = "server_rx_ping"
SERVER_RX_PONG: Final = "server_rx_pong"

_ROOM_RE = re.compile(r"[A-Za-z0-9._-]{1,64}")
_TOKEN_RE = re.compile(r"[A-Za-z0-9_-]{1,128}")
_WORD_RE = re.compile(r"[A-Za-z0-9._:+-]{1,64}")
_FU_SET: Final = frozenset(FU_NAMES)
#: Expression and muscle names by their index in compact expr frames (append only).
EXPR_NAMES: Final = tuple(EXPRESSIONS) + tuple(PARAMETERS)
_EXPR_INDEX: Final = {name: i for i, name in enumerate(EXPR_NAMES)}


# --------------------------------------------------------------------------- field checks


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


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class Hello:
    """Client -> server, first message: which room, the room's token, who is calling."""

    room: str
    token: str
    party: str
    version: int = PROTOCOL_VERSION
    capabilities: tuple[str, ...] = ()
    face: str = "default"

    TYPE: ClassVar[str] = "hello"

    def __post_init__(self) -> None:
        _str("hello room", self.room, _ROOM_RE)
        _str("hello token", self.token, _TOKEN_RE)
        _str("hello party", self.party, max_len=64)
        _int("hello version", self.version, 0, 2**16)
        if type(self.capabilities) is not tuple or len(self.capabilities) > MAX_CAPABILITIES:
            raise InvalidField(f"hello capabilities must be a list of at most {MAX_CAPABILITIES} names")
        for cap in self.capabilities:
            _str("hello capability", cap, _WORD_RE)
        _str("hello face", self.face, max_len=64)


@dataclass(frozen=True)
class Welcome:
    """Server -> client: you are in the room; whether the other party is already there."""

    party_id: str
    room: str
    peer_present: bool

    TYPE: ClassVar[str] = "welcome"

    def __post_init__(self) -> None:
        _str("welcome party_id", self.party_id, _WORD_RE)
        _str("welcome room", self.room, _ROOM_RE)
        _bool("welcome peer_present", self.peer_present)


@dataclass(frozen=True)
class PeerJoined:
    """Server -> client: the other party is in the room (sent on join, or after `Welcome`)."""

    party: str
    party_id: str
    capabilities: tuple[str, ...] = ()
    face: str = "default"

    TYPE: ClassVar[str] = "peer_joined"

    def __post_init__(self) -> None:
        _str("peer_joined party", self.party, max_len=64)
        _str("peer_joined party_id", self.party_id, _WORD_RE)
        if type(self.capabilities) is not tuple or len(self.capabilities) > MAX_CAPABILITIES:
            raise InvalidField(f"peer_joined capabilities must be at most {MAX_CAPABILITIES} names")
        for cap in self.capabilities:
            _str("peer_joined capability", cap, _WORD_RE)
        _str("peer_joined face", self.face, max_len=64)


@dataclass(frozen=True)
class PeerLeft:
    """Server -> client: the other party left (bye, disconnect, timeout, error)."""

    reason: str

    TYPE: ClassVar[str] = "peer_left"

    def __post_init__(self) -> None:
        _reason("peer_left reason", self.reason)


@dataclass(frozen=True)
class Audio:
    """One encoded audio packet, stamped with the media time of its first sample."""

    seq: int
    media_time: float
    payload: bytes
    codec: str = "opus"
    rate: int = 16000
    samples: int = 320

    TYPE: ClassVar[str] = "audio"

    def __post_init__(self) -> None:
        # The common case in one expression (the relay checks every packet); anything else
        # goes through the checks below, which name the problem.
        if (
            type(self.seq) is int and 0 <= self.seq <= MAX_SEQ
            and type(self.media_time) is float and 0.0 <= self.media_time <= MAX_MEDIA_TIME
            and type(self.payload) is bytes and len(self.payload) <= MAX_AUDIO_PAYLOAD
            and self.codec == "opus" and type(self.rate) is int and self.rate == 16000
            and type(self.samples) is int and 1 <= self.samples <= 16000 // 8
        ):  # fmt: skip
            return
        _int("audio seq", self.seq, 0, MAX_SEQ)
        _media_time("audio media_time", self.media_time)
        if type(self.payload) is not bytes:
            raise InvalidField(f"audio payload must be bytes, got {type(self.payload).__name__}")
        if len(self.payload) > MAX_AUDIO_PAYLOAD:
            raise InvalidField(f"audio payload is {len(self.payload)} bytes, more than {MAX_AUDIO_PAYLOAD}")
        if self.codec not in AUDIO_CODECS:
            raise InvalidField(f"audio codec {self.codec!r} is not one of {', '.join(sorted(AUDIO_CODECS))}")
        if self.rate not in AUDIO_RATES or type(self.rate) is not int:
            raise InvalidField(f"audio rate {self.rate!r} is not one of {sorted(AUDIO_RATES)}")
        _int("audio samples", self.samples, 1, self.rate // 8)


@dataclass(frozen=True)
class Fu:
    """One FU occurrence or a revision of it (same `seq`, higher `revision`): see `FuEvent`."""

    seq: int
    revision: int
    fu: str
    start: float
    end: float | None = None
    emitted_at: float | None = None

    TYPE: ClassVar[str] = "fu"

    def __post_init__(self) -> None:
        start, end, emitted = self.start, self.end, self.emitted_at
        if (
            type(self.seq) is int and 0 <= self.seq <= MAX_SEQ
            and type(self.revision) is int and 0 <= self.revision <= MAX_REVISION
            and type(self.fu) is str and self.fu in _FU_SET
            and type(start) is float and 0.0 <= start <= MAX_MEDIA_TIME
            and (end is None or (type(end) is float and start < end <= MAX_MEDIA_TIME))
            and (emitted is None or (type(emitted) is float and 0.0 <= emitted <= MAX_MEDIA_TIME))
        ):  # fmt: skip
            return  # the common case; the checks below name the problem otherwise
        _int("fu seq", self.seq, 0, MAX_SEQ)
        _int("fu revision", self.revision, 0, MAX_REVISION)
        if type(self.fu) is not str or self.fu not in _FU_SET:
            raise InvalidField(f"fu {str(self.fu)[:16]!r} is not an FU name")
        _media_time("fu start", self.start)
        if self.end is not None:
            _media_time("fu end", self.end)
            if self.end <= self.start:
                raise InvalidField(f"fu end {self.end} is not after its start {self.start}")
        if self.emitted_at is not None:
            _media_time("fu emitted_at", self.emitted_at)

    @classmethod
    def from_event(cls, event: FuEvent) -> Fu:
        return cls(event.seq, event.revision, event.fu, event.start, event.end, event.emitted_at)

    def to_event(self) -> FuEvent:
        try:
            return FuEvent(self.fu, self.start, self.end, self.seq, self.revision, self.emitted_at)
        except InvalidInput as exc:
            raise InvalidField(f"fu does not make an FU event: {exc}") from None


@dataclass(frozen=True)
class FuBatch:
    """FU events in the compact form of `fu_stream`: the FU message a lipsynch client sends.

    `records` are small integers, delta-coded against the earlier batches of
    the same connection (`FuStreamEncoder` / `FuStreamDecoder`); the relay
    checks their shape and bounds and relays them as they came.
    """

    records: tuple[int, ...]

    TYPE: ClassVar[str] = "fus"

    def __post_init__(self) -> None:
        records = self.records
        if type(records) is not tuple or not 0 < len(records) <= MAX_FU_RECORDS:
            raise InvalidField(f"fus needs 1 to {MAX_FU_RECORDS} records")
        for value in records:
            if type(value) is not int or not -FU_RECORD_LIMIT <= value <= FU_RECORD_LIMIT:
                raise InvalidField("fus records must be integers within 40 bits")


@dataclass(frozen=True)
class Expr:
    """An expression (or one muscle) with its intensity envelope: see `ExpressionEvent`."""

    seq: int
    name: str
    points: tuple[tuple[float, float], ...]

    TYPE: ClassVar[str] = "expr"

    def __post_init__(self) -> None:
        _int("expr seq", self.seq, 0, MAX_SEQ)
        if type(self.name) is not str:
            raise InvalidField("expr name must be a string")
        try:
            check_expression_name(self.name)
        except InvalidInput:
            raise InvalidField(f"expr name {self.name[:32]!r} is not an expression or a muscle") from None
        if type(self.points) is not tuple or not 1 <= len(self.points) <= MAX_ENVELOPE_POINTS:
            raise InvalidField(f"expr needs 1..{MAX_ENVELOPE_POINTS} envelope points")
        last = -1.0
        for point in self.points:
            if type(point) is not tuple or len(point) != 2:
                raise InvalidField("expr envelope points must be (time, intensity) pairs")
            t = _media_time("expr point time", point[0])
            _float("expr point intensity", point[1], 0.0, 1.0)
            if t <= last:
                raise InvalidField("expr envelope times must increase strictly")
            last = t

    @classmethod
    def from_event(cls, event: ExpressionEvent) -> Expr:
        return cls(event.seq, event.name, tuple((float(t), float(v)) for t, v in event.points))

    def to_event(self) -> ExpressionEvent:
        try:
            return ExpressionEvent(self.name, self.points, self.seq)
        except InvalidInput as exc:
            raise InvalidField(f"expr does not make an expression event: {exc}") from None


@dataclass(frozen=True)
class Ping:
    """A latency probe for the other party; it answers with a `Pong` echoing `id` and the stamps."""

    id: int
    stamps: dict[str, float] = field(default_factory=dict)

    TYPE: ClassVar[str] = "ping"

    def __post_init__(self) -> None:
        _int("ping id", self.id, 0, MAX_SEQ)
        _stamps("ping stamps", self.stamps)


@dataclass(frozen=True)
class Pong:
    """The answer to a `Ping`: its `id`, its stamps and the answerer's own."""

    id: int
    stamps: dict[str, float] = field(default_factory=dict)

    TYPE: ClassVar[str] = "pong"

    def __post_init__(self) -> None:
        _int("pong id", self.id, 0, MAX_SEQ)
        _stamps("pong stamps", self.stamps)


@dataclass(frozen=True)
class Bye:
    """Either direction: the sender ends the call on purpose."""

    reason: str = ""

    TYPE: ClassVar[str] = "bye"

    def __post_init__(self) -> None:
        _reason("bye reason", self.reason)


@dataclass(frozen=True)
class Error:
    """Server -> client just before it closes: the close code and a one-line reason."""

    code: int
    reason: str

    TYPE: ClassVar[str] = "error"

    def __post_init__(self) -> None:
        _int("error code", self.code, 1000, 4999)
        _reason("error reason", self.reason)


Message: TypeAlias = (
    Hello | Welcome | PeerJoined | PeerLeft | Audio | Fu | FuBatch | Expr | Ping | Pong | Bye | Error
)

#: Every message type name, as it appears under "t".
MESSAGE_TYPES: Final = (
    Hello.TYPE, Welcome.TYPE, PeerJoined.TYPE, PeerLeft.TYPE, Audio.TYPE, Fu.TYPE,
    FuBatch.TYPE, Expr.TYPE, Ping.TYPE, Pong.TYPE, Bye.TYPE, Error.TYPE,
)  # fmt: skip


# --------------------------------------------------------------------------- encoding


def _body(msg: Message) -> dict[str, Any]:
    if isinstance(msg, Fu):
        start = _ms(msg.start)
        body: dict[str, Any] = {"i": msg.seq, "f": msg.fu, "s": start}
        if msg.revision:
            body["r"] = msg.revision
        if msg.end is not None:
            body["d"] = max(1, _ms(msg.end) - start)
        if msg.emitted_at is not None:
            body["e"] = _ms(msg.emitted_at) - start
        return body
    if isinstance(msg, Expr):
        start = _ms(msg.points[0][0])
        steps: list[list[int]] = []
        prev = start
        for t, v in msg.points:
            now = _ms(t)
            if steps and now <= prev:
                raise InvalidField("expr envelope points closer than 1 ms cannot be sent")
            steps.append([now - prev, int(round(v * INTENSITY_LEVELS))])
            prev = now
        return {"i": msg.seq, "n": msg.name, "s": start, "p": steps}
    if isinstance(msg, Audio):
        body = {"i": msg.seq, "m": float(msg.media_time), "p": msg.payload}
        if msg.codec != "opus":
            body["c"] = msg.codec
        if msg.rate != 16000:
            body["r"] = msg.rate
        if msg.samples != 320:
            body["n"] = msg.samples
        return body
    if isinstance(msg, Hello):
        body = {"room": msg.room, "token": msg.token, "party": msg.party}
        if msg.capabilities:
            body["caps"] = list(msg.capabilities)
        if msg.face != "default":
            body["face"] = msg.face
        return body
    if isinstance(msg, Welcome):
        return {"id": msg.party_id, "room": msg.room, "peer": msg.peer_present}
    if isinstance(msg, PeerJoined):
        body = {"party": msg.party, "id": msg.party_id}
        if msg.capabilities:
            body["caps"] = list(msg.capabilities)
        if msg.face != "default":
            body["face"] = msg.face
        return body
    if isinstance(msg, Ping | Pong):
        return {"id": msg.id, "st": dict(msg.stamps)}
    if isinstance(msg, PeerLeft | Bye):
        return {"reason": msg.reason}
    if isinstance(msg, FuBatch):  # always compact; the map form exists for completeness
        return {"r": list(msg.records)}
    return {"code": msg.code, "reason": msg.reason}


def _compact(msg: Message) -> list[Any] | None:
    """The array form of the two messages a call sends most, or None for the map form.

    Audio whose media time is its sequence number in frames (``seq * samples
    / rate``, as a lipsynch sender numbers its packets) is ``[vt, seq,
    payload]``; an FU batch is ``[vt, *records]``; an expression is ``[vt,
    seq, name index, start ms, step ms, level, ...]`` (the map form's
    values, without its keys). Three bytes of envelope instead of fifteen:
    at fifty audio packets and a dozen FU batches a second, that is the
    difference between meeting the bit budgets and not.
    """
    if isinstance(msg, Audio):
        if (msg.codec == "opus" and msg.rate == 16000 and msg.samples == 320
                and msg.media_time == msg.seq * msg.samples / msg.rate):
            return [PROTOCOL_VERSION * 16 + COMPACT_AUDIO, msg.seq, msg.payload]
        return None
    if isinstance(msg, FuBatch):
        return [PROTOCOL_VERSION * 16 + COMPACT_FUS, *msg.records]
    if isinstance(msg, Expr):
        # The map form's fields in order: seq, name (as an index), start ms, then (step ms, level) pairs.
        body = _body(msg)
        flat: list[int] = [step for pair in body["p"] for step in pair]
        return [PROTOCOL_VERSION * 16 + COMPACT_EXPR, msg.seq, _EXPR_INDEX[msg.name], body["s"], *flat]
    return None


def encode(msg: Message) -> bytes:
    """The frame for `msg`: a msgpack map with "v", "t" and the message's fields (or `_compact`)."""
    compact = _compact(msg)
    if compact is not None:
        packed: bytes = msgpack.packb(compact, use_bin_type=True)
        if len(packed) > MAX_MESSAGE_BYTES:
            raise InvalidField(f"{msg.TYPE} message is {len(packed)} bytes, more than {MAX_MESSAGE_BYTES}")
        return packed
    version = msg.version if isinstance(msg, Hello) else PROTOCOL_VERSION
    frame: dict[str, Any] = {"v": version, "t": msg.TYPE}
    frame.update(_body(msg))
    data: bytes = msgpack.packb(frame, use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise InvalidField(f"{msg.TYPE} message is {len(data)} bytes, more than {MAX_MESSAGE_BYTES}")
    return data


def message_size(msg: Message) -> int:
    """Bytes of `msg` on the wire (the websocket frame header not included: 2 to 8 bytes more)."""
    return len(encode(msg))


# --------------------------------------------------------------------------- parsing


def _ext_refused(code: int, data: bytes) -> object:
    raise MalformedMessage(f"msgpack extension type {code} is not allowed")


def _unpack(data: bytes) -> dict[str, Any] | list[Any]:
    if type(data) is not bytes:
        raise MalformedMessage(f"a message is a binary frame, got {type(data).__name__}")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MalformedMessage(f"message is {len(data)} bytes, more than {MAX_MESSAGE_BYTES}")
    try:
        frame = msgpack.unpackb(
            data, raw=False, strict_map_key=True, use_list=True, ext_hook=_ext_refused,
            max_str_len=MAX_MESSAGE_BYTES, max_bin_len=MAX_MESSAGE_BYTES,
            max_array_len=1024, max_map_len=64,
        )  # fmt: skip
    except MalformedMessage:
        raise
    except (ValueError, TypeError, UnicodeDecodeError, msgpack.UnpackException) as exc:
        raise MalformedMessage(f"not a msgpack message ({type(exc).__name__})") from None
    if type(frame) is not dict and type(frame) is not list:
        raise MalformedMessage(f"a message is a msgpack map (or a compact array), got {type(frame).__name__}")
    return frame


def _fields(
    frame: Mapping[str, Any], kind: str, required: tuple[str, ...], optional: tuple[str, ...]
) -> None:
    for key in required:
        if key not in frame:
            raise InvalidField(f"{kind} message lacks field {key!r}")
    if len(frame) > len(required) + 2:
        extra = [str(k) for k in frame if k not in required and k not in optional and k != "v" and k != "t"]
        if extra:
            raise InvalidField(f"{kind} message has unknown field(s) {', '.join(sorted(extra))[:60]}")


def _caps(kind: str, value: object) -> tuple[str, ...]:
    if type(value) is not list or len(value) > MAX_CAPABILITIES:
        raise InvalidField(f"{kind} caps must be a list of at most {MAX_CAPABILITIES} names")
    return tuple(_str(f"{kind} capability", c, _WORD_RE) for c in value)


def _parse_hello(f: dict[str, Any]) -> Hello:
    _fields(f, "hello", ("room", "token", "party"), ("caps", "face"))
    caps = _caps("hello", f["caps"]) if "caps" in f else ()
    return Hello(f["room"], f["token"], f["party"], f["v"], caps, f.get("face", "default"))


def _parse_welcome(f: dict[str, Any]) -> Welcome:
    _fields(f, "welcome", ("id", "room", "peer"), ())
    return Welcome(f["id"], f["room"], f["peer"])


def _parse_peer_joined(f: dict[str, Any]) -> PeerJoined:
    _fields(f, "peer_joined", ("party", "id"), ("caps", "face"))
    caps = _caps("peer_joined", f["caps"]) if "caps" in f else ()
    return PeerJoined(f["party"], f["id"], caps, f.get("face", "default"))


def _parse_peer_left(f: dict[str, Any]) -> PeerLeft:
    _fields(f, "peer_left", ("reason",), ())
    return PeerLeft(f["reason"])


def _parse_audio(f: dict[str, Any]) -> Audio:
    _fields(f, "audio", ("i", "m", "p"), ("c", "r", "n"))
    media_time = f["m"]
    if type(media_time) is int:
        media_time = float(media_time)
    return Audio(f["i"], media_time, f["p"], f.get("c", "opus"), f.get("r", 16000), f.get("n", 320))


def _parse_fu(f: dict[str, Any]) -> Fu:
    _fields(f, "fu", ("i", "f", "s"), ("r", "d", "e"))
    start_ms = _int("fu start", f["s"], 0, MAX_SEQ)
    end = None
    if "d" in f:
        end = (start_ms + _int("fu duration", f["d"], 1, MAX_SEQ - start_ms)) / 1000.0
    emitted = None
    if "e" in f:
        emitted = (start_ms + _int("fu emitted_at", f["e"], -start_ms, MAX_SEQ - start_ms)) / 1000.0
    return Fu(f["i"], f.get("r", 0), f["f"], start_ms / 1000.0, end, emitted)


def _parse_fus(f: dict[str, Any]) -> FuBatch:
    _fields(f, "fus", ("r",), ())
    if type(f["r"]) is not list:
        raise InvalidField("fus records must be a list")
    return FuBatch(tuple(f["r"]))


def _parse_expr(f: dict[str, Any]) -> Expr:
    _fields(f, "expr", ("i", "n", "s", "p"), ())
    now = _int("expr start", f["s"], 0, MAX_SEQ)
    steps = f["p"]
    if type(steps) is not list or not 1 <= len(steps) <= MAX_ENVELOPE_POINTS:
        raise InvalidField(f"expr needs 1..{MAX_ENVELOPE_POINTS} envelope points")
    points: list[tuple[float, float]] = []
    for k, step in enumerate(steps):
        if type(step) is not list or len(step) != 2:
            raise InvalidField("expr envelope points must be [step ms, level] pairs")
        now += _int("expr point step", step[0], 0 if k == 0 else 1, MAX_SEQ - now)
        level = _int("expr point level", step[1], 0, INTENSITY_LEVELS)
        points.append((now / 1000.0, level / INTENSITY_LEVELS))
    if points and steps[0][0] != 0:
        raise InvalidField("expr first envelope step must be 0")
    return Expr(f["i"], f["n"], tuple(points))


def _parse_ping(f: dict[str, Any]) -> Ping:
    _fields(f, "ping", ("id", "st"), ())
    return Ping(f["id"], _stamps("ping stamps", f["st"]))


def _parse_pong(f: dict[str, Any]) -> Pong:
    _fields(f, "pong", ("id", "st"), ())
    return Pong(f["id"], _stamps("pong stamps", f["st"]))


def _parse_bye(f: dict[str, Any]) -> Bye:
    _fields(f, "bye", ("reason",), ())
    return Bye(f["reason"])


def _parse_error(f: dict[str, Any]) -> Error:
    _fields(f, "error", ("code", "reason"), ())
    return Error(f["code"], f["reason"])


_PARSERS: Final[Mapping[str, Callable[[dict[str, Any]], Message]]] = {
    Hello.TYPE: _parse_hello,
    Welcome.TYPE: _parse_welcome,
    PeerJoined.TYPE: _parse_peer_joined,
    PeerLeft.TYPE: _parse_peer_left,
    Audio.TYPE: _parse_audio,
    Fu.TYPE: _parse_fu,
    FuBatch.TYPE: _parse_fus,
    Expr.TYPE: _parse_expr,
    Ping.TYPE: _parse_ping,
    Pong.TYPE: _parse_pong,
    Bye.TYPE: _parse_bye,
    Error.TYPE: _parse_error,
}


def parse(data: bytes) -> Message:
    """The message in one frame, every field checked; raises a `ProtocolError` subclass."""
    frame = _unpack(data)
    if type(frame) is list:
        return _parse_compact(frame)
    assert type(frame) is dict
    version = frame.get("v")
    if type(version) is not int:
        raise MalformedMessage("message lacks an integer protocol version 'v'")
    kind = frame.get("t")
    if type(kind) is not str:
        raise MalformedMessage("message lacks a string type 't'")
    if version not in SUPPORTED_VERSIONS:
        raise UnsupportedVersion(
            f"protocol version {version} is not supported (this build speaks {sorted(SUPPORTED_VERSIONS)})"
        )
    parser = _PARSERS.get(kind)
    if parser is None:
        raise InvalidField(f"unknown message type {kind[:32]!r}")
    try:
        return parser(frame)
    except InvalidField:
        raise
    except (TypeError, KeyError, IndexError, OverflowError, ValueError) as exc:
        raise InvalidField(f"{kind} message has a field of the wrong shape ({type(exc).__name__})") from None


def _parse_compact(frame: list[Any]) -> Message:
    if not frame or type(frame[0]) is not int or frame[0] < 0:
        raise MalformedMessage("a compact message starts with its version and type code")
    version, code = divmod(frame[0], 16)
    if version == 0:
        raise MalformedMessage("an array that is not a compact lipsynch message (no version)")
    if version not in SUPPORTED_VERSIONS:
        raise UnsupportedVersion(
            f"protocol version {version} is not supported (this build speaks {sorted(SUPPORTED_VERSIONS)})"
        )
    if code == COMPACT_AUDIO:
        if len(frame) != 3:
            raise InvalidField(f"compact audio has {len(frame) - 1} fields, expected 2 (seq, payload)")
        seq = _int("audio seq", frame[1], 0, MAX_SEQ)
        return Audio(seq, seq * 320 / 16000, frame[2])
    if code == COMPACT_FUS:
        return FuBatch(tuple(frame[1:]))
    if code == COMPACT_EXPR:
        if len(frame) < 6 or len(frame) % 2:
            raise InvalidField("compact expr needs seq, name, start and (step, level) pairs")
        index = _int("expr name index", frame[2], 0, len(EXPR_NAMES) - 1)
        steps = [[frame[i], frame[i + 1]] for i in range(4, len(frame), 2)]
        return _parse_expr({"i": frame[1], "n": EXPR_NAMES[index], "s": frame[3], "p": steps})
    raise InvalidField(f"unknown compact message code {code}")
