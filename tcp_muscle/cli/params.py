"""``tcp-muscle params``: a preset's parameters as JSON (edit, then pass with ``--params``)."""

from __future__ import annotations

import argparse

from .common import params_from


def _cmd_params(args: argparse.Namespace) -> int:
    p = params_from(args)
    text = p.to_json(args.out)
    if not args.out:
        print(text)
    return 0


def register(sub, common) -> None:
    """Add the ``params`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("params", help="print or write a preset's parameters as JSON")
    common(sp)
    sp.add_argument("--out", help="output JSON file")
    sp.set_defaults(func=_cmd_params)
