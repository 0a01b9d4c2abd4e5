"""``tcp-muscle calibrate``: fit unstated parameters to a measured isotonic heating curve (thin
argument parsing; the work is in :mod:`tcp_muscle.identification.calibrate`)."""

from __future__ import annotations

import argparse
import json

from .common import check_data_loads, input_file, output_file, params_from


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from tcp_muscle.identification import calibrate

    p = params_from(args)
    input_file("--data", args.data)
    if args.out:
        output_file("--out", args.out)
    data = calibrate.read_csv(args.data)   # every point's load refused beyond the capacity
    check_data_loads(p, ((f"--data {args.data}, row {i + 1}", F, T) for i, (T, F) in
                         enumerate(zip(data.temperature, data.load, strict=True))))
    rep = calibrate.calibrate_file(args.data, p, fit=tuple(args.fit or calibrate.DEFAULT_FIT),
                                   sigma=args.sigma, out=args.out)
    if args.json:
        print(json.dumps(rep.as_dict(), indent=2))
    else:
        print(rep.text())
    if args.out:
        print(f"wrote {args.out}")
    return 0


def register(sub, common) -> None:
    """Add the ``calibrate`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("calibrate", help="fit unstated parameters to a measured isotonic "
                        "heating curve (CSV: temperature [K], load [N], actuation_strain [1])")
    common(sp)
    sp.add_argument("--data", required=True, help="CSV file with columns temperature [K], "
                    "load [N], actuation_strain [1] = (L(T_ref, F) - L) / L(T_ref, F) as a "
                    "fraction (the FMU's actuation_strain, not its contraction (L0 - L) / L0; "
                    "a column named 'contraction' is read as actuation_strain, with a warning)")
    sp.add_argument("--out", help="write the fitted parameter set (JSON, loadable with "
                    "--params) with the fit's summary and warnings")
    sp.add_argument("--fit", nargs="+", metavar="NAME",
                    help="parameters to fit: coil_radius, thermal_torsion_efficiency, "
                    "bias_angle, coil_angle [coil_radius thermal_torsion_efficiency]")
    sp.add_argument("--sigma", type=float, help="known standard deviation of the measured "
                    "actuation strain [1] (default: estimated from the residuals)")
    sp.add_argument("--json", action="store_true", help="print the fit report as JSON")
    sp.set_defaults(func=_cmd_calibrate)
