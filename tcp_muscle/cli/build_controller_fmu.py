"""``tcp-muscle build-controller-fmu``: write the controller (PID, or MPC with its estimator)
as an FMI 3.0 or 2.0 Co-Simulation FMU in plain C (see docs/controller-fmu.md)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .common import check_load, input_file, output_file, params_from


def _controller(args: argparse.Namespace):
    from tcp_muscle.controllers.settings import check_sample_time, default_power_limit
    from tcp_muscle.experiments.loop import make_controller

    if args.controller == "pid" and args.measure != "length":
        raise ValueError(f"--measure {args.measure}: the PID controller FMU measures the length "
                         "only (its temperature guard acts on the estimator's temperature, "
                         "which the PID FMU does not carry); allowed: length, or --controller "
                         "mpc --measure temperature|resistance")
    if args.controller == "pid" and not (math.isfinite(args.sensor_delay)
                                         and args.sensor_delay == 0.0):
        raise ValueError(f"--sensor-delay {args.sensor_delay!r}: the PID with a length "
                         "measurement does not model a measurement delay (the MPC's estimator "
                         "does: --controller mpc); allowed: 0")
    if not (math.isfinite(args.sensor_delay) and 0.0 <= args.sensor_delay <= 10.0):
        raise ValueError(f"--sensor-delay {args.sensor_delay!r}: allowed: [0, 10] s")
    if args.sensor_lag != 0.0 and not (args.controller == "mpc"
                                       and args.measure == "temperature"):
        raise ValueError(f"--sensor-lag {args.sensor_lag!r}: the thermometer's lag is told to "
                         "the MPC's estimator; allowed with --controller mpc --measure "
                         "temperature")
    if not (math.isfinite(args.sensor_lag) and args.sensor_lag >= 0.0):
        raise ValueError(f"--sensor-lag {args.sensor_lag!r}: must be a number of seconds >= 0")
    if args.reference and args.controller != "mpc":
        raise ValueError("--reference: a preview table is for the MPC (the PID needs no "
                         "preview); allowed with --controller mpc")
    output_file("--out", args.out)
    check_sample_time(args.dt)
    for flag, v in (("--t-max", args.t_max), ("--p-max", args.p_max), ("--load", args.load),
                    ("--voltage-max", args.voltage_max)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{flag} {v!r}: must be a positive number")
    if args.voltage_max is not None and args.drive != "voltage":
        raise ValueError(f"--voltage-max {args.voltage_max!r} needs --drive voltage")
    p = params_from(args)
    check_load(p, args.load)   # a told load the muscle cannot carry: named as an overload
    T_amb = 298.15
    if not (T_amb < args.t_max <= 453.15):
        raise ValueError(f"--t-max {args.t_max!r}: allowed: ({T_amb}, 453.15] K")
    P_max = args.p_max if args.p_max is not None else default_power_limit(p, args.t_max, T_amb)
    if args.controller == "mpc":
        return make_controller("mpc", p, args.dt, args.t_max, P_max, T_amb, args.load,
                               use_temperature=args.measure == "temperature",
                               use_resistance=args.measure == "resistance",
                               drive=args.drive, V_max=args.voltage_max,
                               sensor_delay=args.sensor_delay,
                               T_sensor_lag=args.sensor_lag)
    return make_controller("pid", p, args.dt, args.t_max, P_max, T_amb, args.load,
                           drive=args.drive, V_max=args.voltage_max)


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.controllers.controller_fmu import build_mpc_fmu, build_pid_fmu
    from tcp_muscle.fmu_build.platforms import parse_platforms

    names = ", ".join(parse_platforms(args.platforms))   # a bad name: refused before the build
    preview = None
    if args.reference:
        from tcp_muscle.experiments.scenarios import read_reference_csv

        preview = read_reference_csv(input_file("--reference", args.reference))
    ctrl = _controller(args)
    out = Path(args.out)
    try:
        if args.controller == "mpc":
            path = build_mpc_fmu(out, ctrl, args.fmi_version, reference=preview,
                                 platforms=args.platforms)
        else:
            path = build_pid_fmu(out, ctrl, args.fmi_version, platforms=args.platforms)
    except RuntimeError as e:   # no compiler, no DAQP sources, compile or validation failure
        print(f"tcp-muscle build-controller-fmu: error: {str(e).splitlines()[0]}",
              file=sys.stderr)
        return 1
    what = "PID" if args.controller == "pid" else (
        "MPC + EKF, reference " + (f"from the preview table {Path(args.reference).name}"
                                   if preview is not None else "held over the horizon"))
    measured = "length" if args.measure == "length" else f"length and {args.measure}"
    print(f"wrote {path} ({what}, {args.drive} drive, {measured} measured, dt {args.dt:g} s, "
          f"FMI {args.fmi_version}.0 Co-Simulation; binaries: {names}; C sources)")
    return 0


def register(sub, common) -> None:
    """Add the ``build-controller-fmu`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("build-controller-fmu", help="build the controller as an FMI 3.0/2.0 "
                        "Co-Simulation FMU in plain C", description=__doc__)
    common(sp)
    sp.add_argument("--controller", choices=("pid", "mpc"), default="pid",
                    help="pid (default) or mpc (the MPC with its EKF, as track --controller "
                    "mpc runs them; the QP solved by DAQP)")
    sp.add_argument("--measure", choices=("length", "temperature", "resistance"),
                    default="length", help="what the controller measures: the length "
                    "(default), or the length and the temperature or the heater's resistance "
                    "(self-sensing; MPC only)")
    sp.add_argument("--drive", choices=("power", "voltage"), default="power",
                    help="the command: power P_heat [W] (default) or voltage V [V] (the "
                    "planned power converted with the model's resistance)")
    sp.add_argument("--sensor-delay", type=float, default=0.0, metavar="S",
                    help="measurement delay [s] the MPC's estimator models (default 0; the "
                    "PID: 0 only)")
    sp.add_argument("--sensor-lag", type=float, default=0.0, metavar="S",
                    help="time constant [s] of the thermometer's lag the MPC's estimator "
                    "models (with --measure temperature; default 0)")
    sp.add_argument("--reference", metavar="FILE.csv",
                    help="MPC: a preview table compiled into the FMU (columns time [s], "
                    "contraction [1], as track --reference reads): the plan tracks it over "
                    "its horizon; without one it holds the input contraction_ref")
    sp.add_argument("--dt", type=float, default=0.2, metavar="S",
                    help="sample time [s], <= 0.2 (default 0.2): the FMU's fixed step")
    sp.add_argument("--t-max", type=float, default=393.15, metavar="K",
                    help="temperature limit [K] (default 393.15)")
    sp.add_argument("--p-max", type=float, metavar="W",
                    help="heating-power limit [W] (default 1.5 x the power holding T_max); a "
                    "tunable parameter of the PID FMU, compiled into the MPC's")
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
