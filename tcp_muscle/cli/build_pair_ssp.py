"""``tcp-muscle build-pair-ssp``: an antagonistic pair (two muscle FMUs on a pulley joint FMU,
one PID controller FMU per muscle, their connections and parameter values) as an SSP 1.0
archive for co-simulation masters such as ecos (see docs/controller-fmu.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import output_file, params_from


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.experiments.pair_ssp import build_pair_ssp

    if not args.out.endswith(".ssp"):
        raise ValueError(f"--out {args.out!r} must end in .ssp")
    output_file("--out", args.out)
    p = params_from(args)
    try:
        path = build_pair_ssp(Path(args.out), p, fmi_version=args.fmi_version, dt=args.dt,
                              r=args.radius, J=args.inertia, b=args.damping,
                              k=args.tendon_stiffness, F_pre=args.pretension)
    except RuntimeError as e:   # no compiler, compile or validation failure: one line
        print(f"tcp-muscle build-pair-ssp: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1
    print(f"wrote {path} (two muscle FMUs, two PID controller FMUs, the pulley joint FMU, "
          f"FMI {args.fmi_version}.0, SSP 1.0)")
    return 0


def register(sub, common) -> None:
    """Add the ``build-pair-ssp`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("build-pair-ssp", help="an antagonistic pair (two muscles on a pulley "
                        "joint, a controller each) as an SSP 1.0 archive", description=__doc__)
    common(sp)
    sp.add_argument("--fmi-version", type=int, choices=(3, 2), default=3,
                    help="FMI version of the five FMUs (default 3)")
    sp.add_argument("--dt", type=float, default=0.2,
                    help="the controllers' sample time and the master's step [s] (default 0.2)")
    sp.add_argument("--radius", type=float, default=0.01, help="pulley radius r [m] "
                    "(default 0.01)")
    sp.add_argument("--inertia", type=float, default=2e-4, help="joint inertia J [kg m^2] "
                    "(default 2e-4)")
    sp.add_argument("--damping", type=float, default=2e-3, help="joint damping b [N m s/rad] "
                    "(default 2e-3)")
    sp.add_argument("--tendon-stiffness", type=float, default=40.0,
                    help="each tendon's stiffness k [N/m], below the muscle's stiffness "
                    "(default 40)")
    sp.add_argument("--pretension", type=float, default=0.981,
                    help="each tendon's force at rest F_pre [N], the controllers' told load "
                    "(default 0.981)")
    sp.add_argument("--out", default="PAIR.ssp", metavar="PAIR.ssp",
                    help="output .ssp archive (default PAIR.ssp)")
    sp.set_defaults(func=_cmd)
