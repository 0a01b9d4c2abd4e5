"""The ``tcp-muscle`` command line. Bad arguments give a one-line error and exit code 2.

Each subcommand is one module of :mod:`tcp_muscle.cli` with a ``register(sub, common)``."""

from __future__ import annotations

import argparse
import os
import sys

from . import (
    bench,
    build_controller_fmu,
    build_fmu,
    build_pair_ssp,
    build_ssp,
    calibrate,
    campaign,
    demo,
    equilibrium,
    identify,
    params,
    reproduce,
    step,
    track,
)

#: the subcommands, in the order of ``tcp-muscle --help``
COMMANDS = (equilibrium, params, build_fmu, build_controller_fmu, build_ssp, build_pair_ssp,
            step, track, campaign, demo, bench, reproduce, calibrate, identify)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr, exit code 2 (no usage block)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from tcp_muscle.model import presets

    ap = OneLineParser(prog="tcp-muscle", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    names = ", ".join(presets.PRESETS)

    def common(sp):
        sp.add_argument("--preset", default="paper_3x3",
                        help=f"parameter preset, one of: {names} (default: paper_3x3)")
        sp.add_argument("--params", help="parameter JSON file (overrides --preset)")

    for command in COMMANDS:
        command.register(sub, common)
    return ap


def _os_message(e: OSError) -> str:
    """One line for a system error, naming the file first (``'x': File exists``)."""
    if e.filename is not None and e.strerror and str(e).startswith("["):
        return f"{str(e.filename)!r}: {e.strerror.lower()}"
    return str(e)


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        # the reader went away (``tcp-muscle params | head``): stop silently, as cat does
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 1
    except (ValueError, FileNotFoundError, OSError) as e:
        msg = _os_message(e) if isinstance(e, OSError) else str(e)
        print(f"tcp-muscle {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except Exception as e:  # model failures (TCPModelError) and others: one line, no traceback
        from tcp_muscle.model import TCPModelError
        from tcp_muscle.runtime.plant import PlantError

        if isinstance(e, TCPModelError):
            print(f"tcp-muscle {args.command}: error: {e}", file=sys.stderr)
            return 2
        if isinstance(e, PlantError):  # a run reached a model limit: not a bad argument
            print(f"tcp-muscle {args.command}: error: {e}", file=sys.stderr)
            return 1
        raise

