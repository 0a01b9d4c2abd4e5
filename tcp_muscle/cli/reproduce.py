"""``tcp-muscle reproduce``: the paper's figures and claims table (thin argument parsing; the
work is in :mod:`tcp_muscle.paper.reproduce`)."""

from __future__ import annotations

import argparse


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from tcp_muscle.paper import reproduce

    from .common import output_dir

    output_dir("--out", args.out)

    rows = reproduce.run(args.out, quick=args.quick, progress=not args.no_progress)
    counts = {v: sum(r.verdict == v for r in rows) for v in reproduce.VERDICTS}
    print(f"wrote {args.out}/reproduction.md ({len(rows)} claims: "
          + ", ".join(f"{n} {v}" for v, n in counts.items()) + ")")
    return 0


def register(sub, common) -> None:
    """Add the ``reproduce`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("reproduce", help="regenerate the paper's Figs. 12-24 and a claims "
                        "table (reproduction.md)")
    sp.add_argument("--out", default="reproduction", help="output directory [reproduction]")
    sp.add_argument("--quick", action="store_true", help="reduced grids (< 30 s)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bars")
    sp.set_defaults(func=_cmd_reproduce)
