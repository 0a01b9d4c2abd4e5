"""The ``tcp-muscle`` command line (layer 6): :func:`main` parses the arguments and runs one
subcommand; each subcommand is a module of this package."""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
