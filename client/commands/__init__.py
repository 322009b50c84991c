"""One module per `lipsynch` subcommand: `add_arguments(parser)` and `run(args) -> int`."""
