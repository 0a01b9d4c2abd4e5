"""Benchmark of ``identify`` on the data a lab records, made by an integrator of its own
(``scipy.integrate.solve_ivp``, LSODA, on the one-node ODE written here, the switches exact):
clean white noise and AR(1) sensor noise (rho 0.9) over 20 seeds (1-sigma and 2-sigma coverage
of the moved parameters, runs without a misfit warning), 0.5 % outliers at 30 sigma (least
squares and the Huber loss), a relay switching at random instants between the samples (zoh and
switch-unknown), a 12-sample log through the command line, and the structure search (``auto``)
on 3 x 300 s at 0.1 s of data that fit (the model's own structure) and of data no structure
fits (sensor offsets not fitted; heat loss rising 1 %/K).

Run: ``nice python benchmarks/bench_identify_lab.py [--quick]`` (prints a table; ``--quick``: 4
seeds instead of 20, no structure search). ``run()`` returns the rows.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

from tcp_muscle.identification.data import intersample, make_run
from tcp_muscle.identification.identify import identify
from tcp_muscle.identification.structures import compare
from tcp_muscle.model import coil_equilibrium_batch, presets, thermal

START = presets.paper_3x3()
TRUE = START.replace(h_conv=START.h_conv * 1.25, specific_heat=START.specific_heat * 0.8,
                     coil_radius=START.coil_radius * 1.15, thermal_torsion_efficiency=0.75)
MOVED = ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency")
T_AMB = 298.15
SHORT = [(0.3, [(5.0, 2.5), (60.0, 0.0)]), (0.6, [(5.0, 1.5), (50.0, 3.0), (90.0, 0.5)]),
         (1.0, [(5.0, 3.0), (70.0, 1.0)])]
LONG = [(0.3, [(10.0, 2.5), (120.0, 0.5), (200.0, 3.0)]),
        (0.6, [(10.0, 1.5), (100.0, 3.0), (180.0, 0.5), (240.0, 2.0)]),
        (1.0, [(10.0, 3.0), (150.0, 1.0)])]


def make_runs(seed=0, dt=0.2, duration=120.0, schedules=SHORT, rho=0.0, relay=False,
              rising=0.0, offsets=(0.0, 0.0)):
    """Noisy runs (10 um on the length, 0.2 K on T; AR(1) of lag-1 correlation ``rho`` with
    the same marginal sigma) of ``C dT/dt = P - G (1 + rising (T - T_amb)) (T - T_amb)``;
    ``relay``: the power switches every 4 s on average to a random level at random instants
    between the samples, the log holding the power at each sample instant."""
    rng = np.random.default_rng(seed)
    C, G = thermal.heat_capacity(TRUE), thermal.conductance(TRUE)
    t = np.arange(round(duration / dt) + 1) * dt
    runs = []
    for k, (F, steps) in enumerate(schedules, start=1):
        if relay:
            times = np.sort(rng.uniform(0.0, duration, int(duration / 4)))
            steps = list(zip(times, rng.choice([0.0, 1.0, 2.0, 3.0], times.size), strict=True))

        def power(tt, steps=steps):
            return ([w for s, w in steps if tt >= s] or [0.0])[-1]

        edges = sorted({0.0, duration, *(s for s, _ in steps)})
        x, T = [T_AMB], np.empty(t.size)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            P, m = power(0.5 * (a + b)), (t >= a) & (t <= b)
            sol = solve_ivp(lambda _, y, P=P: [(P - G * (1 + rising * (y[0] - T_AMB))
                                                * (y[0] - T_AMB)) / C], (a, b), x,
                            method="LSODA", rtol=1e-10, atol=1e-10, dense_output=True)
            if m.any():
                T[m] = sol.sol(t[m])[0]
            x = [sol.y[0, -1]]
        L = coil_equilibrium_batch(TRUE, T, np.full(t.size, F)).length

        def noise(sigma):
            a = rng.normal(0.0, sigma * np.sqrt(1.0 - rho**2), t.size)
            e = np.empty(t.size)
            e[0] = rng.normal(0.0, sigma)
            for i in range(1, t.size):
                e[i] = rho * e[i - 1] + a[i]
            return e

        P = np.array([power(s) for s in t])
        runs.append(make_run(f"run{k}", t, P, L + offsets[0] + noise(1e-5),
                             np.full(t.size, F), np.full(t.size, T_AMB),
                             T + offsets[1] + noise(0.2)))
    return runs


def z_scores(ident) -> np.ndarray:
    f = ident.fit
    return np.array([(f.value(n) - getattr(TRUE, n)) / f.stderr(n) for n in MOVED])


def misfit_free(ident) -> bool:
    return not any(w.kind == "misfit" for w in ident.warnings)


def _coverage(seeds, **kw):
    zs, free = [], 0
    for s in seeds:
        ident = identify(make_runs(seed=s, **kw), START)
        zs.append(z_scores(ident))
        free += misfit_free(ident)
    z = np.abs(np.concatenate(zs))
    return float(np.mean(z <= 1.0)), float(np.mean(z <= 2.0)), free


def _outliers(seed=7):
    rng = np.random.default_rng(seed)
    runs = []
    for r in make_runs(seed=seed):
        n, m = len(r), max(1, round(0.005 * len(r)))
        L, T = r.length.copy(), r.T.copy()
        L[rng.choice(n, m, replace=False)] += 30e-5 * rng.choice([-1, 1], m)
        T[rng.choice(n, m, replace=False)] += 6.0 * rng.choice([-1, 1], m)
        runs.append(make_run(r.name, r.time, r.P_heat, L, r.F_load, r.T_amb, T))
    plain = identify(runs, START)
    robust = identify(runs, START, loss="huber")
    named = sum(w.kind == "outlier" and " sample(s) " in w.message for w in plain.warnings)
    return named, float(np.max(np.abs(z_scores(plain)))), float(np.max(np.abs(z_scores(robust))))


def _twelve_samples() -> int:
    """Exit code of ``tcp-muscle identify`` (a subprocess) on a 12-sample log whose linear
    model at the operating point fails."""
    import subprocess
    import tempfile
    from pathlib import Path

    from tcp_muscle.identification.data import write_run

    r = make_runs(dt=1.0, duration=11.0, schedules=[(0.6, [(2.0, 2.0)])])[0]
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "short.csv"
        write_run(f, r)
        return subprocess.run([sys.executable, "-m", "tcp_muscle.cli", "identify", "--data",
                               str(f), "--operating-point", "40", "0.6"],
                              capture_output=True, text=True).returncode


def run(quick: bool = False) -> list[dict]:
    """Measure and return rows {name, value, unit, target, baseline, baseline_value, ratio}."""
    seeds = range(4 if quick else 20)
    c1, c2, free_clean = _coverage(seeds)
    a1, a2, free_ar = _coverage(seeds, rho=0.9)
    n = len(seeds)
    rows = [dict(name="lab: clean, 1-sigma coverage", value=c1, unit="1", target=">= 0.6",
                 baseline=f"{n} seeds x 4 parameters", baseline_value=n, ratio=None),
            dict(name="lab: clean, 2-sigma coverage", value=c2, unit="1", target=">= 0.9",
                 baseline="runs without misfit warning", baseline_value=free_clean, ratio=None),
            dict(name="lab: AR(1) rho 0.9, 1-sigma coverage", value=a1, unit="1", target="",
                 baseline=f"{n} seeds x 4 parameters", baseline_value=n, ratio=None),
            dict(name="lab: AR(1) rho 0.9, 2-sigma coverage", value=a2, unit="1", target=">= 0.9",
                 baseline="clean 2-sigma coverage", baseline_value=c2, ratio=None),
            dict(name="lab: AR(1) rho 0.9, share without misfit", value=free_ar / n, unit="1",
                 target=">= 0.9", baseline="runs without misfit warning",
                 baseline_value=free_ar, ratio=None)]
    named, z_plain, z_huber = _outliers()
    rows += [dict(name="lab: 0.5 % outliers at 30 sigma, warnings", value=named, unit="1",
                  target=">= 6", baseline="outputs with outliers", baseline_value=6,
                  ratio=None),
             dict(name="lab: outliers, worst sigma distance (Huber)", value=z_huber, unit="1",
                  target="<= 2", baseline="least squares", baseline_value=z_plain, ratio=None)]
    relay = make_runs(seed=41, relay=True)
    zoh = identify(relay, START)
    told = identify([intersample(r, "switch-unknown") for r in relay], START)
    rows += [dict(name="lab: relay between samples, zoh misfit warned", value=float(
                  not misfit_free(zoh)), unit="1", target="1", baseline="worst sigma (zoh)",
                  baseline_value=float(np.max(np.abs(z_scores(zoh)))), ratio=None),
             dict(name="lab: relay, worst sigma (switch-unknown)", value=float(
                  np.max(np.abs(z_scores(told)))), unit="1", target="<= 3",
                  baseline="zoh", baseline_value=float(np.max(np.abs(z_scores(zoh)))),
                  ratio=None),
             dict(name="lab: 12 samples, exit code", value=_twelve_samples(), unit="1",
                  target="0", baseline="", baseline_value=0, ratio=None)]
    if not quick:
        kw = dict(dt=0.1, duration=300.0, schedules=LONG)
        for label, extra, target in (
                ("fitting data", {}, "<= 10"),
                ("offsets not fitted", dict(offsets=(2e-4, 2.0)), "<= 30"),
                ("heat loss rising 1 %/K", dict(rising=0.01), "<= 30")):
            runs = make_runs(**kw, **extra)
            t0 = time.perf_counter()
            ident = compare(runs, START)
            wall = time.perf_counter() - t0
            rows.append(dict(name=f"lab: auto, 3 x 300 s at 0.1 s, {label}", value=wall,
                             unit="s", target=target, baseline="misfit warnings",
                             baseline_value=sum(w.kind == "misfit" for w in ident.warnings),
                             ratio=None))
    return rows


def print_table(rows: list[dict]) -> None:
    head = (f"{'figure':52s} {'value':>10s} {'unit':5s} {'target':7s} {'baseline':32s} "
            f"{'value':>10s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['name']:52s} {r['value']:10.4g} {r['unit']:5s} {r['target']:7s} "
              f"{r['baseline']:32s} {r['baseline_value']:10.4g}")


if __name__ == "__main__":
    print_table(run(quick="--quick" in sys.argv))
