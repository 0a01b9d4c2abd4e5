"""Benchmark of the MPC's solve in C (``MPC(..., solver="c")``) against the Python solve.

Run: ``python benchmarks/bench_mpc_c.py [--quick]`` (prints a table); ``run()`` returns the rows
for ``tcp-muscle bench``. The standard scenario (``tcp-muscle track --controller mpc``: muscle
FMU plant, seed 0, 240 s) runs once with the Python solve (``solver="gn"``, qpOASES) and every
``MPC.solve`` call's inputs are recorded; then, in the same run, fresh MPCs replay them:
``gn`` (qpOASES), ``gn`` with ``qp="daqp"`` (the DAQP binding) and ``c`` (the C core through
ctypes), each timed per solve, and a C driver (``benchmarks/mpc_replay.c``) times the bare
``tcpm_mpc_solve`` over the same inputs. Each replay carries its own plan, path and active sets
from sample to sample as in the loop; the commands are compared with the Python solve's.

Targets: solver "c" p50 <= 0.5 ms from Python; commands within 1e-7 W of "gn" on the same
inputs.
"""

from __future__ import annotations

import argparse
import ctypes
import time
from pathlib import Path

import numpy as np


def record_standard(duration: float | None = None) -> list[tuple[tuple, dict]]:
    """The standard scenario under the Python MPC; the (args, kwargs) of every solve."""
    from tcp_muscle.controllers import mpc as mpc_mod
    from tcp_muscle.experiments.loop import run_tracking

    calls: list[tuple[tuple, dict]] = []
    orig = mpc_mod.MPC.solve

    def solve(self, *a, **k):
        calls.append((tuple(np.array(v, copy=True) if isinstance(v, np.ndarray) else v
                            for v in a),
                      {n: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
                       for n, v in k.items()}))
        return orig(self, *a, **k)

    mpc_mod.MPC.solve = solve          # type: ignore[method-assign]
    try:
        s = run_tracking("mpc", "standard", png=False, duration=duration, solver="gn")
    finally:
        mpc_mod.MPC.solve = orig       # type: ignore[method-assign]
    if s["status"] != "ok":
        raise RuntimeError(f"the standard run stopped: {s['error']}")
    return calls


def replay(calls, **mpc_kw) -> tuple[np.ndarray, np.ndarray]:
    """Solve times [s] and commands [W] of a fresh MPC (``mpc_kw``) over ``calls``."""
    from tcp_muscle.controllers.mpc import MPC
    from tcp_muscle.model import presets

    m = MPC(presets.paper_3x3(), **mpc_kw)
    m.reset()
    t, P = np.empty(len(calls)), np.empty(len(calls))
    for i, (a, k) in enumerate(calls):
        t0 = time.perf_counter()
        r = m.solve(*a, **k)
        t[i] = time.perf_counter() - t0
        P[i] = r.power
    return t, P


