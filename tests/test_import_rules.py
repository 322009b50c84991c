"""The layout's import rules (docs/design.md, "Layout and its rules"), checked over the source tree.

- `common` imports nothing of the project but itself;
- the relay (`server`) imports no client code;
- run-time folders import nothing from the development folders (the measurement wing, training);
- no two folders import each other, directly or round a longer loop.

Every import counts, at module level or inside a function. The checker is run on the real tree and on
small trees that break each rule, so a rule that stopped being checked would fail here too.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = ("common", "server", "client")
#: Development work: measuring and training. A call never imports them.
DEVELOPMENT = ("lipsynch.client.measurement", "lipsynch.client.training")
#: The command line may use everything; nothing else imports it.
ENTRY = ("lipsynch.client.cli", "lipsynch.client.commands")


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["lipsynch", *parts])


def folder_of(root: Path, module: str) -> str:
    """The folder a module's file is in, as a dotted name: `lipsynch.client.call` for
    `lipsynch.client.call.link`, `lipsynch.server` for `lipsynch.server.relay`."""
    parts = module.split(".")
    while len(parts) > 1 and not (root.joinpath(*parts[1:])).is_dir():
        parts.pop()
    return ".".join(parts)


def imports_of(root: Path, path: Path) -> Iterator[tuple[int, str]]:
    """Every project module a file imports (absolute or relative), with its line."""
    name = module_name(root, path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("lipsynch."):
                    yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if target.startswith("lipsynch."):
                for alias in node.names:  # `from lipsynch.client import face` names a module too
                    yield node.lineno, target if target.count(".") >= 2 else f"{target}.{alias.name}"


def within(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected groups of more than one folder (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return groups


def violations(root: Path) -> list[str]:
    """What in the tree under `root` (holding common/, server/, client/) breaks the rules."""
    found: list[str] = []
    edges: dict[str, set[str]] = {}
    for top in TOP:
        for path in sorted((root / top).rglob("*.py")):
            source = module_name(root, path)
            where = f"{path.relative_to(root)}"
            for line, target in imports_of(root, path):
                at = f"{where}:{line} imports {target}"
                if within(source, ("lipsynch.common",)) and not within(target, ("lipsynch.common",)):
                    found.append(f"common imports the project: {at}")
                if within(source, ("lipsynch.server",)) and within(target, ("lipsynch.client",)):
                    found.append(f"the relay imports client code: {at}")
                if within(target, DEVELOPMENT) and not within(source, DEVELOPMENT + ENTRY):
                    found.append(f"run time imports development code: {at}")
                if within(target, ENTRY) and not within(source, ENTRY):
                    found.append(f"the command line is imported: {at}")
                a, b = folder_of(root, source), folder_of(root, target)
                if a != b:
                    edges.setdefault(a, set()).add(b)
    for group in cycles(edges):
        found.append("folders import each other: " + " -> ".join(group))
    return found


def test_the_tree_keeps_the_import_rules() -> None:
    assert violations(ROOT) == []


def write(root: Path, files: dict[str, str]) -> Path:
    for name, text in {"common/__init__.py": "", "server/__init__.py": "", "client/__init__.py": ""}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


@pytest.mark.parametrize(
    ("files", "rule"),
    [
        ({"common/fu.py": "from lipsynch.client.face import mesh\n"}, "common imports the project"),
        ({"server/relay.py": "def f():\n    from lipsynch.client.call import link\n"}, "the relay imports"),
        (
            {"client/call/a.py": "import lipsynch.client.measurement.simulate\n"},
            "run time imports development",
        ),
        ({"client/face/a.py": "from lipsynch.client.cli import main\n"}, "the command line is imported"),
        (
            {
                "client/call/a.py": "from lipsynch.client.receiver.b import x\n",
                "client/receiver/b.py": "from ..media.c import y\n",
                "client/media/c.py": "from lipsynch.client.call import a\n",
            },
            "folders import each other: lipsynch.client.call -> lipsynch.client.media -> "
            "lipsynch.client.receiver",
        ),
    ],
)
def test_each_rule_catches_a_tree_that_breaks_it(tmp_path: Path, files: dict[str, str], rule: str) -> None:
    found = violations(write(tmp_path, files))
    assert len(found) == 1 and found[0].startswith(rule), found


def test_a_tree_that_keeps_the_rules_passes(tmp_path: Path) -> None:
    files = {
        "common/fu.py": "from lipsynch.common import errors\n",
        "client/call/a.py": "from lipsynch.client.receiver import b\nfrom lipsynch.common.fu import X\n",
        "client/receiver/b.py": "from ..media.c import z\n",
        "client/media/c.py": "",
        "client/measurement/m.py": "from lipsynch.client.call.a import y\nfrom lipsynch.server import r\n",
        "client/commands/c.py": "from lipsynch.client.measurement import m\n",
        "client/cli.py": "from .commands import c\n",
    }
    assert violations(write(tmp_path, files)) == []
