"""``tcp-muscle bench``: every performance figure with its in-run baseline (the work is in
:mod:`tcp_muscle.benchmarks.suite`). Progress goes to stderr, also with ``--json``."""

from __future__ import annotations

import argparse
import json


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.benchmarks.suite import format_table, machine, run_all

    rows = run_all(quick=args.quick, progress=True, only=args.only)
    if args.json:
        print(json.dumps(dict(machine=machine(), rows=rows), indent=2, default=float))
    else:
        print(format_table(rows))
    return 0


def register(sub, common) -> None:
    """Add the ``bench`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("bench", help="print every performance figure with its in-run baseline")
    sp.add_argument("--json", action="store_true", help="machine-readable output")
    from tcp_muscle.benchmarks.suite import BENCHMARKS

    sp.add_argument("--quick", action="store_true",
                    help="one repetition, the first 100 s of the MPC scenario, no solver "
                         "variants")
    sp.add_argument("--only", action="append", choices=BENCHMARKS, metavar="NAME",
                    help=f"run only this benchmark (repeatable; one of {', '.join(BENCHMARKS)})")
    sp.set_defaults(func=_cmd)
