"""``tcp-muscle track``: closed-loop tracking of a contraction reference (MPC or PID) against
the muscle FMU; writes ``track.csv``, ``track.png`` and ``summary.json``.

Exit codes: 0 done; 1 the run stopped at a plant error (a model limit such as the strain
limit; the outputs hold what was recorded and ``summary.json`` its ``status``); 2 bad
arguments."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .common import check_load, input_file, output_dir, params_from


def _time_value(text: str, what: str, example: str) -> tuple[float, float]:
    try:
        t_text, v_text = text.split(":")
        t, v = float(t_text), float(v_text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}, e.g. {example}") from None
    if not (math.isfinite(t) and t >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r}: time must be a number >= 0 s and the value "
                                         "finite")
    return t, v


def _load_step(text: str) -> tuple[float, float]:
    t, f = _time_value(text, "TIME:N", "60:1.47")
    if f < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: time must be >= 0 s and load >= 0 N")
    return t, f


def _ambient_step(text: str) -> tuple[float, float]:
    return _time_value(text, "TIME:K", "60:318.15")


def _controller(text: str) -> str:
    if text in ("mpc", "pid") or (text.startswith("fmu:") and len(text) > 4):
        return text
    raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from 'mpc', 'pid', "
                                     "'fmu:CTRL.fmu')")


def _check_loads(args: argparse.Namespace, p) -> None:
    """Refuse up front a --load or --load-step beyond the plant's capacity at the ambient."""
    plant_p = p
    if args.fmu:
        from tcp_muscle.runtime.fmu_file import fmu_params

        plant_p = fmu_params(args.fmu) or p
    if args.load is not None:
        check_load(plant_p, args.load)
    for _t, f in args.load_step or ():
        check_load(plant_p, f, flag="--load-step")


def _check_bound_model(args: argparse.Namespace, p) -> None:
    """Refuse ``--bound`` on an FMU that carries no full parameter set (a native FMU) and has
    another thermal structure than ``p``: the bound would be computed for another plant."""
    from tcp_muscle.model import thermal
    from tcp_muscle.runtime.fmu_file import check_fmu_kind, fmu_params

    if fmu_params(args.fmu) is None:
        source = f"file {args.params}" if args.params else f"preset {args.preset}"
        check_fmu_kind(args.fmu, "track --bound", drive=args.drive,
                       thermal_nodes=thermal.n_states(p), model=source)


