"""``tcp-muscle demo``: the main job, end to end (the work is in
:mod:`tcp_muscle.experiments.demo`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import output_dir, params_from


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.experiments.demo import run_demo

    output_dir("--out", args.out)
    source = f"parameters from {args.params}" if args.params else f"preset {args.preset}"
    s = run_demo(Path(args.out), params_from(args), quick=args.quick, source=source)
    print(f"demo finished in {s['total_seconds']} s; summary: {Path(args.out) / 'summary.md'}")
    return 0


def register(sub, common) -> None:
    """Add the ``demo`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("demo", help="the main job: FMU, step response, MPC and PID tracking")
    common(sp)
    sp.add_argument("--out", default="results", help="output folder (default: results)")
    sp.add_argument("--quick", action="store_true", help="shortened scenario (tests)")
    sp.set_defaults(func=_cmd)
