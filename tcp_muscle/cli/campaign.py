"""``tcp-muscle campaign``: a closed-loop test campaign from a TOML spec, on Dask.

Runs every run of the spec not yet in ``--out`` (so the same command resumes an interrupted
campaign) on a local cluster of ``--workers`` processes, or on the Dask cluster whose
scheduler is at ``--scheduler``. Writes ``results/`` (Parquet), ``results.csv``, ``traces/``
of the worst runs and ``report.md``. ``--run ID`` runs one run alone, in this process.

Exit codes: 0 every run has a result; 1 some runs failed (twice; their errors are in the
table); 2 a bad spec or bad arguments (nothing ran).
"""

from __future__ import annotations

import argparse
import json
import sys


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.experiments.campaign import load_spec, run_campaign, run_one
    from tcp_muscle.experiments.campaign.engine import check_out

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers!r}: give at least 1 worker process")
    from .common import input_file, output_dir

    if args.batch_rows is not None and args.batch_rows < 1:
        raise ValueError(f"--batch-rows {args.batch_rows!r}: give at least 1 row")
    spec = load_spec(input_file("SPEC.toml", args.spec))
    out = output_dir("--out", args.out or f"{spec.name}_results")
    if args.run:
        for rid in args.run:
            dest = out if len(args.run) == 1 else out / rid
            row = run_one(spec, rid, dest)
            print(json.dumps({"out": str(dest.resolve())} | row, indent=2, default=str,
                             allow_nan=False))
        return 0
    check_out(spec, out.resolve())        # another spec's folder: refused before any output
    dup = f" ({spec.duplicates} repeated settings merged)" if spec.duplicates else ""
    print(f"tcp-muscle campaign: {spec.name}: {len(spec.runs)} runs{dup} -> {out}",
          file=sys.stderr)
    try:
        res = run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler,
                           progress=not args.no_progress, retry_failed=args.retry_failed,
                           batch_rows=args.batch_rows)
    except KeyboardInterrupt:
        print(f"tcp-muscle campaign: interrupted; the finished runs are stored in {out}: run "
              "the same command again to resume", file=sys.stderr)
        return 130
    alone = f" ({res.alone} run again alone after their worker died)" if res.alone else ""
    print(f"tcp-muscle campaign: {res.ran} run, {res.skipped} already stored, "
          f"{res.failed} failed{alone}; table {out / 'results.csv'}, report "
          f"{out / 'report.md'}", file=sys.stderr)
    return 1 if res.failed else 0


def register(sub, common) -> None:
    """Add the ``campaign`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("campaign", help="a closed-loop test campaign from a TOML spec "
                        "(plants x controllers x scenarios), on Dask; resumable")
    sp.add_argument("spec", metavar="SPEC.toml", help="the campaign spec (docs/campaigns.md)")
    sp.add_argument("--out", metavar="DIR",
                    help="output folder (default: <campaign name>_results); rerunning into "
                    "the same folder skips the runs already stored")
    sp.add_argument("--workers", type=int, metavar="N",
                    help="worker processes of the local cluster (default: the number of "
                    "cores)")
    sp.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on the Dask cluster whose scheduler is at ADDRESS "
                    "(e.g. tcp://10.0.0.5:8786) instead of a local cluster")
    sp.add_argument("--run", action="append", metavar="ID",
                    help="run only this run id, alone in this process, writing track.csv, "
                    "track.png and summary.json to --out (repeatable)")
    sp.add_argument("--retry-failed", action="store_true",
                    help="run again the runs stored as failed")
    sp.add_argument("--batch-rows", type=int, metavar="N",
                    help="store the results as a Parquet part every N runs (default 500) or "
                    "every 10 s, whichever comes first")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.set_defaults(func=_cmd)
