"""The one writer of C from CasADi Functions (``tcp_muscle.fmu_build.casadi_c``): the sizes header
holds the largest work sizes of the Functions (each from a different Function here, so a
writer that looked at one of them would fail), never 0; the files it writes compile and give
CasADi's own numbers when called with buffers of those sizes; bad arguments are refused before
anything is written, naming the argument."""

from __future__ import annotations

import ctypes
import re

import casadi as ca
import numpy as np
import pytest

from tcp_muscle.fmu_build.casadi_c import generate_c, work_sizes
from tcp_muscle.fmu_build.host_library import load_host_library

KINDS = ("sz_w", "sz_iw", "sz_arg", "sz_res")


def _defines(text: str) -> dict[str, int]:
    return {m[1]: int(m[2]) for m in re.finditer(r"^#define (\w+) (\d+)$", text, re.M)}


def _functions() -> list[ca.Function]:
    """Three Functions whose work sizes peak in different ones: ``wide`` has the most
    inputs, ``deep`` the largest work vector (many intermediate values), ``many`` the most
    outputs."""
    a, b, c, d = (ca.SX.sym(n) for n in "abcd")
    x = ca.SX.sym("x", 4)
    wide = ca.Function("wide", [a, b, c, d], [a * b + c * d])
    acc = x
    for k in range(6):
        acc = ca.sin(acc * (k + 1)) + ca.mtimes(acc.T, acc)
    deep = ca.Function("deep", [x], [ca.sum1(acc)])
    many = ca.Function("many", [a], [a, 2 * a, 3 * a, 4 * a, 5 * a, 6 * a])
    return [wide, deep, many]


def test_sizes_header_holds_each_largest_work_size(tmp_path):
    fs = _functions()
    expect = {k: max(getattr(f, k)() for f in fs) for k in KINDS}
    # each maximum is another Function's: the header cannot be right by reading one of them
    argmax = {k: max(range(len(fs)), key=lambda i, k=k: getattr(fs[i], k)()) for k in KINDS}
    assert len({argmax["sz_w"], argmax["sz_arg"], argmax["sz_res"]}) == 3

    out = generate_c(fs, tmp_path, "demo", "DEMO")
    assert out == tmp_path / "demo_gen.c" and out.is_file()
    assert (tmp_path / "demo_gen.h").is_file()
    header = (tmp_path / "demo_sizes.h").read_text(encoding="utf-8")
    assert header.startswith("/* generated: the work sizes of the generated functions */\n")
    got = _defines(header)
    assert got == {f"DEMO_{k.upper()}": max(v, 1) for k, v in expect.items()}
    assert list(got) == ["DEMO_SZ_W", "DEMO_SZ_IW", "DEMO_SZ_ARG", "DEMO_SZ_RES"]
    assert work_sizes(fs, "DEMO") == got


def test_zero_work_size_gives_one(tmp_path):
    # no inputs (sz_arg 0), a constant (no integer work): a C array cannot have length 0
    f = ca.Function("konst", [], [ca.DM(2.5)])
    assert f.sz_arg() == 0 and f.sz_iw() == 0
    generate_c([f], tmp_path, "k", "K", comment="a comment of the caller's")
    text = (tmp_path / "k_sizes.h").read_text(encoding="utf-8")
    assert text.splitlines()[0] == "/* a comment of the caller's */"
    got = _defines(text)
    assert got["K_SZ_ARG"] == 1 and got["K_SZ_IW"] == 1
    assert got["K_SZ_RES"] == f.sz_res() >= 1


def test_no_sizes_header_and_symbol_prefix(tmp_path):
    fs = _functions()
    generate_c(fs, tmp_path, "pre", "PRE", symbol_prefix="pre_", sizes_header=False)
    assert not (tmp_path / "pre_sizes.h").exists()
    h = (tmp_path / "pre_gen.h").read_text(encoding="utf-8")
    # CasADi's own exported helpers carry the prefix (two generated files link together)
    assert "pre__casadi_version" in h and "pre_gen_casadi_version" not in h
    plain = tmp_path / "plain"
    plain.mkdir()
    generate_c(fs, plain, "pre", "PRE")
    assert "pre_gen_casadi_version" in (plain / "pre_gen.h").read_text(encoding="utf-8")


