"""Benchmark: a campaign's scaling with the number of workers, and its scheduling overhead.

Run: ``python benchmarks/bench_campaign.py [--quick]``; ``run()`` returns the rows for
``tcp-muscle bench``. The campaign ``benchmarks/campaigns/speedup.toml`` (40 MPC runs against
perturbed FMU plants) runs on a local cluster of 1 worker, then of 2, in this one benchmark
run, each into a fresh folder. Timed from the first submission to the last stored result
(cluster start-up excluded; each worker's first run includes its imports).

Targets: 2 workers at least 1.7x faster than 1; the scheduling overhead per run (the worker's
time not spent inside a run, per run, on 1 worker: ``(elapsed - sum of run times) / runs``) at
most 2 % of a run's mean time. The same idle time on 2 workers (which also holds the tail,
one worker idle while the other finishes) is reported beside it. The speed-up needs two free
cores: on a machine shared with other jobs (load average above the core count) it is not
comparable with the target.

The client: the same campaign code path with the simulation replaced by a stub that returns a
fixed row (:func:`stub_run`), at N = 1e3 and 1e4 runs on one worker of a cluster started
beforehand. Its overhead per result is the client's time handling the results (storing the
batches, ranking the worst runs, the progress bar) per result; targets: <= 2 ms at N = 1e4,
and the ratio of the per-result cost at 1e4 to that at 1e3 <= 1.2 (it must not grow with N).
Then the 1e4 campaign interrupted 100 runs before its end and run again: the time from
reading the spec to the first submission (the spec, the store's index of 9,900 rows,
connecting to the scheduler) <= 5 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

SPEC = Path(__file__).resolve().parent / "campaigns" / "speedup.toml"

STUB_SPEC = """
[campaign]
name = "stub"
worst = 3

[plant]
kind = "library"
nominal = false

[plant.monte_carlo]
samples = {n}
seed = 1
h_conv = {{ dist = "lognormal", sigma = 0.2 }}

[[controller]]
name = "pid"
type = "pid"

[[scenario]]
name = "step"
duration = 2.0
"""

#: the fixed metrics of a stub run
STUB_METRICS = {"status": "ok", "error": "", "plant_error_limit": "", "rmse": 0.01,
                "rmse_bound": None, "rmse_over_bound": None, "max_abs_error_settled": 0.02,
                "max_hold_offset": 0.001, "max_temperature": 380.0, "T_max": 393.15,
                "P_max": 3.0, "temperature_margin": -13.15, "limit_violations": 0,
                "energy_J": 10.0, "solve_p50_ms": 1.0, "solve_p95_ms": 2.0, "solve_max_ms": 3.0,
                "wall_s": 0.0}


def stub_run(settings: dict, fmu=None, trace: bool = False) -> dict:
    """A campaign task that returns a fixed row and a fixed 11-sample trace (no simulation)."""
    import numpy as np

    from tcp_muscle.experiments.loop import ARRAYS

    t = np.arange(11) * 0.2
    tr = {k: (t if k == "time" else np.full(11, 0.01)) for k in ARRAYS if k != "V"}
    return {"metrics": dict(STUB_METRICS), "trace": tr if trace else None}


class _Stop(Exception):
    pass


def measure_client(sizes: tuple[int, ...] = (1000, 10000), resume_tail: int = 100) -> dict:
    """Per N: the client's handling time per result [s] and the elapsed time per result [s];
    and the resume of the largest campaign interrupted ``resume_tail`` runs before its end:
    the time from the call to the first submission [s]."""
    import logging

    from distributed import LocalCluster

    from tcp_muscle.experiments.campaign import load_spec, run_campaign

    out: dict = {"sizes": {}}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster, \
            tempfile.TemporaryDirectory() as tmp:
        addr = cluster.scheduler_address
        for n in sizes:
            d = Path(tmp) / f"n{n}"
            d.mkdir()
            (d / "stub.toml").write_text(STUB_SPEC.format(n=n))
            spec = load_spec(d / "stub.toml")
            res = run_campaign(spec, d / "out", scheduler=addr, progress=False, task=stub_run)
            out["sizes"][n] = dict(runs=res.ran, client_per_result_s=res.client_s / res.ran,
                                   elapsed_per_result_s=res.elapsed_s / res.ran)
        n = max(sizes)
        spec = load_spec(Path(tmp) / f"n{n}" / "stub.toml")
        d = Path(tmp) / "resume"
        count = [0]

        def stop(row, client):
            count[0] += 1
            if count[0] == n - resume_tail:
                raise _Stop

        try:
            run_campaign(spec, d, scheduler=addr, progress=False, task=stub_run,
                         on_result=stop)
        except _Stop:
            pass
        t = time.perf_counter()
        spec = load_spec(Path(tmp) / f"n{n}" / "stub.toml")       # as the command does
        load_s = time.perf_counter() - t
        res = run_campaign(spec, d, scheduler=addr, progress=False, task=stub_run)
        out["resume"] = dict(stored=res.skipped, ran=res.ran, load_spec_s=load_s,
                             first_submit_s=load_s + res.first_submit_s)
    return out


def client_rows(m: dict) -> list[dict]:
    """The ``tcp-muscle bench`` rows of :func:`measure_client`'s result."""
    sizes = sorted(m["sizes"])
    small, big = m["sizes"][sizes[0]], m["sizes"][sizes[-1]]
    ratio = big["client_per_result_s"] / small["client_per_result_s"]
    return [
        dict(name=f"campaign client overhead per result (stub run), N = {sizes[-1]}",
             value=1e3 * big["client_per_result_s"], unit="ms", target="<= 2",
             baseline=f"N = {sizes[0]}", baseline_value=1e3 * small["client_per_result_s"],
             ratio=ratio),
        dict(name=f"campaign client per-result cost, N = {sizes[-1]} / N = {sizes[0]}",
             value=ratio, unit="x", target="<= 1.2", baseline="elapsed per result [ms]",
             baseline_value=1e3 * big["elapsed_per_result_s"], ratio=None),
        dict(name=f"campaign resume of a {m['resume']['stored']}-row store: first submission",
             value=m["resume"]["first_submit_s"], unit="s", target="<= 5",
             baseline="runs left", baseline_value=m["resume"]["ran"], ratio=None),
    ]


