"""One module per `lipsynch` subcommand: `add_arguments(parser)` and `run(args) -> int`.

`registry` names the commands and builds each one's parser; the entry point
(`lipsynch.client.cli`) uses it, and no command imports the entry point.
"""