def _cmd_track(args: argparse.Namespace) -> int:
    from tcp_muscle.experiments.loop import TrackingSettings, run_experiment
    from tcp_muscle.runtime.fmu_file import check_fmu_file

    for flag, v in (("--duration", args.duration), ("--dt", args.dt)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"--duration/--dt {v!r}: {flag} must be a positive number of "
                             "seconds")
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise ValueError(f"--noise {args.noise!r}: the length noise std must be >= 0 [m]")
    if args.load is not None and not (math.isfinite(args.load) and args.load >= 0):
        raise ValueError(f"--load {args.load!r}: the load must be a number >= 0 [N]")
    if args.reference:
        input_file("--reference", args.reference)
    output_dir("--out", args.out)
    if args.fmu and args.plant == "library":
        raise ValueError("--plant library with --fmu: the library plant runs --preset/--params, "
                         "not an FMU; drop one of them")
    if args.fmu:
        from tcp_muscle.runtime.fmu_file import check_fmu_kind

        check_fmu_file(input_file("--fmu", args.fmu, text=False), "--fmu")
        check_fmu_kind(args.fmu, "track", drive=args.drive)
    if args.controller.startswith("fmu:"):
        check_fmu_file(input_file("--controller fmu:", args.controller[4:], text=False),
                       "--controller fmu:")
    for flag, v in (("--sensor-delay", args.sensor_delay), ("--sensor-lag", args.sensor_lag),
                    ("--sensor-length-lag", args.sensor_length_lag)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{flag} {v!r}: must be a number of seconds >= 0")
    if args.supply_limit is not None and not (math.isfinite(args.supply_limit)
                                              and args.supply_limit > 0):
        raise ValueError(f"--supply-limit {args.supply_limit!r}: must be a power [W] (or a "
                         "voltage [V] with --drive voltage) > 0")
    p = params_from(args)
    _check_loads(args, p)
    if args.fmu and args.bound:
        _check_bound_model(args, p)
    st = TrackingSettings(
        controller=args.controller, scenario=args.scenario, reference=args.reference,
        duration=args.duration, load=args.load,
        load_steps=args.load_step if args.load_step else None,
        ambient_steps=args.ambient_step if args.ambient_step else None,
        tell_ambient=args.tell_ambient, params=p, plant=args.plant,
        fmu_path=Path(args.fmu) if args.fmu else None, dt=args.dt, T_max=args.t_max,
        P_max=args.p_max, seed=args.seed, noise_length=args.noise,
        use_temperature=args.use_temperature or args.measure == "temperature",
        solver=args.solver if args.solver is not None else TrackingSettings.solver,
        bound=args.bound,
        sensor_delay=args.sensor_delay, T_sensor_lag=args.sensor_lag,
        T_sensor_at=args.sensor_at, length_sensor_lag=args.sensor_length_lag,
        supply_limit=args.supply_limit,
        drive=args.drive, V_max=args.voltage_max, measure_resistance=args.measure == "resistance",
        noise_resistance=args.noise_resistance,
        plant_sensors={k: v for k, v, off in (
            ("length_delay", args.plant_length_delay, 0.0),
            ("T_lag", args.plant_thermometer_lag, 0.0),
            ("T_sensor", args.plant_thermometer_at, "core"),
            ("outlier_rate", args.plant_outliers, 0.0),
            ("outlier_size", args.plant_outlier_size, 1e-3),
            ("dropout_rate", args.plant_dropouts, 0.0),
            ("length_quantum", args.plant_length_quantum, 0.0),
            ("length_lag", args.plant_length_lag, 0.0),
            ("actuation_delay", args.plant_actuation_delay, 0),
            ("supply_limit", args.plant_supply_limit, 0.0)) if v != off})
    try:
        st.check()
    except ValueError as e:
        flags = {"T_max": "--t-max", "noise_length": "--noise", "P_max": "--p-max",
                 "dt": "--dt", "load": "--load", "ambient step": "--ambient-step",
                 "sensor_delay": "--sensor-delay", "T_sensor_lag": "--sensor-lag",
                 "T_sensor_at": "--sensor-at", "length_sensor_lag": "--sensor-length-lag",
                 "V_max": "--voltage-max", "drive": "--drive",
                 "noise_resistance": "--noise-resistance",
                 "measure_resistance": "--measure resistance",
                 "length_delay": "--plant-length-delay", "T_lag": "--plant-thermometer-lag",
                 "T_sensor": "--plant-thermometer-at", "rate": "--plant-outliers/--plant-dropouts",
                 "size": "--plant-outlier-size", "length_quantum": "--plant-length-quantum",
                 "length_lag": "--plant-length-lag", "samples": "--plant-actuation-delay",
                 "supply_limit": "--plant-supply-limit"}
        msg = str(e)
        for k, f in flags.items():
            if msg.startswith(k):
                msg = f"{f}: {msg}"
                break
        raise ValueError(msg) from None
    summary = run_experiment(st, Path(args.out))
    for w in summary["warnings"]:
        if "after the end of the run" in w:
            print(f"tcp-muscle track: warning: {w}", file=sys.stderr)
    keys = ("controller", "scenario", "status", "rmse") + (
        ("rmse_bound", "rmse_over_bound", "rmse_replanning", "rmse_over_replanning")
        if args.bound else ()) + (
        "max_abs_error_settled", "max_hold_offset", "max_temperature", "limit_violations",
        "energy_J", "solve_p50_ms", "solve_p95_ms", "solve_max_ms") + (
        ("V_max", "max_voltage", "voltage_violations") if args.drive == "voltage" else ()) + (
        "warnings",)
    print(json.dumps({"out": str(Path(args.out))} | {k: summary.get(k) for k in keys},
                     indent=2))
    if summary["status"] != "ok":
        print(f"tcp-muscle track: error: {summary['error']} (outputs in {args.out})",
              file=sys.stderr)
        return 1
    return 0


def register(sub, common) -> None:
    """Add the ``track`` subcommand to the ``tcp-muscle`` parser."""
    from tcp_muscle.experiments.scenarios import SCENARIOS

    sp = sub.add_parser("track", help="closed-loop tracking of a contraction reference "
                        "(MPC or PID) against the FMU (CSV, PNG, summary.json)")
    common(sp)
    sp.add_argument("--controller", type=_controller, default="mpc",
                    metavar="mpc|pid|fmu:CTRL.fmu",
                    help="mpc (default), pid, or a controller FMU (build-controller-fmu)")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--reference", metavar="FILE.csv",
                   help="reference CSV with columns time [s], contraction [1]; the run lasts "
                   "to its last time unless --duration is given")
    g.add_argument("--scenario", default="standard", choices=sorted(SCENARIOS),
                   help="named scenario (default: standard)")
    sp.add_argument("--load", type=float, metavar="N",
                    help="initial hanging load [N] (default 0.981 = 100 g); the controller "
                    "is told this one")
    sp.add_argument("--load-step", type=_load_step, action="append", metavar="TIME:N",
                    help="unannounced load change at TIME [s] to N [N] (repeatable; "
                    "replaces the scenario's)")
    sp.add_argument("--ambient-step", type=_ambient_step, action="append", metavar="TIME:K",
                    help="ambient temperature change at TIME [s] to K [K] (repeatable; "
                    "replaces the scenario's); unannounced unless --tell-ambient")
    sp.add_argument("--tell-ambient", action="store_true",
                    help="tell the controller the ambient temperature as it changes")
    sp.add_argument("--duration", type=float, metavar="S",
                    help="run length [s] (default: the scenario's, or a CSV's last time)")
    sp.add_argument("--dt", type=float, default=0.2, metavar="S",
                    help="sample time [s], <= 0.2 (default 0.2)")
    sp.add_argument("--t-max", type=float, default=393.15, metavar="K",
                    help="temperature limit [K] (default 393.15; at most the model's 453.15)")
    sp.add_argument("--p-max", type=float, metavar="W",
                    help="heating power limit [W] (default 1.5 x the power holding T_max)")
    sp.add_argument("--supply-limit", type=float, metavar="W",
                    help="tell the controller the supply's limit [W] (or [V] with --drive "
                    "voltage): its --p-max (--voltage-max) is at most this; the simulated "
                    "plant's own is --plant-supply-limit")
    sp.add_argument("--noise", type=float, default=1e-5, metavar="M",
                    help="length measurement noise std [m], >= 0 (default 1e-5)")
    sp.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    sp.add_argument("--use-temperature", action="store_true",
                    help="let the controller use the measured temperature as well")
    sp.add_argument("--measure", choices=("temperature", "resistance"),
                    help="what the estimator measures besides the length: temperature (a "
                    "thermocouple, as --use-temperature) or resistance (self-sensing: the "
                    "heater's resistance R, no thermocouple)")
    sp.add_argument("--noise-resistance", type=float, default=2e-3, metavar="OHM",
                    help="resistance measurement noise std [Ohm], >= 0 (default 2e-3)")
    sp.add_argument("--drive", choices=("power", "voltage"), default="power",
                    help="the plant's heating input: power P_heat [W] (default) or voltage V "
                    "[V] (the controller converts its planned power with its model's "
                    "resistance)")
    sp.add_argument("--voltage-max", type=float, metavar="V",
                    help="voltage limit [V] with --drive voltage (default: the voltage that "
                    "heats with the power limit at T_max)")
    sp.add_argument("--sensor-delay", type=float, default=0.0, metavar="S",
                    help="tell the estimator that the measurements arrive S [s] late (a "
                    "need not be a whole number of samples; default 0)")
    sp.add_argument("--sensor-lag", type=float, default=0.0, metavar="S",
                    help="tell the estimator the thermometer's first-order time constant "
                    "[s] (default 0: none)")
    sp.add_argument("--sensor-length-lag", type=float, default=0.0, metavar="S",
                    help="tell the estimator the length sensor's first-order time constant "
                    "[s] (the MPC, and the PID with a measured temperature; default 0: none)")
    sp.add_argument("--sensor-at", choices=("core", "surface"), default="core",
                    help="where the thermometer sits (surface: needs a two-node thermal "
                    "model, thermal_nodes = two; default core)")
    # the simulated plant's own sensors (not told to the controller: the --sensor-* flags do)
    sp.add_argument("--plant-length-delay", type=float, default=0.0, metavar="S",
                    help="the simulated plant's length arrives S [s] late (not told to the "
                    "controller; --sensor-delay tells it; default 0)")
    sp.add_argument("--plant-thermometer-lag", type=float, default=0.0, metavar="S",
                    help="the simulated plant's thermometer lags with time constant S [s] "
                    "(not told; --sensor-lag tells it; default 0)")
    sp.add_argument("--plant-thermometer-at", choices=("core", "surface"), default="core",
                    help="where the simulated plant's thermometer sits (surface: a two-node "
                    "plant; not told; --sensor-at tells it; default core)")
    sp.add_argument("--plant-outliers", type=float, default=0.0, metavar="RATE",
                    help="fraction [0, 1] of the plant's length samples that are outliers "
                    "(default 0)")
    sp.add_argument("--plant-outlier-size", type=float, default=1e-3, metavar="M",
                    help="size of a length outlier [m] (default 1e-3)")
    sp.add_argument("--plant-dropouts", type=float, default=0.0, metavar="RATE",
                    help="fraction [0, 1] of the plant's length samples lost (NaN; default 0)")
    sp.add_argument("--plant-length-quantum", type=float, default=0.0, metavar="M",
                    help="resolution of the plant's length sensor [m] (default 0: none)")
    sp.add_argument("--plant-length-lag", type=float, default=0.0, metavar="S",
                    help="first-order time constant of the plant's length sensor [s] "
                    "(not told; --sensor-length-lag tells it; default 0: none)")
    sp.add_argument("--plant-actuation-delay", type=int, default=0, metavar="N",
                    help="the heating input reaches the plant N samples late (default 0)")
    sp.add_argument("--plant-supply-limit", type=float, default=0.0, metavar="W",
                    help="the plant's supply caps the heating input at this power [W] (or "
                    "voltage [V] with --drive voltage; default 0: none)")
    sp.add_argument("--solver", choices=("gn", "c", "sqpmethod", "ipopt"), default=None,
                    help="MPC solver (default: the tracking settings' default; gn: "
                    "Gauss-Newton SQP with qpOASES; c: the same iterations in the generated "
                    "C with DAQP, what the MPC controller FMU runs)")
    sp.add_argument("--bound", action="store_true",
                    help="also compute the best RMSE any controller can reach on this run "
                    "under the same limits, strain limit included, knowing the load schedule "
                    "(rmse_bound), and the RMSE of re-planning at each load change "
                    "(rmse_replanning, a strategy, not a bound) in summary.json; ~2-4 s")
    sp.add_argument("--plant", choices=("fmu", "library"), default="fmu",
                    help="fmu (default) or the library stand-in")
    sp.add_argument("--fmu", metavar="FILE.fmu", help="a prebuilt FMU (default: cached build); "
                    "may have other parameters than the controller's --preset/--params")
    sp.add_argument("--out", default="track_out", metavar="DIR", help="output directory")
    sp.set_defaults(func=_cmd_track)
