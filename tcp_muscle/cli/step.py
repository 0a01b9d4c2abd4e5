"""``tcp-muscle step``: heating-step and cool-down responses of the muscle FMU."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .common import check_load, input_file, output_dir, params_from


def _cmd_step(args: argparse.Namespace) -> int:
    from tcp_muscle.experiments.step import run_step_experiment
    from tcp_muscle.runtime.plant import check_fmu_file

    # cheap argument checks first, before any FMU is built (the parameters first: a bad
    # --preset or --params is named whatever else is missing)
    p = params_from(args)
    given = [(d, getattr(args, d)) for d in ("power", "voltage", "current")
             if getattr(args, d)]
    if len(given) != 1:
        raise ValueError("give the heating steps with exactly one of --power W, --voltage V, "
                         "--current A (repeatable; --power for an FMU driven by power, the "
                         "default build)")
    drive, levels = given[0]
    unit = {"power": "W", "voltage": "V", "current": "A"}[drive]
    for w in levels:
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"--{drive} {w!r}: the heating {drive} must be a number >= 0 "
                             f"[{unit}] (0: a baseline run)")
    if not (math.isfinite(args.load) and args.load >= 0):
        raise ValueError(f"--load {args.load!r}: the load must be a number >= 0 [N]")
    for flag, v in (("--duration", args.duration), ("--cooldown", args.cooldown),
                    ("--dt", args.dt)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{flag} {v!r}: must be a positive number of seconds")
    if args.fmu:
        input_file("--fmu", args.fmu, text=False)
        try:
            check_fmu_file(args.fmu)
        except ValueError as e:
            raise ValueError(f"--fmu {args.fmu!r}: {str(e).split(': ', 1)[-1]}") from None
    source = f"file {args.params}" if args.params else f"preset {args.preset}"
    if args.fmu:
        # the FMU's own parameters (start values) are the comparison model, as in track
        from tcp_muscle.runtime.fmu_file import check_fmu_kind, fmu_params

        check_fmu_kind(args.fmu, "step")
        fp = fmu_params(args.fmu)
        if fp is not None:
            p, source = fp, f"the start values of the FMU {args.fmu}"
        else:   # a native FMU: the comparison model is --preset/--params, of its structure
            from tcp_muscle.model import thermal

            check_fmu_kind(args.fmu, "step", thermal_nodes=thermal.n_states(p), model=source)
    check_load(p, args.load, temperature=args.ambient)
    output_dir("--out", args.out)
    summary = run_step_experiment(
        levels, args.load, Path(args.out), p, heat_duration=args.duration,
        cool_duration=args.cooldown, dt=args.dt, ambient=args.ambient,
        fmu_path=Path(args.fmu) if args.fmu else None, interface=args.interface,
        params_source=source, drive=drive)
    keys = (() if drive == "power" else (f"{drive}_{unit}",)) + (
        "power_W", "status", "rise_time_s", "settling_time_s", "overshoot_percent",
        "steady_state_contraction", "steady_state_contraction_change")
    brief = [{k: r[k] for k in keys}
             | {"first_order": r["first_order"]["contraction"]}
             if r["status"] == "ok" else r for r in summary["responses"]]
    print(json.dumps({"out": str(Path(args.out)), "status": summary["status"],
                      "responses": brief}, indent=2))
    if summary["status"] != "ok":
        print(f"tcp-muscle step: error: {summary['error']}; wrote what was recorded to "
              f"{args.out} (summary.json status {summary['status']!r})", file=sys.stderr)
        return 1
    return 0


def register(sub, common) -> None:
    """Add the ``step`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("step", help="heating-step and cool-down responses of the FMU "
                        "(CSV, PNG, summary.json)")
    common(sp)
    sp.add_argument("--power", type=float, action="append", metavar="W",
                    help="heating power [W] (repeat for several responses; 0 is a baseline "
                         "run); for an FMU driven by power (the default build)")
    sp.add_argument("--voltage", type=float, action="append", metavar="V",
                    help="heating voltage [V] instead of --power, for an FMU driven by voltage "
                         "(build-fmu --drive voltage; built and cached without --fmu)")
    sp.add_argument("--current", type=float, action="append", metavar="A",
                    help="heating current [A] instead of --power, for an FMU driven by current "
                         "(build-fmu --drive current); above the safe current (its steady state "
                         "reaches 453.15 K; summary.json current_limits) the temperature runs "
                         "away and the run ends with a thermal-runaway error")
    sp.add_argument("--load", type=float, required=True, metavar="N", help="hanging load [N]")
    sp.add_argument("--duration", type=float, metavar="S",
                    help="heating phase [s] (default 10 thermal time constants)")
    sp.add_argument("--cooldown", type=float, metavar="S",
                    help="cool-down phase [s] (default: the heating duration)")
    sp.add_argument("--dt", type=float, default=0.1, metavar="S", help="sample time [s]")
    sp.add_argument("--ambient", type=float, metavar="K",
                    help="ambient and initial temperature [K] (default T_ref)")
    sp.add_argument("--out", default="step_out", metavar="DIR", help="output directory")
    sp.add_argument("--fmu", metavar="PATH",
                    help="use this isotonic FMU instead of building (or reusing) the cached "
                         "one; its parameters (start values) are the library model it is "
                         "compared with and linearised from (a native FMU carries none: "
                         "--preset/--params then, of the FMU's thermal structure)")
    sp.add_argument("--interface", choices=("ModelExchange", "CoSimulation"),
                    default="ModelExchange", help="FMI interface to run")
    sp.set_defaults(func=_cmd_step)
