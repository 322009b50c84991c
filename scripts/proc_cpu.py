"""CPU time of process trees from /proc, grouped by what each process is, for the web benchmarks.

Chromium runs a browser process, a GPU process (WebGL on the CPU here), one
renderer per site instance (the page's JavaScript, its AudioWorklets, WebCodecs
and the compositor), a utility process for audio, and more; `kind` names each
from its command line, so a benchmark can say where two tabs' time goes.
"""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK")


def _stat(pid: int) -> tuple[int, float] | None:
    """(parent pid, user + system CPU seconds) of `pid`, or None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / TICK


def kind(pid: int) -> str:
    """What a process is: Chromium's --type (renderer, gpu-process, utility: its sub-type), or its program."""
    try:
        # Chromium rewrites its children's command lines as one string: split on spaces too
        args = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").replace("\0", " ").split()
    except OSError:
        return "gone"
    types = [a.split("=", 1)[1] for a in args if a.startswith("--type=")]
    if types:
        sub = [a.split("=", 1)[1].rsplit(".", 1)[-1] for a in args if a.startswith("--utility-sub-type=")]
        return f"chromium {types[0]}" + (f" ({sub[0]})" if sub else "")
    if args and "chrom" in Path(args[0]).name:
        return "chromium browser"
    lipsynch = [a for a in args[1:4] if a in ("server", "analyst", "call")]
    if lipsynch:
        return f"lipsynch {lipsynch[0]}"
    return " ".join([Path(args[0]).name, *args[1:3]]) if args else "?"


def tree(roots: list[int]) -> list[int]:
    """The pids of `roots` and all their descendants."""
    parents: dict[int, list[int]] = defaultdict(list)
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None:
                parents[st[0]].append(int(entry.name))
    found, todo = [], list(roots)
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo.extend(parents.get(pid, []))
    return found


def cpu_by_pid(pids: list[int]) -> dict[int, float]:
    out = {}
    for pid in pids:
        st = _stat(pid)
        if st is not None:
            out[pid] = st[1]
    return out


class CpuMeter:
    """CPU seconds each process in the trees of `roots` used between `start()` and `stop()`."""

    def __init__(self, roots: list[int]) -> None:
        self.roots = roots

    def start(self) -> None:
        self.pids, self.kinds = [], {}
        for root in self.roots:
            name = kind(root)
            for pid in tree([root]):
                self.pids.append(pid)
                # a Python process's children (the analyst's analysis workers) count as its own
                own = name if not name.startswith("chromium") else None
                self.kinds[pid] = kind(pid) if own is None or pid == root else f"{own} (children)"
        self.before = cpu_by_pid(self.pids)

    def stop(self) -> dict[int, tuple[str, float]]:
        after = cpu_by_pid(self.pids)
        return {pid: (self.kinds[pid], after[pid] - self.before[pid]) for pid in after if pid in self.before}


def by_kind(used: dict[int, tuple[str, float]], seconds: float) -> list[tuple[str, int, float]]:
    """(kind, processes, share of one core in %) per kind, largest first."""
    totals: dict[str, list[float]] = defaultdict(list)
    for name, cpu in used.values():
        totals[name].append(cpu)
    rows = [(name, len(v), 100 * sum(v) / seconds) for name, v in totals.items()]
    return sorted(rows, key=lambda r: -r[2])


def chromium_pids(profile_hint: str = "lipsynch-chromium-") -> list[int]:
    """The Chromium browser processes whose profile folder name starts with `profile_hint`."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if any(a.startswith("--user-data-dir=") and profile_hint in a for a in args) and not any(
            a.startswith("--type=") for a in args
        ):
            found.append(int(entry.name))
    return found
