"""The ``swarmrt`` command line: one program, one subcommand per job (see :mod:`swarmrt.cli.commands`)."""

from swarmrt.cli.commands import build_parser, main

__all__ = ["build_parser", "main"]
