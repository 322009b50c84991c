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

from lipsynch.common.errors import InvalidInput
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


def load_reference(path: str | Path) -> list[FuSpan]:
    """The reference FU spans of one clip, in media seconds, in order."""
    p = Path(path)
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
