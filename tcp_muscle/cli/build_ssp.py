"""``tcp-muscle build-ssp``: the closed loop (muscle FMU + controller FMU, their connections and
parameter values) as an SSP 1.0 archive for co-simulation masters such as ecos and libcosim
(see docs/controller-fmu.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import input_file, output_file, params_from


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.experiments.ssp import build_ssp

    if not args.out.endswith(".ssp"):
        raise ValueError(f"--out {args.out!r} must end in .ssp")
    if args.reference and args.controller != "mpc":
        raise ValueError("--reference: a preview table is for the MPC (the PID needs no "
                         "preview); allowed with --controller mpc")
    output_file("--out", args.out)
    preview = None
    if args.reference:
        from tcp_muscle.experiments.scenarios import read_reference_csv

        preview = read_reference_csv(input_file("--reference", args.reference))
    p = params_from(args)
    try:
        path = build_ssp(Path(args.out), p, fmi_version=args.fmi_version, drive=args.drive,
                         controller=args.controller, reference=preview)
    except RuntimeError as e:   # no compiler, compile or validation failure: one line
        print(f"tcp-muscle build-ssp: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1
    print(f"wrote {path} (muscle FMU + {args.controller.upper()} controller FMU, {args.drive} "
          f"drive, FMI {args.fmi_version}.0, SSP 1.0)")
    return 0


def register(sub, common) -> None:
    """Add the ``build-ssp`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("build-ssp", help="the closed loop (muscle FMU + controller FMU) as an "
                        "SSP 1.0 archive", description=__doc__)
    common(sp)
    sp.add_argument("--controller", choices=("pid", "mpc"), default="pid",
                    help="pid (default) or mpc (the MPC with its EKF)")
    sp.add_argument("--reference", metavar="FILE.csv",
                    help="MPC: the preview table compiled into the controller FMU (columns "
                    "time [s], contraction [1])")
    sp.add_argument("--drive", choices=("power", "voltage"), default="power",
                    help="the muscle's heating input and the controller's command")
    sp.add_argument("--fmi-version", type=int, choices=(3, 2), default=3,
                    help="FMI version of both FMUs (default 3; libcosim runs 2)")
    sp.add_argument("--out", default="LOOP.ssp", metavar="LOOP.ssp",
                    help="output .ssp archive (default LOOP.ssp)")
    sp.set_defaults(func=_cmd)
