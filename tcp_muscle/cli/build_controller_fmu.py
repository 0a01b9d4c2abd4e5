"""``tcp-muscle build-controller-fmu``: write the controller as an FMI 3.0 or 2.0
Co-Simulation FMU in plain C (see docs/controller-fmu.md)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .common import output_file, params_from


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.controllers.controller_fmu import build_pid_fmu
    from tcp_muscle.controllers.settings import check_sample_time, default_power_limit
    from tcp_muscle.experiments.loop import make_controller

    if args.controller == "mpc":
        raise ValueError("--controller mpc: the MPC controller FMU is not yet available in this "
                         "build; allowed: pid")
    if args.measure != "length":
        raise ValueError(f"--measure {args.measure}: the PID controller FMU measures the length "
                         "only in this build (its temperature guard acts on the estimator's "
                         "temperature, and the estimator is not yet in C); allowed: length")
    if not (math.isfinite(args.sensor_delay) and args.sensor_delay == 0.0):
        raise ValueError(f"--sensor-delay {args.sensor_delay!r}: the PID with a length "
                         "measurement does not model a measurement delay (only the MPC's "
                         "estimator does); allowed: 0")
    output_file("--out", args.out)
    check_sample_time(args.dt)
    for flag, v in (("--t-max", args.t_max), ("--p-max", args.p_max), ("--load", args.load),
                    ("--voltage-max", args.voltage_max)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{flag} {v!r}: must be a positive number")
    if args.voltage_max is not None and args.drive != "voltage":
        raise ValueError(f"--voltage-max {args.voltage_max!r} needs --drive voltage")
    p = params_from(args)
    T_amb = 298.15
    if not (T_amb < args.t_max <= 453.15):
        raise ValueError(f"--t-max {args.t_max!r}: allowed: ({T_amb}, 453.15] K")
    P_max = args.p_max if args.p_max is not None else default_power_limit(p, args.t_max, T_amb)
    ctrl = make_controller("pid", p, args.dt, args.t_max, P_max, T_amb, args.load,
                           drive=args.drive, V_max=args.voltage_max)
    out = Path(args.out)
    try:
        path = build_pid_fmu(out, ctrl, args.fmi_version, platforms=args.platforms)
    except RuntimeError as e:   # no compiler, compile or validation failure: one line
        print(f"tcp-muscle build-controller-fmu: error: {str(e).splitlines()[0]}",
              file=sys.stderr)
        return 1
    from tcp_muscle.fmu_build.platforms import parse_platforms

    names = ", ".join(parse_platforms(args.platforms))
    print(f"wrote {path} (PID, {args.drive} drive, length measured, dt {args.dt:g} s, FMI "
          f"{args.fmi_version}.0 Co-Simulation; binaries: {names}; C sources)")
    return 0


def register(sub, common) -> None:
    """Add the ``build-controller-fmu`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("build-controller-fmu", help="build the controller as an FMI 3.0/2.0 "
                        "Co-Simulation FMU in plain C", description=__doc__)
    common(sp)
    sp.add_argument("--controller", choices=("pid", "mpc"), default="pid",
                    help="pid (default); mpc is not yet available in this build")
    sp.add_argument("--measure", choices=("length", "temperature", "resistance"),
                    default="length", help="what the controller measures besides nothing: "
                    "the length (default; the only one in this build)")
    sp.add_argument("--drive", choices=("power", "voltage"), default="power",
                    help="the command: power P_heat [W] (default) or voltage V [V] (the "
                    "planned power converted with the model's resistance)")
    sp.add_argument("--sensor-delay", type=float, default=0.0, metavar="S",
                    help="measurement delay [s] the estimator models (0 for the PID)")
    sp.add_argument("--dt", type=float, default=0.2, metavar="S",
                    help="sample time [s], <= 0.2 (default 0.2): the FMU's fixed step")
    sp.add_argument("--t-max", type=float, default=393.15, metavar="K",
                    help="temperature limit [K] (default 393.15)")
    sp.add_argument("--p-max", type=float, metavar="W",
                    help="heating-power limit [W] (default 1.5 x the power holding T_max); a "
                    "tunable parameter of the FMU")
    sp.add_argument("--voltage-max", type=float, metavar="V",
                    help="voltage limit [V] with --drive voltage (default: the voltage that "
                    "heats with the power limit at T_max)")
    sp.add_argument("--load", type=float, default=0.981, metavar="N",
                    help="the told load [N]: the load estimate's start (default 0.981)")
    sp.add_argument("--fmi-version", type=int, choices=(3, 2), default=3,
                    help="FMI version (default 3)")
    sp.add_argument("--platforms", default=None, metavar="all|LIST",
                    help="the binaries to build, 'all' or a comma-separated list of "
                    "x86_64-linux, aarch64-linux, x86_64-windows, x86_64-darwin, "
                    "aarch64-darwin (default: this machine's only)")
    sp.add_argument("--out", default="TCPMuscleController.fmu", metavar="CTRL.fmu",
                    help="output .fmu file (default TCPMuscleController.fmu)")
    sp.set_defaults(func=_cmd)
