"""``tcp-muscle identify``: fit the muscle's thermal and mechanical parameters to measured time
series (one or more CSV runs), score the fit (residual tests, held-out runs), write the
parameter set, optionally its FMU and a report."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from tcp_muscle.model import TCPModelError
from tcp_muscle.model.electrical import DRIVES

from .common import check_data_loads, input_file, output_dir, output_file, params_from

#: the thermal structures ``--structure`` names (the heater node has its own option)
STRUCTURE_NAMES = ("one-linear", "one-natural", "two-linear", "two-natural")


def _cmd_identify(args: argparse.Namespace) -> int:
    import numpy as np

    from tcp_muscle.identification import lti
    from tcp_muscle.identification.core import FitWarning
    from tcp_muscle.identification.data import intersample, read_runs
    from tcp_muscle.identification.identify import default_fit, identify, validate, write_params
    from tcp_muscle.identification.structures import (
        AUTO,
        STRUCTURES,
        compare,
        structure_of,
        with_heater,
    )

    for flag, v in (("--sigma-length", args.sigma_length), ("--sigma-T", args.sigma_T),
                    ("--sigma-R", args.sigma_R)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{flag} {v!r}: must be a positive number")
    if args.load is not None and not (math.isfinite(args.load) and args.load >= 0):
        raise ValueError(f"--load {args.load!r}: the load must be a number >= 0 [N]")
    if args.ambient is not None and not (math.isfinite(args.ambient) and args.ambient > 0):
        raise ValueError(f"--ambient {args.ambient!r}: must be a temperature in kelvin")
    if args.fmu and Path(args.fmu).suffix != ".fmu":
        raise ValueError(f"--fmu {args.fmu!r}: the output file must end in .fmu")
    p = params_from(args)
    for flag, files in (("--data", args.data), ("--validate", args.validate or ())):
        for f in files:
            input_file(flag, f)
    for flag, f in (("--out", args.out), ("--fmu", args.fmu)):
        if f:
            output_file(flag, f)
    if args.report:
        output_dir("--report", args.report)
    # the coil's heat-loss options of the start parameters (structural: fixed, not fitted)
    opts = {k: v for k, v in (("convection_geometry", args.convection_geometry),
                              ("radiation_view", args.radiation_view),
                              ("heater_node", args.heater_node)) if v not in (None, "auto")}
    p = p.replace(**opts)
    heater = args.heater_node if args.heater_node == "auto" else None
    if heater and args.structure == "given":
        raise ValueError("--heater-node auto compares structures: use it with --structure "
                         "auto or a two-node structure, or give core or surface")
    if args.fmu and args.structure in STRUCTURES:
        # refuse before the fit a structure the FMU cannot carry
        why = fmu_refusal(p.replace(**STRUCTURES[with_heater(args.structure, p.heater_node)]))
        if why:
            raise ValueError(f"--fmu with --structure {args.structure}: {why}; fit a structure "
                             "the FMU has, or drop --fmu")
    runs = [r for f in args.data
            for r in read_runs(f, load=args.load, ambient=args.ambient,
                               coil_length=p.coil_length)]
    held = [r for f in args.validate or ()
            for r in read_runs(f, load=args.load, ambient=args.ambient,
                               coil_length=p.coil_length)]
    # a load beyond the capacity at the run's ambient (as step and track refuse one)
    check_data_loads(p, ((f"{flag} {r.name}, t = {t:g} s", F, Ta)
                         for flag, rs in (("--data", runs), ("--validate", held)) for r in rs
                         for t, F, Ta in _load_points(r)))
    runs = [intersample(r, args.intersample) for r in runs]
    held = [intersample(r, args.intersample) for r in held]
    if args.operating_point is not None:
        P_op, F_op = args.operating_point
        lti.check_operating_point(P_op, F_op)
    kw = dict(fit=tuple(args.fit or default_fit(runs)), sigma_length=args.sigma_length,
              sigma_T=args.sigma_T, sigma_R=args.sigma_R, use_temperature=not args.no_temperature,
              covariance=args.covariance, loss=args.loss, noise_model=args.noise_model,
              thermometer=args.thermometer)
    if args.structure == "given":
        ident = identify(runs, p, **kw)
    else:
        names = AUTO if args.structure == "auto" else (args.structure,)
        ident = compare(runs, p, structures=names, heater_node=heater, **kw)
    if held:
        ident = validate(ident, held, sigma_length=args.sigma_length, sigma_T=args.sigma_T,
                         sigma_R=args.sigma_R)
    if args.operating_point is None:
        P_op = float(np.mean([np.mean(r.P_heat) for r in runs]))
        F_op = float(np.mean([np.mean(r.F_load) for r in runs]))
    T_op = float(np.mean([np.mean(r.T_amb) for r in runs]))

    def failed(stage: str, e: Exception):
        """A later stage that fails keeps the fit: a warning says what was not done."""
        return replace(ident, warnings=ident.warnings + (FitWarning(
            "export", (), (), f"{stage} not done ({type(e).__name__}: "
            f"{' '.join(str(e).split())}); the fitted parameters stand"),))

    try:
        ident = replace(ident, extra={**ident.extra,
                                      "lti": lti.export(ident.params, P_op, F_op, T_op)})
    except (ValueError, ArithmeticError, np.linalg.LinAlgError, TCPModelError) as e:
        ident = failed(f"the linear model at P = {P_op:g} W, F = {F_op:g} N", e)
    refused = fmu_refusal(ident.params) if args.fmu else ""
    fmu_error = ""
    if args.fmu and not refused:
        from tcp_muscle.fmu_build.build import build_fmu

        try:
            fmu_written = str(build_fmu(Path(args.fmu), ident.params, drive=args.fmu_drive))
        except (ValueError, OSError, RuntimeError, TCPModelError) as e:
            ident = failed(f"the FMU {args.fmu}", e)
            fmu_error = " ".join(str(e).split())
            fmu_written = ""
    written = []
    if args.out:
        written.append(str(write_params(args.out, ident)))
    if args.report:
        from tcp_muscle.identification.report import write_report

        try:
            written.append(str(write_report(ident, args.report)))
        except (ValueError, OSError, RuntimeError, ArithmeticError) as e:
            ident = failed(f"the report in {args.report}", e)
            if args.out:          # the parameter file carries the warning too
                write_params(args.out, ident)
    if args.fmu and not refused and fmu_written:
        written.append(fmu_written)
    if args.json:
        print(json.dumps(ident.as_dict() | {"written": written}, indent=2))
    else:
        print(ident.text())
        for w in written:
            print(f"wrote {w}")
    if fmu_error:
        raise ValueError(f"--fmu {args.fmu}: not written ({fmu_error}); the fitted parameters "
                         "are in --out")
    if refused:
        raise ValueError(f"--fmu {args.fmu}: not written: the data support "
                         f"{structure_of(ident.params)}, and {refused}; the fitted parameters "
                         "are in --out; for an FMU fit --structure one-linear or one-natural")
    return 0


def _load_points(run) -> list[tuple[float, float, float]]:
    """(time [s], load [N], ambient [K]) of the first sample of each distinct load and ambient
    of ``run``, in time order (the points its loads are checked at)."""
    seen, out = set(), []
    for t, F, Ta in zip(run.time, run.F_load, run.T_amb, strict=True):
        if (F, Ta) not in seen:
            seen.add((F, Ta))
            out.append((float(t), float(F), float(Ta)))
    return out


def fmu_refusal(p) -> str:
    """Why the FMU cannot carry the parameter set ``p`` ('' when it can): the FMU's own
    variable table decides, so the refusal lifts when the FMU gains an option."""
    from tcp_muscle.fmu_build.variables import variable_table

    try:
        variable_table(p)
    except ValueError as e:
        return str(e).split(";")[0]
    return ""


def register(sub, common) -> None:
    """Add the ``identify`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("identify", help="fit thermal and mechanical parameters to measured "
                        "time series (CSV: time [s], P_heat [W] (or V [V] and I [A]), length [m], "
                        "optional T [K], R [Ohm], F_load [N], T_amb [K])", description=__doc__)
    common(sp)
    sp.add_argument("--data", action="append", required=True, metavar="RUN.csv",
                    help="a measured run (repeat for several runs, fitted together)")
    sp.add_argument("--fit", nargs="+", metavar="NAME",
                    help="parameters to fit: h_conv, specific_heat, surface_factor, "
                    "coil_radius, thermal_torsion_efficiency, bias_angle, coil_angle; the "
                    "thermal options' convection_factor, emissivity, core_fraction, "
                    "internal_conductance; the resistance's R_ref, alpha_R, R_contraction "
                    "(runs with a resistance reading: R, or V and I); the "
                    "bench's length_offset [m], T_offset [K], switch_delay [s]; per run T0 "
                    "(initial temperature) and ambient_drift [K/s] [h_conv specific_heat "
                    "coil_radius thermal_torsion_efficiency T0, and R_ref alpha_R when a run "
                    "has a resistance reading]")
    sp.add_argument("--validate", action="append", metavar="RUN.csv",
                    help="a held-out run to score the fitted model on (repeatable; not fitted)")
    sp.add_argument("--covariance", choices=("auto", "classical", "HAC", "bootstrap"),
                    default="auto",
                    help="parameter covariance: classical (J^T J)^-1 s^2, HAC (Newey-West, "
                    "robust to autocorrelated residuals), bootstrap (a moving-block bootstrap "
                    "of the residuals: 50 refits), or auto: HAC when the residuals fail the "
                    "whiteness test [auto]")
    sp.add_argument("--intersample", choices=("zoh", "foh", "switch-unknown"), default="zoh",
                    help="how the logged power behaves between samples: zoh (held from its "
                    "sample to the next), switch-unknown (a switch at an unknown instant "
                    "within the interval: a relay or PWM not synchronised with the logger), "
                    "foh (varying linearly, e.g. a held voltage on a changing resistance) "
                    "[zoh]")
    sp.add_argument("--noise-model", choices=("auto", "white"), default="auto",
                    help="measurement noise: auto (an output whose residuals are coloured "
                    "noise, explained by an AR(p) model chosen by BIC and not answering the "
                    "power, is refitted prewhitened by it) or white [auto]")
    sp.add_argument("--thermometer", choices=("core", "surface"), default="core",
                    help="the node the T column measures: core (the heater) or surface (a "
                    "two-node structure's surface node; auto then compares the two-node "
                    "structures only) [core]")
    sp.add_argument("--loss", choices=("linear", "huber"), default="linear",
                    help="fit loss: linear (least squares) or huber (robust: a gross error in "
                    "the data, an outlier, pulls with a bounded force) [linear]")
    sp.add_argument("--convection-geometry", choices=("blended", "coil", "rope"),
                    help="natural heat loss: the body whose convection is computed (blended, "
                    "the coil's envelope cylinder coil, the rope as a straight wire rope); "
                    "fixed, not fitted [the start parameters': blended]")
    sp.add_argument("--radiation-view", choices=("helix", "none"),
                    help="natural heat loss: helix (the coil sees itself: its self view factor "
                    "lowers the effective emissivity) or none; fixed, not fitted [the start "
                    "parameters': helix]")
    sp.add_argument("--heater-node", choices=("core", "surface", "auto"),
                    help="two-node structures: the node the heating power enters, core (an "
                    "embedded wire) or surface (a plated thread); auto fits both and keeps the "
                    "one of least BIC where the data can tell them apart (it says when they "
                    "cannot: a fast mode settled within a sample step) [the start "
                    "parameters': core]")
    sp.add_argument("--structure", default="auto",
                    choices=("auto", *STRUCTURE_NAMES, "given"),
                    help="thermal structure: auto fits one-linear (one node, linear heat "
                    "loss), one-natural (natural convection and radiation) and two-linear "
                    "(core and surface nodes) and keeps the one of least BIC; a name fits that "
                    "one (two-natural: two nodes, natural heat loss; not in auto); given keeps "
                    "the start parameters' [auto]")
    sp.add_argument("--operating-point", nargs=2, type=float, metavar=("P", "F"),
                    help="heating power [W] and load [N] of the linear (python-control) model "
                    "in the output [mean power and load of the runs]")
    sp.add_argument("--load", type=float, metavar="N",
                    help="constant hanging load [N] for runs without an F_load column")
    sp.add_argument("--ambient", type=float, metavar="K",
                    help="constant ambient temperature [K] for runs without a T_amb column")
    sp.add_argument("--sigma-length", type=float, metavar="M",
                    help="standard deviation of the length measurement [m] (default: "
                    "estimated from the data)")
    sp.add_argument("--sigma-T", type=float, metavar="K",
                    help="standard deviation of the temperature measurement [K] (default: "
                    "estimated from the data)")
    sp.add_argument("--sigma-R", type=float, metavar="OHM",
                    help="standard deviation of the resistance reading [Ohm] (default: "
                    "estimated from the data)")
    sp.add_argument("--no-temperature", action="store_true",
                    help="ignore the runs' T columns (fit the length only)")
    sp.add_argument("--out", metavar="PARAMS.json",
                    help="write the fitted parameter set (loadable with --params) and the "
                    "fit's summary")
    sp.add_argument("--fmu", metavar="OUT.fmu", help="build the FMU of the fitted parameters")
    sp.add_argument("--fmu-drive", choices=DRIVES, default="power",
                    help="heating input of the --fmu FMU: power P_heat [W], voltage V [V] or "
                    "current I [A] (with the fitted R_ref, alpha_R) [power]")
    sp.add_argument("--report", metavar="DIR", help="write plots, residuals and the parameter "
                    "table to DIR")
    sp.add_argument("--json", action="store_true", help="print the fit's summary as JSON")
    sp.set_defaults(func=_cmd_identify)