def c_driver(calls, passes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The bare C solve times [s] (``passes`` passes over ``calls``) and the commands [W]."""
    from tcp_muscle.controllers.mpc import MPC
    from tcp_muscle.controllers.mpc_codegen import load_core_library, tuning_struct
    from tcp_muscle.model import presets

    m = MPC(presets.paper_3x3())
    lib = load_core_library(m, extra=[Path(__file__).with_name("mpc_replay.c")])
    stride = lib.tcpm_mpc_replay_stride()
    rows = []
    for a, k in calls:
        z0 = np.broadcast_to(np.asarray(a[0], dtype=float), (m.nz,))
        Pu = k.get("P_upper")
        rows.append(np.concatenate([z0, [a[1]], np.asarray(a[2], dtype=float),
                                    [a[3], a[4] if a[4] is not None else m.s.T_amb,
                                     k.get("d", 0.0)],
                                    np.broadcast_to(k["T_limit"], (m.N,)),
                                    [0.0 if Pu is None else 1.0],
                                    np.zeros(m.N) if Pu is None else
                                    np.broadcast_to(Pu, (m.N,))]))
    inp = np.ascontiguousarray(np.array(rows))
    assert inp.shape[1] == stride
    n = len(calls)
    times = np.zeros(n * passes)
    power = np.zeros(n)
    dp = ctypes.POINTER(ctypes.c_double)
    lib.tcpm_mpc_replay.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, dp, dp, dp]
    tun = tuning_struct(m)
    if lib.tcpm_mpc_replay(n, passes, ctypes.byref(tun), inp.ctypes.data_as(dp),
                           times.ctypes.data_as(dp),
                           power.ctypes.data_as(dp)) != 0:
        raise RuntimeError("tcpm_mpc_work_init failed")
    return times * 1e-9, power


def construction_times() -> tuple[float, float]:
    """Seconds to construct ``MPC(solver="c")`` and ``MPC(solver="gn")`` of the standard model
    with settings no earlier MPC had (P_max, T_amb, w_du): the C core's host library is the
    model's (its tuning is run-time data), so nothing is compiled once it is cached."""
    from tcp_muscle.controllers.mpc import MPC
    from tcp_muscle.model import presets

    p = presets.paper_3x3()
    MPC(p, solver="c")                      # the model's library built (or cached)
    t0 = time.perf_counter()
    MPC(p, solver="c", P_max=0.4321, T_amb=301.7, w_du=3.3e-3)
    t_c = time.perf_counter() - t0
    t0 = time.perf_counter()
    MPC(p, solver="gn", P_max=0.4321, T_amb=301.7, w_du=3.3e-3)
    return t_c, time.perf_counter() - t0


def run(quick: bool = False) -> list[dict]:
    """Rows in the format of ``tcp-muscle bench``."""
    t_build, t_gn_build = construction_times()
    calls = record_standard(100.0 if quick else None)
    t_gn, P_gn = replay(calls)
    t_gd, P_gd = replay(calls, qp="daqp")
    t_c, P_c = replay(calls, solver="c")
    t_d, P_d = c_driver(calls, 1 if quick else 3)

    def pct(t, q):
        return float(np.percentile(t, q)) * 1e3

    g50, g99 = pct(t_gn, 50), pct(t_gn, 99)
    return [
        dict(name="MPC solve p50, solver c (Python, ctypes)", value=pct(t_c, 50), unit="ms",
             target="<= 0.5", baseline="solver gn (qpOASES) p50, same inputs",
             baseline_value=g50, ratio=g50 / pct(t_c, 50)),
        dict(name="MPC solve p99, solver c (Python, ctypes)", value=pct(t_c, 99), unit="ms",
             target="", baseline="solver gn (qpOASES) p99", baseline_value=g99,
             ratio=g99 / pct(t_c, 99)),
        dict(name="MPC solve p50, solver gn, qp daqp (Python)", value=pct(t_gd, 50),
             unit="ms", target="", baseline="solver gn (qpOASES) p50", baseline_value=g50,
             ratio=g50 / pct(t_gd, 50)),
        dict(name="MPC solve p50, C driver (tcpm_mpc_solve)", value=pct(t_d, 50) * 1e3,
             unit="us", target="", baseline="solver gn (qpOASES) p50 [us]",
             baseline_value=g50 * 1e3, ratio=g50 / pct(t_d, 50)),
        dict(name="MPC solve p99, C driver (tcpm_mpc_solve)", value=pct(t_d, 99) * 1e3,
             unit="us", target="", baseline="solver gn (qpOASES) p99 [us]",
             baseline_value=g99 * 1e3, ratio=g99 / pct(t_d, 99)),
        dict(name="MPC(solver c) build, other P_max/T_amb/w_du", value=t_build,
             unit="s", target="", baseline="MPC(solver gn) build, same settings",
             baseline_value=t_gn_build, ratio=t_gn_build / t_build),
        dict(name="MPC max |command c - gn|, same inputs", value=float(np.max(np.abs(P_c - P_gn))),
             unit="W", target="<= 1e-7", baseline=f"{len(calls)} solves", baseline_value=None,
             ratio=None),
        dict(name="MPC max |command c - gn qp daqp|", value=float(np.max(np.abs(P_c - P_gd))),
             unit="W", target="", baseline="", baseline_value=None, ratio=None),
        dict(name="MPC max |command C driver - c|", value=float(np.max(np.abs(P_d - P_c))),
             unit="W", target="", baseline="", baseline_value=None, ratio=None),
    ]


def main(argv: list[str] | None = None) -> int:
    from tcp_muscle.benchmarks.suite import format_table

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the first 100 s, one C pass")
    args = ap.parse_args(argv)
    print(format_table(run(quick=args.quick)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
