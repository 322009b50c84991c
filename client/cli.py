"""The `lipsynch` command line: one subcommand per module, imported on demand.

Each subcommand lives in its own module with `add_arguments(parser)` and
`run(args) -> int`. Only the chosen one is imported, so `lipsynch server`
works on an install without the GL, audio and recognition stacks. Every
`LipsynchError` becomes one line on stderr and a non-zero exit, never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence
from typing import Any

from lipsynch.common.errors import LipsynchError

#: name -> (module, one-line summary). Commands whose module is absent are not offered.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("lipsynch.client.commands.demo", "the headless loopback call on the bundled recording"),
    "call": ("lipsynch.client.commands.call", "join a call as one participant"),
    "analyst": ("lipsynch.client.commands.analyst", "make FUs for browser parties (the analysis service)"),
    "loopback": ("lipsynch.client.commands.loopback", "a two-party call through a local server, recorded"),
    "server": ("lipsynch.server.cli", "run the call relay (websockets)"),
    "token": ("lipsynch.server.auth.cli", "mint the token for a room"),
    "analyze": ("lipsynch.client.commands.analyze", "stream a recording through the phoneme analysis"),
    "eval": ("lipsynch.client.commands.eval", "score the analysis against reference alignments"),
    "label": ("lipsynch.client.commands.label", "label speech with phone times (forced alignment)"),
    "train": ("lipsynch.client.commands.train", "train the recogniser (development: the train extra)"),
    "devices": ("lipsynch.client.commands.devices", "list audio devices"),
    "simulate": ("lipsynch.client.commands.simulate", "sender, lossy link and receiver in one process"),
    "face": ("lipsynch.client.commands.face", "render the face: one pose, a contact sheet, a benchmark"),
    "model": ("lipsynch.client.commands.model", "fit the head to a photo and write it as a .face file"),
    "keyframes": ("lipsynch.client.commands.keyframes", "the paper's key frames and in-betweens for FUs"),
    "golden": ("lipsynch.client.commands.golden", "golden vectors of the receiver for the web participant"),
}

PROG = "lipsynch"


def available_commands() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (module, summary) in COMMANDS.items():
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        if found:
            out[name] = (module, summary)
    return out


def _top_help(commands: dict[str, tuple[str, str]]) -> str:
    width = max((len(n) for n in commands), default=8)
    lines = [
        f"usage: {PROG} COMMAND [options]",
        "",
        "A model-based videoconference: speech units and muscle parameters on the wire,",
        "a lip-synchronised 3-D muscle face at the receiver.",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in commands.items()]
    lines += ["", f"Run '{PROG} COMMAND --help' for a command's options."]
    return "\n".join(lines)


def fail(message: str, code: int = 1) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return code


def command_parser(name: str) -> tuple[Any, argparse.ArgumentParser]:
    """The module of command `name` and its argument parser (ImportError if an extra is missing)."""
    module_name, summary = available_commands()[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(
        prog=f"{PROG} {name}",
        description=(module.__doc__ or summary).strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    return module, parser


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    commands = available_commands()
    if not args or args[0] in ("-h", "--help", "help"):
        print(_top_help(commands))
        return 0 if args else 2
    if args[0] == "--version":
        from importlib.metadata import version

        print(f"{PROG} {version('lipsynch')}")
        return 0
    name = args[0]
    if name not in commands:
        return fail(f"unknown command {name!r}; choose from: {', '.join(commands)}", 2)
    try:
        module, parser = command_parser(name)
    except ImportError as exc:
        return fail(
            f"'{name}' needs a package that is not installed ({exc.name or exc}); "
            "install lipsynch with the client extra: pip install 'lipsynch[client]'"
        )
    ns = parser.parse_args(args[1:])
    try:
        return int(module.run(ns) or 0)
    except LipsynchError as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
