"""The `lipsynch` command line: one subcommand per module, imported on demand.

Each subcommand lives in its own module with `add_arguments(parser)` and
`run(args) -> int`. Only the chosen one is imported, so `lipsynch server`
works on an install without the GL, audio and recognition stacks. Every
`LipsynchError` becomes one line on stderr and a non-zero exit, never a
traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from lipsynch.client.commands.registry import COMMANDS, PROG, available_commands, command_parser
from lipsynch.common.errors import LipsynchError

__all__ = ["COMMANDS", "PROG", "available_commands", "command_parser", "fail", "main"]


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
