"""``tcp-muscle build-fmu``: write the FMI 3.0 or 2.0 FMU (see docs/fmu.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import output_file, params_from


def _cmd_build_fmu(args: argparse.Namespace) -> int:
    from tcp_muscle.fmu_build.build import IDENTIFIERS, build_fmu

    p = params_from(args)
    if args.out:
        output_file("--out", args.out)
    if args.backend == "native":
        return _build_native(args, p)
    if args.host_cc:
        raise ValueError("--host-cc needs --backend native (the Python-backed FMU's binary is "
                         "always compiled by this machine's cc: it links its libpython)")
    if args.platforms is not None:
        raise ValueError(f"--platforms {args.platforms} needs --backend native (the "
                         "Python-backed FMU's binary links this machine's libpython)")
    out = Path(args.out or f"{IDENTIFIERS[args.causality]}.fmu")
    try:
        path = build_fmu(out, p, args.causality, fmi_version=args.fmi_version,
                         drive=args.drive)
    except RuntimeError as e:   # no compiler or shared libpython, validation failure
        print(f"tcp-muscle build-fmu: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1
    drive = "" if args.drive == "power" else f", {args.drive} drive"
    print(f"wrote {path} ({args.causality}{drive}, Python core, FMI {args.fmi_version}.0)")
    return 0


def _build_native(args: argparse.Namespace, p) -> int:
    from tcp_muscle.fmu_build.core_build import build_native_fmu

    kind = "Isometric" if args.causality == "isometric" else ""
    out = Path(args.out or f"TCPMuscle{kind}Native{args.fmi_version}.fmu")
    try:
        path = build_native_fmu(out, p, args.fmi_version, args.causality,
                                platforms=args.platforms, drive=args.drive,
                                host_cc=args.host_cc,
                                progress=lambda m: print(f"tcp-muscle build-fmu: {m}",
                                                         file=sys.stderr, flush=True))
    except RuntimeError as e:   # no compiler, compile or validation failure: one line
        print(f"tcp-muscle build-fmu: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1
    from tcp_muscle.fmu_build.platforms import parse_platforms

    names = ", ".join(parse_platforms(args.platforms))
    drive = "" if args.drive == "power" else f", {args.drive} drive"
    print(f"wrote {path} ({args.causality}{drive}, native backend, FMI {args.fmi_version}.0, no "
          f"Python needed; binaries: {names}; C sources)")
    return 0


def register(sub, common) -> None:
    """Add the ``build-fmu`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("build-fmu", help="build the FMI 3.0 or 2.0 FMU (Model Exchange + "
                        "Co-Simulation; --fmi-version)",
                        description=__doc__)
    common(sp)
    sp.add_argument("--out", default=None,
                    help="output .fmu file (default TCPMuscle.fmu, or TCPMuscleIsometric.fmu "
                         "for --causality isometric; --backend native: TCPMuscleNative3.fmu, "
                         "TCPMuscleIsometricNative3.fmu, ...2.fmu for FMI 2.0)")
    sp.add_argument("--causality", choices=("isotonic", "isometric"), default="isotonic",
                    help="isotonic: input F_load [N]; isometric: input length_set [m], "
                         "outputs force [N] and stiffness [N/m] (either backend)")
    sp.add_argument("--backend", choices=("python", "native"), default="python",
                    help="python: the library itself at run time, embedded CPython (needs "
                         "CPython and numpy on the host); native: compiled C, libc and libm "
                         "only, mechanical parameters compiled in (see docs/fmu-backends.md)")
    sp.add_argument("--platforms", default=None, metavar="all|LIST",
                    help="native backend: the binaries to build, 'all' or a comma-separated "
                         "list of x86_64-linux, aarch64-linux, x86_64-windows, x86_64-darwin, "
                         "aarch64-darwin (default: this machine's only; others are "
                         "cross-compiled by zig cc: pip install 'tcp-muscle[platforms]')")
    sp.add_argument("--host-cc", action="store_true",
                    help="native backend: compile this machine's binary with its own C "
                         "compiler (cc) instead of zig cc for glibc 2.17; the FMU then needs "
                         "this machine's glibc or newer")
    sp.add_argument("--drive", choices=("power", "voltage", "current"), default="power",
                    help="the heating input: power P_heat [W] (default), voltage V [V] or "
                         "current I [A]; voltage and current add the outputs R [Ohm], P_heat "
                         "[W] and I or V (the resistance R(T, contraction), docs/model.md)")
    sp.add_argument("--fmi-version", type=int, choices=(3, 2), default=3,
                    help="FMI version (default 3)")
    sp.set_defaults(func=_cmd_build_fmu)