def _quick(data: dict) -> dict:
    data["plant"]["monte_carlo"]["samples"] = 8
    data["scenario"][0]["duration"] = 10.0
    return data


def measure(quick: bool = False, workers: tuple[int, ...] = (1, 2)) -> dict[int, dict]:
    """Per worker count: elapsed [s], summed run time [s], runs, and the overhead per run."""
    from tcp_muscle.experiments.campaign import load_spec, run_campaign

    spec = load_spec(SPEC, _quick if quick else None)
    out = {}
    for n in workers:
        with tempfile.TemporaryDirectory() as tmp:
            res = run_campaign(spec, Path(tmp), workers=n, progress=True)
            # the rows are read from the folder: before it is removed
            walls = [float(r["wall_s"]) for r in res.rows.values() if r["wall_s"] is not None]
        busy = sum(walls)
        out[n] = dict(workers=res.workers, elapsed_s=res.elapsed_s, busy_s=busy,
                      runs=len(walls), mean_run_s=busy / len(walls),
                      overhead_per_run_s=(res.workers * res.elapsed_s - busy) / len(walls),
                      failed=res.failed)
    return out


def rows_from(m: dict[int, dict]) -> list[dict]:
    """The ``tcp-muscle bench`` rows of :func:`measure`'s result."""
    one, two = m[1], m[2]
    n = one["runs"]
    rows = [dict(name=f"campaign of {n} runs: 2 workers vs 1, speed-up",
                 value=one["elapsed_s"] / two["elapsed_s"], unit="x", target=">= 1.7",
                 baseline="1 worker, same campaign", baseline_value=one["elapsed_s"],
                 ratio=one["elapsed_s"] / two["elapsed_s"])]
    # on 1 worker the idle time is the scheduling alone; on 2 it also holds the tail (one
    # worker idle while the other finishes the last run), reported without a target
    for r, label, target in ((one, "scheduling overhead per run, 1 worker", "<= 2"),
                             (two, "idle time per run, 2 workers (incl. the tail)", "")):
        pct = 100 * r["overhead_per_run_s"] / r["mean_run_s"]
        rows.append(dict(name=f"campaign {label}", value=pct, unit="% of run",
                         target=target, baseline="mean run time [s]",
                         baseline_value=r["mean_run_s"], ratio=None))
    return rows


def run(quick: bool = False) -> list[dict]:
    """Rows for ``tcp-muscle bench``."""
    sizes = (300, 3000) if quick else (1000, 10000)
    return rows_from(measure(quick)) + client_rows(measure_client(sizes))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 runs of 10 s")
    ap.add_argument("--client", action="store_true",
                    help="only the client's overhead with a stub run (N = 1e3, 1e4)")
    args = ap.parse_args(argv)
    if args.client:
        c = measure_client()
        for n, r in c["sizes"].items():
            print(f"N = {n}: client {1e3 * r['client_per_result_s']:.3f} ms per result, "
                  f"elapsed {1e3 * r['elapsed_per_result_s']:.3f} ms per result")
        print(f"resume of {c['resume']['stored']} rows: first submission after "
              f"{c['resume']['first_submit_s']:.2f} s (of which reading the spec "
              f"{c['resume']['load_spec_s']:.2f} s)")
        for r in client_rows(c):
            print(f"{r['name']:64s} {r['value']:10.4g} {r['unit']:4s} target {r['target']}")
        return 0
    m = measure(args.quick)
    for n, r in m.items():
        print(f"{n} worker(s): elapsed {r['elapsed_s']:.1f} s, runs {r['busy_s']:.1f} s "
              f"({r['runs']} runs, mean {r['mean_run_s']:.2f} s), overhead per run "
              f"{1e3 * r['overhead_per_run_s']:.1f} ms")
    for r in rows_from(m):
        print(f"{r['name']:48s} {r['value']:10.4g} {r['unit']:9s} target {r['target']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
