"""What every subcommand shares: the parameter set named by ``--preset`` or ``--params``."""

from __future__ import annotations

import argparse

from tcp_muscle.model import Params
from tcp_muscle.runtime.params import load_params


def params_from(args: argparse.Namespace) -> Params:
    """The parameter set of ``--params FILE`` if given, else of ``--preset NAME``.

    Raises
    ------
    FileNotFoundError
        ``--params`` names no file.
    ValueError
        an unknown preset or an invalid parameter file.
    """
    path = getattr(args, "params", None)
    try:
        return load_params(getattr(args, "preset", "paper_3x3"), path)
    except FileNotFoundError:
        raise FileNotFoundError(f"--params {path!r}: no such file") from None
