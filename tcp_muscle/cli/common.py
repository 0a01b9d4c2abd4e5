"""What every subcommand shares: the parameter set named by ``--preset`` or ``--params``, the
one vocabulary of file-argument errors, and the load check against the muscle's capacity.

File arguments, the same in every command (each error one line naming the flag and the path):

- an input file must exist, be a file (not a folder), be readable and, for a text file, hold
  UTF-8 text;
- an output file's folder must exist (no command creates parent folders it was not given), and
  the path must not be a folder;
- an output folder is created when missing, but its parent must exist, and it must not be a
  file.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable
from pathlib import Path

from tcp_muscle.model import Params
from tcp_muscle.runtime.params import load_params


def input_file(flag: str, path: str | Path, text: bool = True) -> Path:
    """``path`` as a Path if it is a readable file (UTF-8 text when ``text``).

    Raises
    ------
    FileNotFoundError
        nothing at ``path``.
    ValueError
        a folder, an unreadable file, or (``text``) bytes that are not UTF-8 text.
    """
    p = Path(path)
    where = f"{flag} {str(path)!r}"
    if p.is_dir():
        raise ValueError(f"{where}: is a folder, not a file")
    if not p.exists():
        parent = p.parent
        if str(parent) not in ("", ".") and not parent.is_dir():
            raise FileNotFoundError(f"{where}: no such file (the folder {str(parent)!r} does "
                                    "not exist)")
        raise FileNotFoundError(f"{where}: no such file")
    if not os.access(p, os.R_OK):
        raise ValueError(f"{where}: permission denied (the file is not readable)")
    if text:
        try:
            p.read_bytes().decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(f"{where}: not a UTF-8 text file (byte 0x{e.object[e.start]:02x} "
                             f"at position {e.start})") from None
    return p


def output_file(flag: str, path: str | Path) -> Path:
    """``path`` as a Path if a file can be written there: its folder exists, it is not a
    folder, and an existing file is writable (it is replaced)."""
    p = Path(path)
    where = f"{flag} {str(path)!r}"
    if p.is_dir():
        raise ValueError(f"{where}: is a folder; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise ValueError(f"{where}: {str(parent)!r} is a file, not a folder")
    if not parent.is_dir():
        raise ValueError(f"{where}: the folder {str(parent)!r} does not exist (create it "
                         "first)")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ValueError(f"{where}: permission denied (cannot write here)")
    return p


def output_dir(flag: str, path: str | Path) -> Path:
    """``path`` as a Path if it is a folder or can be made one (its parent exists); not
    created here (the command creates it when it writes)."""
    p = Path(path)
    where = f"{flag} {str(path)!r}"
    if p.exists() and not p.is_dir():
        raise ValueError(f"{where}: is a file, not a folder")
    parent = p.parent if str(p.parent) else Path(".")
    if not p.exists():
        if parent.exists() and not parent.is_dir():
            raise ValueError(f"{where}: {str(parent)!r} is a file, not a folder")
        if not parent.is_dir():
            raise ValueError(f"{where}: the folder {str(parent)!r} does not exist (create it "
                             "first)")
        if not os.access(parent, os.W_OK):
            raise ValueError(f"{where}: permission denied (cannot create a folder in "
                             f"{str(parent)!r})")
    elif not os.access(p, os.W_OK):
        raise ValueError(f"{where}: permission denied (cannot write in this folder)")
    return p


def params_from(args: argparse.Namespace) -> Params:
    """The parameter set of ``--params FILE`` if given, else of ``--preset NAME``.

    Raises
    ------
    FileNotFoundError
        ``--params`` names no file.
    ValueError
        an unknown preset, a folder, an unreadable or invalid parameter file.
    """
    path = getattr(args, "params", None)
    if path:
        input_file("--params", path)
    return load_params(getattr(args, "preset", "paper_3x3"), path)


def check_load(p: Params, load: float, flag: str = "--load",
               temperature: float | None = None) -> None:
    """Refuse, before any run, a load beyond the muscle's capacity at ``temperature`` [K]
    (default ``p.T_ref``): ``ValueError`` naming the flag, the load and the capacity
    (:func:`tcp_muscle.model.load_capacity`)."""
    from tcp_muscle.model import TCPModelError, load_capacity

    T = p.T_ref if temperature is None else float(temperature)
    try:
        cap = load_capacity(p, T)
    except (ValueError, TCPModelError):
        return   # a bad temperature or an unloaded coil without equilibrium: the run says so
    if load > cap:
        raise ValueError(f"{flag} {load!r}: {_beyond(p, cap, T)}")


def _beyond(p: Params, capacity: float, temperature: float) -> str:
    """The common words of an overload refusal."""
    return (f"beyond the muscle's capacity of {capacity:.4g} N at {temperature:.5g} K (the "
            f"overload limit: rope surface strain above strain_limit {p.strain_limit:g}, or the "
            "coil pulled straight)")


def check_data_loads(p: Params, points: Iterable[tuple[str, float, float]]) -> None:
    """Refuse data with a load beyond the muscle's capacity, as :func:`check_load` refuses a
    flag's: ``points`` are ``(where, load [N], temperature [K])``, ``where`` naming the file
    and the row or sample; the first point whose load exceeds the capacity at its temperature
    (:func:`tcp_muscle.model.load_capacity`) is a ``ValueError`` naming it, the load and the
    capacity. Each distinct point costs one equilibrium (the capacity is computed only for a
    point that overloads); a point at which the coil fails otherwise (coil contact, a
    temperature outside the model's range) is left to the fit, which says so."""
    from tcp_muscle.model import OverloadError, TCPModelError, coil_equilibrium, load_capacity

    seen = set()
    for where, load, T in points:
        F, T = float(load), float(T)
        if (F, T) in seen:
            continue
        seen.add((F, T))
        try:
            coil_equilibrium(p, T, F)
            continue
        except OverloadError:
            pass
        except (ValueError, TCPModelError):
            continue
        try:
            cap = load_capacity(p, T)
        except (ValueError, TCPModelError):
            continue
        if F > cap:
            raise ValueError(f"{where}: load {F!r} N: {_beyond(p, cap, T)}")
