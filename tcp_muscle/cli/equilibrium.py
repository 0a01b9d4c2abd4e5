"""``tcp-muscle equilibrium``: one isotonic coil equilibrium as JSON."""

from __future__ import annotations

import argparse
import json
import math

from .common import check_load, params_from


def _cmd_equilibrium(args: argparse.Namespace) -> int:
    from tcp_muscle.model import coil_equilibrium

    p = params_from(args)
    if not (math.isfinite(args.load) and args.load >= 0):
        raise ValueError(f"--load {args.load!r}: the load must be a number >= 0 [N]")
    if not math.isfinite(args.temperature):
        raise ValueError(f"--temperature {args.temperature!r}: must be a temperature in kelvin")
    check_load(p, args.load, temperature=args.temperature)   # an overload, named as such
    s = coil_equilibrium(p, args.temperature, args.load)
    out = {k: getattr(s, k) for k in s.__slots__}
    print(json.dumps(out, indent=2))
    return 0


def register(sub, common) -> None:
    """Add the ``equilibrium`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("equilibrium", help="isotonic coil equilibrium at T [K] and load [N]")
    common(sp)
    sp.add_argument("--temperature", type=float, required=True, help="temperature [K]")
    sp.add_argument("--load", type=float, required=True, help="hanging load [N]")
    sp.set_defaults(func=_cmd_equilibrium)
