"""CLI hooks: ``tcp-muscle reproduce`` and ``tcp-muscle calibrate`` (thin argument parsing; the
work is in :mod:`tcp_muscle.model.reproduce` and :mod:`tcp_muscle.model.calibrate`)."""

from __future__ import annotations

import argparse
import json


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from tcp_muscle.model import reproduce

    rows = reproduce.run(args.out, quick=args.quick, progress=not args.no_progress)
    counts = {v: sum(r.verdict == v for r in rows) for v in reproduce.VERDICTS}
    print(f"wrote {args.out}/reproduction.md ({len(rows)} claims: "
          + ", ".join(f"{n} {v}" for v, n in counts.items()) + ")")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from tcp_muscle.cli import _params_from
    from tcp_muscle.model import calibrate

    p = _params_from(args)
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
    sp = sub.add_parser("reproduce", help="regenerate the paper's Figs. 12-24 and a claims "
                        "table (reproduction.md)")
    sp.add_argument("--out", default="reproduction", help="output directory [reproduction]")
    sp.add_argument("--quick", action="store_true", help="reduced grids (< 30 s)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bars")
    sp.set_defaults(func=_cmd_reproduce)

    sp = sub.add_parser("calibrate", help="fit unstated parameters to a measured isotonic "
                        "heating curve (CSV: temperature [K], load [N], contraction [1])")
    common(sp)
    sp.add_argument("--data", required=True, help="CSV file with columns temperature, load, "
                    "contraction")
    sp.add_argument("--out", help="write the fitted parameter set (JSON, Params.to_json)")
    sp.add_argument("--fit", nargs="+", metavar="NAME",
                    help="parameters to fit: coil_radius, thermal_torsion_efficiency, "
                    "bias_angle, coil_angle [coil_radius thermal_torsion_efficiency]")
    sp.add_argument("--sigma", type=float, help="known standard deviation of the measured "
                    "contraction (default: estimated from the residuals)")
    sp.add_argument("--json", action="store_true", help="print the fit report as JSON")
    sp.set_defaults(func=_cmd_calibrate)
