"""Performance targets as data: a figure read from a benchmark's JSON, a comparison and a limit.

Shared by `scripts/bench.py` (every benchmark, one table) and `scripts/bench_call.py`. A target
whose figure cannot be read is an "error" row with the reason; one marked "report" has no limit
to meet and only shows its figure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

#: comparison -> test of (figure, limit)
COMPARISONS: dict[str, Callable[[float, float], bool]] = {
    "<=": lambda x, limit: x <= limit,
    "<": lambda x, limit: x < limit,
    ">=": lambda x, limit: x >= limit,
    ">": lambda x, limit: x > limit,
    "==": lambda x, limit: x == limit,
    "|x| <=": lambda x, limit: abs(x) <= limit,
}

#: what a figure function may return: a number, or a number and the text to show for it
Figure = float | int | tuple[float | int, str] | None


class NoFigure(Exception):
    """A figure function's way to say why there is no figure (the message is the row's reason)."""


@dataclass(frozen=True)
class Target:
    """`name` (e.g. "mouth-to-ear p95"), `figure` reads it from the benchmark's JSON, and it must
    stand `op` to `limit` (in `unit`); `op` "report" shows the figure with no limit to meet."""

    name: str
    figure: Callable[[Any], Figure]
    op: str
    limit: float | None = None
    unit: str = ""
    note: str = ""  # shown after the target, e.g. where the limit comes from or why there is none

    def __post_init__(self) -> None:
        if self.op != "report" and (self.op not in COMPARISONS or self.limit is None):
            raise ValueError(f"{self.name}: comparison {self.op!r} with limit {self.limit!r}")

    @property
    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        if self.op == "report":
            return f"{self.name} (report only{'; ' + self.note if self.note else ''})"
        elif self.op == "|x| <=":  # the name says what is taken whole, e.g. "|MP4 picture lag|"
            wanted = f"{self.name} <= {number(self.limit)}{unit}"
        else:
            wanted = f"{self.name} {self.op} {number(self.limit)}{unit}"
        return f"{wanted} {self.note}".strip()


def number(value: float | None) -> str:
    """A figure as a person reads it: 18,116 / 157.1 / 5.30 / 0.611."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int) or (math.isfinite(value) and value == int(value) and abs(value) >= 1):
        return f"{int(value):,}"
    if not math.isfinite(value):
        return str(value)
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    if abs(value) >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def evaluate(benchmark: str, target: Target, data: Any) -> dict[str, Any]:
    """One row of the table: the target, today's figure and "pass", "short", "report" or "error"."""
    row: dict[str, Any] = {
        "benchmark": benchmark,
        "target": target.text,
        "name": target.name,
        "comparison": target.op,
        "limit": target.limit,
        "unit": target.unit,
        "figure": None,
        "shown": "-",
    }
    try:
        got = target.figure(data)
    except NoFigure as exc:
        return row | {"status": "error", "reason": str(exc)}
    except (KeyError, IndexError, TypeError, ValueError, StopIteration, ZeroDivisionError) as exc:
        return row | {"status": "error", "reason": f"no figure in the JSON ({type(exc).__name__}: {exc})"}
    value, shown = got if isinstance(got, tuple) else (got, None)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return row | {"status": "error", "reason": "no figure in the JSON (null)"}
    if isinstance(value, float):  # 0.1 * 1000 is 100.00000000000001: not over a limit of 100
        value = float(f"{value:.12g}")
    shown = shown or f"{number(value)}{' ' + target.unit if target.unit else ''}"
    row |= {"figure": value if math.isfinite(value) else None, "shown": shown}  # JSON has no infinity
    if target.op == "report":
        return row | {"status": "report"}
    assert target.limit is not None
    return row | {"status": "pass" if COMPARISONS[target.op](value, target.limit) else "short"}


def failed(benchmark: str, target: Target, reason: str) -> dict[str, Any]:
    """The row of a target whose benchmark did not run or did not finish."""
    return {"benchmark": benchmark, "target": target.text, "name": target.name, "comparison": target.op,
            "limit": target.limit, "unit": target.unit, "figure": None, "shown": "-", "status": "error",
            "reason": reason}  # fmt: skip


def totals(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    counts = {"pass": 0, "short": 0, "error": 0, "report": 0}
    for row in rows:
        counts[row["status"]] += 1
    return counts


def table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as one table and a total line."""
    head = ("benchmark", "target", "today", "")
    cells = [(r["benchmark"], r["target"], r["shown"], _status(r)) for r in rows]
    widths = [max([len(head[i]), *(len(c[i]) for c in cells)]) for i in range(3)]
    lines = [f"{head[0]:<{widths[0]}}  {head[1]:<{widths[1]}}  {head[2]:>{widths[2]}}  result"]
    lines.append("-" * (sum(widths) + 14))
    lines += [f"{b:<{widths[0]}}  {t:<{widths[1]}}  {f:>{widths[2]}}  {s}" for b, t, f, s in cells]
    n = totals(rows)
    total = f"{n['pass']} pass, {n['short']} short, {n['error']} error"
    if n["report"]:
        total += f", {n['report']} report only"
    lines += ["-" * (sum(widths) + 14), f"total: {total} ({len(rows)} targets)"]
    return "\n".join(lines)


def _status(row: dict[str, Any]) -> str:
    if row["status"] == "error":
        reason = " ".join(str(row.get("reason", "")).split())
        return f"error: {reason[:100]}" if reason else "error"
    return str(row["status"])
