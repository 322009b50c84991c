"""Reference FU spans from a forced alignment in the `*.phone.json` format.

The format (see tests/data/librivox/README.md) nests phones inside words:
``{"b", "d", "t", "w": [{"b", "d", "t", "w": [{"b", "d", "t"}, ...]}, ...]}``
with times in seconds. Phones are CMU/ARPAbet and map onto FUs through
`fu_from_arpabet`; silence (`SIL`) and fillers become `rest`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from lipsynch.common.errors import InvalidInput, UnknownFu
from lipsynch.common.fu import fu_from_arpabet
from lipsynch.common.timeline import FuSpan


def spans_from_phones(phones: list[tuple[str, float, float]]) -> list[FuSpan]:
    """FU spans from (ARPAbet phone, start, end) triples; empty phones are dropped."""
    spans: list[FuSpan] = []
    for phone, start, end in phones:
        if end - start <= 1e-9:
            continue
        spans.append(FuSpan(fu_from_arpabet(phone), start, end))
    return spans


def _phones(doc: Any, source: str) -> list[tuple[str, float, float]]:
    out: list[tuple[str, float, float]] = []
    try:
        for word in doc["w"]:
            for phone in word["w"]:
                start = float(phone["b"])
                end = start + float(phone["d"])
                if not (math.isfinite(start) and math.isfinite(end)):
                    raise ValueError("non-finite time")
                out.append((str(phone["t"]), start, end))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInput(f"{source}: not a phone alignment (*.phone.json): {exc}") from None
    return out


#: festival/festvox (xlabel) phone names that are not CMU phones
_LAB_SILENCES = frozenset({"pau", "sil", "ssil", "h#", "#", "brth"})
_LAB_TO_CMU = {"ax": "AH"}


def lab_phones(text: str, source: str) -> list[tuple[str, float, float]]:
    """(phone, start, end) from a festival label file: a header up to `#`, then `END COLOUR PHONE` lines.

    The format of CMU ARCTIC's `lab/*.lab` (festvox's automatic labels): each
    line gives the time a phone ends; it starts where the one before ended.
    """
    lines = text.splitlines()
    if "#" in (line.strip() for line in lines):
        lines = lines[[line.strip() for line in lines].index("#") + 1 :]
    out: list[tuple[str, float, float]] = []
    t = 0.0
    for number, line in enumerate(lines, 1):
        fields = line.split()
        if not fields:
            continue
        try:
            if len(fields) < 3:
                raise ValueError("expected END COLOUR PHONE")
            end = float(fields[0])
            if not math.isfinite(end) or end < t - 1e-9:
                raise ValueError("times must increase")
        except ValueError as exc:
            raise InvalidInput(f"{source}: line {number} is not a label ({exc})") from None
        name = fields[2].lower()
        phone = "SIL" if name in _LAB_SILENCES else _LAB_TO_CMU.get(name, name.upper())
        out.append((phone, t, end))
        t = end
    if not out:
        raise InvalidInput(f"{source}: no labels in it")
    return out


def phones_of_doc(doc: Any, source: str) -> list[tuple[str, float, float]]:
    """(ARPAbet phone, start, end) of a parsed *.phone.json document, in order."""
    return _phones(doc, source)


def spans_from_doc(doc: Any, source: str) -> list[FuSpan]:
    """The FU spans of a parsed *.phone.json document."""
    try:
        return spans_from_phones(_phones(doc, source))
    except UnknownFu as exc:
        raise InvalidInput(f"{source}: {exc}") from None


def load_reference(path: str | Path) -> list[FuSpan]:
    """The reference FU spans of one clip (a *.phone.json or a festival *.lab), in media seconds."""
    p = Path(path)
    if p.suffix == ".lab":
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise InvalidInput(f"cannot read reference {p}: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise InvalidInput(f"{p}: not a text label file ({exc})") from None
        try:
            return spans_from_phones(lab_phones(text, str(p)))
        except UnknownFu as exc:
            raise InvalidInput(f"{p}: {exc}") from None
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidInput(f"cannot read reference {p}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInput(f"{p}: not JSON ({exc})") from None
    return spans_from_phones(_phones(doc, str(p)))


def reference_text(path: str | Path) -> str:
    """The transcript stored in a *.phone.json (its top-level `t`), or ''."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    text = doc.get("t", "") if isinstance(doc, dict) else ""
    return str(text)
