"""``tcp-muscle build-fmu``: write the FMI 3.0 FMU (see docs/fmu.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import params_from


def _cmd_build_fmu(args: argparse.Namespace) -> int:
    from tcp_muscle.fmu_build.build import IDENTIFIERS, build_fmu, uses_native_binary

    p = params_from(args)
    out = Path(args.out or f"{IDENTIFIERS[args.causality]}.fmu")
    path = build_fmu(out, p, args.causality)
    binary = ("patched crash-safe binary" if uses_native_binary()
              else "stock pythonfmu3 binary (not crash-safe)")
    print(f"wrote {path} ({args.causality}, {binary})")
    return 0


def register(sub, common) -> None:
    """Add the ``build-fmu`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("build-fmu", help="build the FMI 3.0 Model-Exchange + Co-Simulation FMU",
                        description=__doc__)
    common(sp)
    sp.add_argument("--out", default=None,
                    help="output .fmu file (default TCPMuscle.fmu, or TCPMuscleIsometric.fmu "
                         "for --causality isometric)")
    sp.add_argument("--causality", choices=("isotonic", "isometric"), default="isotonic",
                    help="isotonic: input F_load [N]; isometric: input length_set [m], "
                         "output force [N]")
    sp.set_defaults(func=_cmd_build_fmu)
