"""The ``swarmrt`` command line: one program, one subcommand per job (see :mod:`swarmrt.cli.main`)."""

from swarmrt.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
