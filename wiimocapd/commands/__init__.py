"""Subcommands of the wiimocapd console script; each has add_arguments(parser) and run(args)."""