DRIVER = r"""
#include "demo_gen.h"
#include "demo_sizes.h"
/* one static buffer of each kind for every Function, as the project's C cores use them */
static const casadi_real *arg[DEMO_SZ_ARG];
static casadi_real *res[DEMO_SZ_RES];
static casadi_int iw[DEMO_SZ_IW];
static casadi_real w[DEMO_SZ_W];

int call_wide(const double *in, double *out) {
    for (int i = 0; i < 4; i++) arg[i] = in + i;
    res[0] = out;
    return wide(arg, res, iw, w, 0);
}
int call_deep(const double *in, double *out) {
    arg[0] = in; res[0] = out;
    return deep(arg, res, iw, w, 0);
}
int call_many(const double *in, double *out) {
    arg[0] = in;
    for (int i = 0; i < 6; i++) res[i] = out + i;
    return many(arg, res, iw, w, 0);
}
"""


def test_generated_c_compiles_and_matches_casadi(tmp_path):
    fs = _functions()
    src = tmp_path / "src"
    src.mkdir()
    generate_c(fs, src, "demo", "DEMO")
    (src / "demo_driver.c").write_text(DRIVER, encoding="utf-8")
    lib = load_host_library("casadi_c_demo", [src / "demo_gen.c", src / "demo_driver.c"],
                            [src], cache_dir=tmp_path / "cache")
    dp = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(7)
    for f, n_in, n_out in zip(fs, (4, 4, 1), (1, 1, 6), strict=True):
        call = getattr(lib, f"call_{f.name()}")
        call.argtypes, call.restype = [dp, dp], ctypes.c_int
        for _ in range(5):
            x = rng.uniform(-1.0, 1.0, n_in)
            out = np.full(n_out, np.nan)
            assert call(x.ctypes.data_as(dp), out.ctypes.data_as(dp)) == 0
            ref = f(*x) if f.name() == "wide" else f(x if n_in > 1 else x[0])
            ref = np.concatenate([np.ravel(np.asarray(r, dtype=float))
                                  for r in (ref if isinstance(ref, tuple) else (ref,))])
            np.testing.assert_allclose(out, ref, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(functions=[]), "functions = []"),
    (dict(functions=[1.0]), "functions[0] = 1.0 is a float"),
    (dict(functions="dup"), "functions[1] is named 'wide' like an earlier one"),
    (dict(name="1demo"), "name = '1demo' is not a C identifier"),
    (dict(name="de mo"), "name = 'de mo'"),
    (dict(prefix="DE-MO"), "prefix = 'DE-MO' is not a C identifier"),
    (dict(symbol_prefix="a.b"), "symbol_prefix = 'a.b'"),
    (dict(comment="ends */ early"), "comment = 'ends */ early' contains '*/'"),
    (dict(folder="missing"), "is not an existing folder"),
])
def test_bad_arguments_are_refused_before_writing(tmp_path, kwargs, needle):
    fs = _functions()
    if kwargs.get("functions") == "dup":
        kwargs = dict(functions=[fs[0], fs[0]])
    args = dict(functions=fs, folder=tmp_path, name="demo", prefix="DEMO") | kwargs
    if args["folder"] == "missing":
        args["folder"] = tmp_path / "missing"
    with pytest.raises(ValueError) as err:
        generate_c(args.pop("functions"), args.pop("folder"), args.pop("name"),
                   args.pop("prefix"), **args)
    assert needle in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_work_sizes_refuses_a_bad_prefix():
    with pytest.raises(ValueError, match="prefix = '' is not a C identifier"):
        work_sizes(_functions(), "")
