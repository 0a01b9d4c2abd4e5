"""C sources from CasADi Functions, written the one way every C core of the project uses.

:func:`generate_c` writes ``NAME_gen.c`` and ``NAME_gen.h`` with CasADi's ``CodeGenerator``
(doubles, ``long long int`` indices, no export attributes) and, optionally, ``NAME_sizes.h``
with the largest work sizes of the Functions: the hand-written C calls each generated Function
with one static buffer of each kind, so each buffer must fit the largest of them.
:func:`work_sizes` gives those sizes for a header that holds other constants too.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

#: CasADi's work-size queries, in the order the macros are written
_SIZE_KINDS = ("sz_w", "sz_iw", "sz_arg", "sz_res")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

#: the first line of ``NAME_sizes.h`` unless told otherwise
SIZES_COMMENT = "generated: the work sizes of the generated functions"


def _check_identifier(what: str, value: object) -> None:
    if not isinstance(value, str) or not _IDENTIFIER.match(value):
        raise ValueError(f"{what} = {value!r} is not a C identifier; allowed: letters, digits "
                         "and '_', not starting with a digit")


def _check_functions(functions: Sequence[ca.Function]) -> list[ca.Function]:
    fs = list(functions)
    if not fs:
        raise ValueError("functions = [] is empty; allowed: one or more casadi.Function")
    seen: set[str] = set()
    for i, f in enumerate(fs):
        if not isinstance(f, ca.Function):
            raise ValueError(f"functions[{i}] = {f!r} is a {type(f).__name__}; allowed: "
                             "casadi.Function")
        if f.name() in seen:
            raise ValueError(f"functions[{i}] is named {f.name()!r} like an earlier one; "
                             "allowed: distinct names (each becomes a C function)")
        seen.add(f.name())
    return fs


def work_sizes(functions: Sequence[ca.Function], prefix: str) -> dict[str, int]:
    """The largest work sizes of ``functions``, as C macro names and values.

    Parameters
    ----------
    functions : sequence of casadi.Function
        The Functions one buffer of each kind serves (at least one).
    prefix : str
        The macros' prefix, a C identifier: ``prefix + "_SZ_W"`` and so on.

    Returns
    -------
    dict of str to int
        ``PREFIX_SZ_W``, ``PREFIX_SZ_IW``, ``PREFIX_SZ_ARG``, ``PREFIX_SZ_RES`` in that order:
        the largest ``sz_w()``, ``sz_iw()``, ``sz_arg()``, ``sz_res()`` of ``functions``
        [entries], at least 1 (a C array cannot have length 0).

    Raises
    ------
    ValueError
        For an empty ``functions``, an entry that is not a ``casadi.Function``, two with one
        name, or a ``prefix`` that is not a C identifier.
    """
    _check_identifier("prefix", prefix)
    fs = _check_functions(functions)
    return {f"{prefix}_{kind.upper()}": max(max(int(getattr(f, kind)()) for f in fs), 1)
            for kind in _SIZE_KINDS}


def generate_c(functions: Sequence[ca.Function], folder: Path | str, name: str, prefix: str,
               *, symbol_prefix: str | None = None, sizes_header: bool = True,
               comment: str = SIZES_COMMENT) -> Path:
    """Write the C of ``functions`` into ``folder``: ``NAME_gen.c``, ``NAME_gen.h`` and (with
    ``sizes_header``) ``NAME_sizes.h``; return the path of ``NAME_gen.c``.

    Parameters
    ----------
    functions : sequence of casadi.Function
        The Functions to generate, each a C function of its own name (at least one, distinct
        names).
    folder : Path or str
        An existing folder; files of the same names in it are replaced.
    name : str
        The files' stem, a C identifier (``"ctrl"``: ``ctrl_gen.c``, ``ctrl_sizes.h``).
    prefix : str
        The work-size macros' prefix, a C identifier (``"CTRL"``: ``CTRL_SZ_W``, ...; see
        :func:`work_sizes`).
    symbol_prefix : str, optional
        CasADi's ``prefix`` option: put before the generated file's own helper symbols, so that
        two generated files link into one binary (default: none, CasADi's names).
    sizes_header : bool
        Write ``NAME_sizes.h``; without it the caller puts :func:`work_sizes` into a header of
        its own.
    comment : str
        The text of the C comment that opens ``NAME_sizes.h``.

    Returns
    -------
    Path
        ``folder / (name + "_gen.c")``.

    Raises
    ------
    ValueError
        For a ``folder`` that is not a folder, a ``name``, ``prefix`` or ``symbol_prefix`` that
        is not a C identifier, a ``comment`` that would end the C comment, or bad
        ``functions`` (as :func:`work_sizes`).
    """
    folder = Path(folder)
    _check_identifier("name", name)
    if symbol_prefix is not None:
        _check_identifier("symbol_prefix", symbol_prefix)
    if "*/" in comment:
        raise ValueError(f"comment = {comment!r} contains '*/'; allowed: text without it")
    fs = _check_functions(functions)
    sizes = work_sizes(fs, prefix)
    if not folder.is_dir():
        raise ValueError(f"folder = {str(folder)!r} is not an existing folder")
    options: dict[str, bool | str] = {"with_header": True, "with_export": False,
                                     "casadi_real": "double", "casadi_int": "long long int"}
    if symbol_prefix is not None:
        options["prefix"] = symbol_prefix
    cg = ca.CodeGenerator(f"{name}_gen.c", options)
    for f in fs:
        cg.add(f)
    cg.generate(str(folder) + "/")
    if sizes_header:
        lines = [f"/* {comment} */"] + [f"#define {k} {v}" for k, v in sizes.items()]
        (folder / f"{name}_sizes.h").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder / f"{name}_gen.c"
