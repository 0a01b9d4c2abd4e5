"""Benchmark of the Python-backed tcp-muscle FMU against a trivial one-state FMU.

fmpy Model-Exchange simulation (CVode) of 1000 s with output every 0.1 s (10 001 output points,
all outputs recorded): wall time of the Python-backed FMU and of a trivial FMU with the same
variables (same names, types, causalities, value references; the same linear thermal ODE
der(T) = (P_heat - G (T - T_amb)) / C, so CVode takes the same steps; constant outputs), both
built in this run with the same FMI layer (the trivial one is the native FMU with the model
core ``native_trivial_model.c``: what is left is the cost of the interface). Also the per-call
costs through fmpy's low-level API.

Run ``python benchmarks/bench_fmu.py``; ``run()`` returns the rows as dicts.
"""

from __future__ import annotations

import ctypes
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def build_trivial(dest: Path) -> Path:
    """The trivial FMU: the FMI layer over ``native_trivial_model.c`` (the variables and the
    thermal ODE of :func:`tcp_muscle.model.presets.paper_3x3`, constant outputs)."""
    from tcp_muscle.fmu_build.core_build import build_native_fmu

    return build_native_fmu(dest / "trivial" / "TCPMuscle.fmu",
                            model_source=Path(__file__).resolve().parent / "native_trivial_model.c")


def heating_signal():
    """P_heat = 1.5 (1 + sin(2 pi t / 60 s)) W, sampled every second (fmpy interpolates)."""
    import numpy as np

    t = np.arange(0.0, 1001.0, 1.0)
    sig = np.zeros(t.size, dtype=[("time", float), ("P_heat", float), ("F_load", float),
                                  ("T_amb", float)])
    sig["time"], sig["P_heat"] = t, 1.5 * (1.0 + np.sin(2.0 * np.pi * t / 60.0))
    sig["F_load"], sig["T_amb"] = 0.981, 298.15
    return sig


def simulate(fmu: Path, repeats: int, scenario: str = "heating") -> list[float]:
    from fmpy import simulate_fmu

    sig = heating_signal() if scenario == "heating" else None
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        res = simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=1000.0,
                           output_interval=0.1, input=sig)
        times.append(time.perf_counter() - t)
        assert len(res) >= 10001, len(res)
    return times


def per_call(fmu: Path, n: int = 3000) -> dict[str, float]:
    """Median microseconds of the ME cycle pieces through fmpy's low-level API."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model

    md = read_model_description(str(fmu))
    d = extract(str(fmu))
    f = FMU3Model(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName="bench")
    f.instantiate()
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.enterContinuousTimeMode()
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    x = (ctypes.c_double * 1)()
    dx = (ctypes.c_double * 1)()
    rhs, cyc_out = [], []
    for i in range(n):
        T = 300.0 + 50.0 * (i % 100) / 100.0 + 1e-3 * i / n   # a new T on every call
        x[0] = T
        t0 = time.perf_counter()
        f.setTime(0.1 * i)
        f.setContinuousStates(x, 1)
        f.getContinuousStateDerivatives(dx, 1)
        t1 = time.perf_counter()
        f.getFloat64(outs)
        t2 = time.perf_counter()
        rhs.append(t1 - t0)
        cyc_out.append(t2 - t0)
    f.terminate()
    f.freeInstance()
    return dict(rhs_us=1e6 * statistics.median(rhs),
                cycle_outputs_us=1e6 * statistics.median(cyc_out))


def run(repeats: int = 3) -> list[dict]:
    """Build both FMUs, time them; one row per FMU plus the ratio row."""
    from tcp_muscle.fmu_build.build import build_fmu
    from tcp_muscle.fmu_build.variables import variable_table
    from tcp_muscle.model import presets

    with tempfile.TemporaryDirectory(prefix="tcpm_bench_") as tmp:
        td = Path(tmp)
        ours = build_fmu(td / "TCPMuscle.fmu")
        table = variable_table(presets.paper_3x3())
        trivial = build_trivial(td)
        calls = {"trivial": per_call(trivial), "tcp-muscle": per_call(ours)}
        rows: list[dict[str, Any]] = []
        for scenario in ("heating", "idle"):
            pair: list[dict[str, Any]] = []
            for name, fmu in (("trivial", trivial), ("tcp-muscle", ours)):
                simulate(fmu, 1, scenario)                 # warm-up (imports, caches)
                times = simulate(fmu, repeats, scenario)
                pair.append(dict(scenario=scenario, fmu=name, variables=len(table),
                                 wall_s=min(times), wall_median_s=statistics.median(times),
                                 per_output_point_us=1e6 * min(times) / 10001, **calls[name]))
            a, b = pair
            ratio = {k: b[k] / a[k] for k in ("wall_s", "wall_median_s", "per_output_point_us",
                                               "rhs_us", "cycle_outputs_us")}
            rows += pair + [dict(scenario=scenario, fmu="ratio", variables=len(table), **ratio)]
    return rows


def main() -> int:
    rows = run()
    head = ("scenario", "fmu", "variables", "wall_s", "wall_median_s", "per_output_point_us",
            "rhs_us", "cycle_outputs_us")
    print("fmpy ME (CVode), 1000 s, output every 0.1 s (10 001 points, all outputs recorded);")
    print("heating: P_heat = 1.5 (1 + sin(2 pi t/60 s)) W input (T changes at every point);")
    print("idle: no input (T stays at T_amb); rhs_us / cycle_outputs_us: low-level call costs")
    print(" | ".join(f"{h:>10}" if i < 3 else f"{h:>19}" for i, h in enumerate(head)))
    for r in rows:
        cells = [f"{r['scenario']:>10}", f"{r['fmu']:>10}", f"{r['variables']:>10d}"]
        cells += [f"{r[k]:>19.4g}" for k in head[3:]]
        print(" | ".join(cells))
    ratio = max(r["wall_s"] for r in rows if r["fmu"] == "ratio")
    print(f"worst ratio (min wall time) = {ratio:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
