"""The ``tcp-muscle`` command line. Subcommands are registered from the project's modules;
bad arguments give a one-line error and exit code 2."""

from __future__ import annotations

import argparse
import json
import sys


def _params_from(args: argparse.Namespace):
    from tcp_muscle.model import Params, presets

    if getattr(args, "params", None):
        from pathlib import Path

        if not Path(args.params).is_file():
            raise FileNotFoundError(f"--params {args.params!r}: no such file")
        return Params.from_json(args.params)
    return presets.get(getattr(args, "preset", "paper_3x3"))


def _cmd_equilibrium(args: argparse.Namespace) -> int:
    from tcp_muscle.model import coil_equilibrium

    p = _params_from(args)
    s = coil_equilibrium(p, args.temperature, args.load)
    out = {k: getattr(s, k) for k in s.__slots__}
    print(json.dumps(out, indent=2))
    return 0


def _cmd_params(args: argparse.Namespace) -> int:
    p = _params_from(args)
    text = p.to_json(args.out)
    if not args.out:
        print(text)
    return 0


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr, exit code 2 (no usage block)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from tcp_muscle.model import presets

    ap = OneLineParser(prog="tcp-muscle", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    names = ", ".join(presets.PRESETS)

    def common(sp):
        sp.add_argument("--preset", default="paper_3x3",
                        help=f"parameter preset, one of: {names} (default: paper_3x3)")
        sp.add_argument("--params", help="parameter JSON file (overrides --preset)")

    sp = sub.add_parser("equilibrium", help="isotonic coil equilibrium at T [K] and load [N]")
    common(sp)
    sp.add_argument("--temperature", type=float, required=True, help="temperature [K]")
    sp.add_argument("--load", type=float, required=True, help="hanging load [N]")
    sp.set_defaults(func=_cmd_equilibrium)

    sp = sub.add_parser("params", help="print or write a preset's parameters as JSON")
    common(sp)
    sp.add_argument("--out", help="output JSON file")
    sp.set_defaults(func=_cmd_params)

    for register in _extensions():
        register(sub, common)
    return ap


def _extensions():
    """Subcommands contributed by other modules (each a ``register(sub, common)``)."""
    regs = []
    import importlib

    for mod in ("tcp_muscle.fmu_build.cli", "tcp_muscle.controllers.cli_step",
                "tcp_muscle.controllers.cli_track", "tcp_muscle.demo", "tcp_muscle.bench",
                "tcp_muscle.reproduce"):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:
                raise
            continue
        regs.append(m.register)
    return regs


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"tcp-muscle {args.command}: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # model failures (TCPModelError) and others: one line, no traceback
        from tcp_muscle.controllers.plant import PlantError
        from tcp_muscle.model import TCPModelError

        if isinstance(e, TCPModelError):
            print(f"tcp-muscle {args.command}: error: {e}", file=sys.stderr)
            return 2
        if isinstance(e, PlantError):  # a run reached a model limit: not a bad argument
            print(f"tcp-muscle {args.command}: error: {e}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())
