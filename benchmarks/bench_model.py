"""Benchmark of the mechanics library (issue 2 targets), each figure next to an in-run baseline.

Run: ``python benchmarks/bench_model.py`` (prints a table). ``run()`` returns the rows.
Targets: warm-started coil equilibrium <= 20 us median; >= 1e6 points/s vectorised;
per-parameter-set precomputation <= 50 ms.
"""

from __future__ import annotations

import platform
import statistics
import time

import numpy as np
from scipy.optimize import fsolve

from tcp_muscle.model import coil_equilibrium, coil_equilibrium_batch, presets
from tcp_muscle.model.coil import residual_jacobian
from tcp_muscle.model.section import (
    compute_section_constants,
    rope_thermal_strains,
    section_constants,
)


def _median_us(fn, n: int) -> float:
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fn()
        samples.append((time.perf_counter_ns() - t0) / 1e3)
    return statistics.median(samples)


def run(quick: bool = False) -> list[dict]:
    """Measure and return rows {name, value, unit, target, baseline, baseline_value, ratio}."""
    p = presets.paper_3x3()
    c = section_constants(p)
    rows = []
    # 1. one warm-started isotonic solve (temperature moving as in a simulation)
    state = coil_equilibrium(p, 350.0, 0.981)
    temps = 350.0 + 0.01 * np.sin(np.arange(20000))
    it = iter(temps)

    def warm():
        nonlocal state
        state = coil_equilibrium(p, float(next(it)), 0.981, guess=state)

    n = 2000 if quick else 10000
    t_lib = _median_us(warm, n)

    def baseline():
        T = 350.0
        eth, tth, e2 = rope_thermal_strains(c, T)
        fsolve(lambda x: residual_jacobian(c, x[0], x[1], x[2], 0.981, eth, tth, e2)[0],
               state.x, xtol=1e-13)

    t_base = _median_us(baseline, n // 10)
    rows.append(dict(name="coil equilibrium, warm start (median)", value=t_lib, unit="us",
                     target="<= 20", baseline="scipy fsolve, same residual, warm",
                     baseline_value=t_base, ratio=t_base / t_lib))
    # 2. vectorised sweep
    N = 200_000 if quick else 1_000_000
    rng = np.random.default_rng(0)
    T = rng.uniform(300.0, 390.0, N)
    F = rng.uniform(0.0, 1.0, N)
    coil_equilibrium_batch(p, T[:1000], F[:1000])
    t0 = time.perf_counter()
    coil_equilibrium_batch(p, T, F)
    rate = N / (time.perf_counter() - t0)
    m = 2000
    t0 = time.perf_counter()
    for i in range(m):
        coil_equilibrium(p, float(T[i]), float(F[i]))
    rate_loop = m / (time.perf_counter() - t0)
    rows.append(dict(name="vectorised isotonic sweep", value=rate, unit="points/s",
                     target=">= 1e6", baseline="loop of cold scalar solves",
                     baseline_value=rate_loop, ratio=rate / rate_loop))
    # 3. per-parameter-set precomputation
    samples = []
    for k in range(5 if quick else 20):
        q = presets.paper_3x3(coil_radius=1.3e-3 + 1e-6 * k)
        t0 = time.perf_counter()
        compute_section_constants(q)
        samples.append((time.perf_counter() - t0) * 1e3)
    t_pre = statistics.median(samples)
    t_one = _median_us(lambda: coil_equilibrium(p, 350.0, 0.981), 500) / 1e3
    rows.append(dict(name="per-parameter-set precomputation (median)", value=t_pre, unit="ms",
                     target="<= 50", baseline="one cold coil solve",
                     baseline_value=t_one, ratio=t_pre / t_one))
    return rows


def machine() -> str:
    import os

    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, " \
           f"Python {platform.python_version()}, NumPy {np.__version__}"


def print_table(rows: list[dict]) -> None:
    print(f"machine: {machine()}")
    head = f"{'figure':44s} {'value':>12s} {'unit':9s} {'target':8s} {'baseline':36s} " \
           f"{'baseline':>12s} {'ratio':>8s}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['name']:44s} {r['value']:12.4g} {r['unit']:9s} {r['target']:8s} "
              f"{r['baseline']:36s} {r['baseline_value']:12.4g} {r['ratio']:8.3g}")


if __name__ == "__main__":
    import sys

    print_table(run(quick="--quick" in sys.argv))
