"""``tcp-muscle bench``: every performance figure with its in-run baseline (the work is in
:mod:`tcp_muscle.benchmarks.suite`)."""

from __future__ import annotations

import argparse
import json


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.benchmarks.suite import format_table, machine, run_all

    rows = run_all(quick=args.quick, progress=not args.json)
    if args.json:
        print(json.dumps(dict(machine=machine(), rows=rows), indent=2, default=float))
    else:
        print(format_table(rows))
    return 0


def register(sub, common) -> None:
    """Add the ``bench`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("bench", help="print every performance figure with its in-run baseline")
    sp.add_argument("--json", action="store_true", help="machine-readable output")
    sp.add_argument("--quick", action="store_true",
                    help="fewer repetitions and the first 100 s of the MPC scenario")
    sp.set_defaults(func=_cmd)
