"""Every performance figure of the project in one table (run by ``tcp-muscle bench``).

Each benchmark module of this package exposes ``run(quick: bool = False) -> list[dict]``
with rows ``name, value, unit, target, baseline, baseline_value, ratio`` measured in one run
(optionally ``ratio_range``: the interquartile range of a ratio measured in rounds).
The optional do-mpc comparison needs the ``bench`` extra; it is checked before anything runs,
and without it its rows say "not run" and name the extra. Progress goes to stderr.

Each row is judged against its target (:func:`verdict`: pass or FAIL) and marked not
comparable with it when the run was ``--quick`` or the machine's load average rose above
its number of cores while that benchmark ran (:func:`comparable`).
"""

from __future__ import annotations

import importlib
import math
import os
import platform
import re
import sys
import threading
import warnings

BENCHMARKS = ("bench_model", "bench_fmu", "bench_native", "bench_mpc", "bench_mismatch",
              "bench_structural", "bench_identify", "bench_identify_lab", "bench_campaign",
              "bench_controller_fmu", "bench_mpc_c")

#: What a row that could not run says instead of a value.
DOMPC_MISSING = ('not run: do-mpc is not installed; install the `bench` extra '
                 '(pip install -e ".[bench]")')


def dompc_available() -> bool:
    """True when the optional do-mpc (the ``bench`` extra) imports."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc  # noqa: F401
    except ImportError:
        return False
    return True


def _load(name: str):
    return importlib.import_module(f"tcp_muscle.benchmarks.{name}")


def machine() -> dict:
    import os

    import numpy as np

    return dict(processor=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version(), numpy=np.__version__,
                system=f"{platform.system()} {platform.release()}")


def _fmu_rows(rows: list[dict]) -> list[dict]:
    """bench_fmu rows (trivial / tcp-muscle / ratio per scenario) -> common rows."""
    out = []
    for sc in ("heating", "idle"):
        by = {r["fmu"]: r for r in rows if r["scenario"] == sc}
        if "trivial" not in by:
            continue
        t, o = by["trivial"], by["tcp-muscle"]
        out.append(dict(name=f"FMU ME 1000 s, output 0.1 s ({sc})", value=o["wall_s"],
                        unit="s", target="", baseline="trivial 1-state FMU, same vars",
                        baseline_value=t["wall_s"], ratio=o["wall_s"] / t["wall_s"]))
    by = {r["fmu"]: r for r in rows if r["scenario"] == "heating"}
    if "trivial" in by:
        t, o = by["trivial"], by["tcp-muscle"]
        out.append(dict(name="FMU cycle: states + derivative + all outputs",
                        value=o["cycle_outputs_us"], unit="us", target="",
                        baseline="trivial 1-state FMU, same vars",
                        baseline_value=t["cycle_outputs_us"],
                        ratio=o["cycle_outputs_us"] / t["cycle_outputs_us"]))
    return out


def _mpc_rows(rows: list[dict], dompc: bool = True) -> list[dict]:
    """bench_mpc rows (one per controller) -> common rows; ``dompc=False``: do-mpc was not
    run (not installed), and its rows say so."""
    by = {r["name"]: r for r in rows}
    gn, pid = by["mpc-gn"], by["pid"]
    out = [dict(name=f"MPC RMSE, standard scenario ({gn['scenario_s']:g} s)", value=gn["rmse"],
                unit="1", target="<= 0.5 PID", baseline="tuned PID (SIMC), same loop",
                baseline_value=pid["rmse"], ratio=gn["rmse"] / pid["rmse"]),
           *[dict(name=f"RMSE bound: {lbl}", value=by[n]["rmse"], unit="1",
                  target="", baseline="this MPC", baseline_value=gn["rmse"],
                  ratio=gn["rmse"] / by[n]["rmse"])
             for n, lbl in (("bound-causal", "load learnt as it changes"),
                            ("bound-clairvoyant", "load told in advance")) if n in by],
           dict(name="MPC temperature-limit violations", value=gn["limit_violations"],
                unit="samples", target="0", baseline="tuned PID",
                baseline_value=pid["limit_violations"], ratio=None)]
    nat = by.get("mpc-gn-natural")
    if nat:
        base = nat.get("shadow_p50_ms", gn["solve_p50_ms"])
        out.append(dict(name="MPC solve time median, natural heat loss", value=nat["solve_p50_ms"],
                        unit="ms", target="<= 1.5",
                        baseline="linear heat loss, same samples interleaved"
                        if "shadow_p50_ms" in nat else "linear heat loss, same run",
                        baseline_value=base, ratio=nat["solve_p50_ms"] / base))
        out.append(dict(name="MPC temperature-limit violations, natural heat loss",
                        value=nat["limit_violations"], unit="samples", target="0",
                        baseline="", baseline_value=None, ratio=None))
    ref = by.get("do-mpc")
    for key, label, target in (("solve_p50_ms", "median", "<= 2"), ("solve_p95_ms", "p95",
                                                                     "<= 10")):
        out.append(dict(name=f"MPC solve time {label} (Gauss-Newton + qpOASES)", value=gn[key],
                        unit="ms", target=target,
                        baseline="do-mpc, same problem" if ref else
                        "do-mpc: not run" if not dompc else "",
                        baseline_value=ref[key] if ref else None,
                        ratio=ref[key] / gn[key] if ref else None))
    if ref:
        out.append(dict(name="do-mpc RMSE (same problem)", value=ref["rmse"], unit="1",
                        target=">= MPC", baseline="this MPC", baseline_value=gn["rmse"],
                        ratio=ref["rmse"] / gn["rmse"]))
    elif not dompc:
        for name, unit in (("do-mpc solve time median (same problem)", "ms"),
                           ("do-mpc RMSE (same problem)", "1")):
            out.append(dict(name=name, value=None, unit=unit, target="", baseline="this MPC",
                            baseline_value=None, ratio=None, status="not run",
                            note=DOMPC_MISSING))
    for n, label in (("mpc-sqpmethod", "CasADi sqpmethod + qpOASES"), ("mpc-ipopt", "IPOPT")):
        if n in by:
            out.append(dict(name=f"MPC solve median, {label}", value=by[n]["solve_p50_ms"],
                            unit="ms", target="", baseline="Gauss-Newton + qpOASES",
                            baseline_value=gn["solve_p50_ms"],
                            ratio=by[n]["solve_p50_ms"] / gn["solve_p50_ms"]))
    return out


_TARGET = re.compile(r"^\s*(<=|<|>=|>|=)?\s*([-+0-9.eE]+)\s*(x|[A-Za-z][\w ]*)?\s*$")
_TOLERANCE = re.compile(r"^\s*([-+0-9.eE]+)\s*\+-\s*([0-9.eE]+)\s*%\s*$")


def verdict(row: dict) -> str:
    """``"pass"`` or ``"FAIL"`` against the row's target, ``""`` when it has none.

    Targets: ``<= X``, ``< X``, ``>= X``, ``> X`` or ``X`` on the value; the same followed by
    ``x`` or a name (``<= 2x``, ``<= 0.5 PID``, ``>= MPC``: on the ratio to the baseline,
    ``>= MPC`` meaning a ratio >= 1); ``X+-P%`` (the value within P % of X).
    """
    target, value = str(row.get("target") or ""), row.get("value")
    if not target or value is None:
        return ""
    if isinstance(row.get("passed"), bool):
        return "pass" if row["passed"] else "FAIL"
    tol = _TOLERANCE.match(target)
    if tol:
        x, pct = float(tol.group(1)), float(tol.group(2))
        return "pass" if abs(float(value) - x) <= pct / 100 * abs(x) else "FAIL"
    word = re.match(r"^\s*(<=|<|>=|>)\s*([A-Za-z]\w*)\s*$", target)
    if word:
        op, x, on = word.group(1), 1.0, row.get("ratio")
    else:
        m = _TARGET.match(target)
        if not m:
            return ""
        op, x = m.group(1) or "=", float(m.group(2))
        on = row.get("ratio") if m.group(3) else value
    if on is None or not math.isfinite(float(on)):
        return "FAIL"
    v = float(on)
    ok = {"<=": v <= x, "<": v < x, ">=": v >= x, ">": v > x, "=": v == x}[op]
    return "pass" if ok else "FAIL"


class LoadWatch:
    """The machine's highest 1-minute load average while a benchmark runs (sampled every
    ``interval`` s in a thread; use as a context manager)."""

    def __init__(self, interval: float = 2.0):
        self.interval = interval
        self.peak = os.getloadavg()[0]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self) -> None:
        while not self._stop.wait(self.interval):
            self.peak = max(self.peak, os.getloadavg()[0])

    def __enter__(self) -> LoadWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, os.getloadavg()[0])


def comparable(quick: bool, load_peak: float, cores: int | None = None) -> str:
    """Why a figure is not comparable with its target ("" when it is): ``--quick``, or a load
    average above the number of cores during its benchmark."""
    cores = cores or os.cpu_count() or 1
    if quick:
        return "--quick (shortened runs)"
    if load_peak > cores:
        return f"load average up to {load_peak:.1f} on {cores} cores during the run"
    return ""


def run_all(quick: bool = False, progress: bool = True,
            only: list[str] | None = None) -> list[dict]:
    """Run the benchmark modules (all, or those named in ``only``) and return the rows in the
    common format.

    do-mpc is checked first: without it the do-mpc rows are reported as not run (a note on
    stderr says so before anything runs). ``quick``: one repetition, the first 100 s of the MPC
    scenario and no solver variants. Progress (``progress=True``) goes to stderr.
    """
    from tqdm import tqdm

    names = list(BENCHMARKS if not only else only)
    unknown = sorted(set(names) - set(BENCHMARKS))
    if unknown:
        raise ValueError(f"benchmark {unknown[0]!r} is unknown; allowed: {list(BENCHMARKS)}")
    dompc = "bench_mpc" not in names or dompc_available()
    if not dompc and progress:
        print(f"bench: do-mpc rows {DOMPC_MISSING}", file=sys.stderr, flush=True)
    rows = []
    bar = tqdm(names, desc="bench", unit="module", disable=not progress, file=sys.stderr)
    for name in bar:
        bar.set_postfix_str(name)
        mod = _load(name)
        if mod is None:
            continue
        with LoadWatch() as load:
            if name == "bench_fmu":
                out = mod.run(repeats=1 if quick else 3)
                adapted = _fmu_rows(out)
            elif name == "bench_mpc":
                out = mod.run(quick=quick, dompc=dompc, solvers=not quick,
                              progress=lambda run, b=bar, n=name: b.set_postfix_str(
                                  f"{n}: {run}"))
                adapted = _mpc_rows(out, dompc=dompc)
            else:
                adapted = mod.run(quick=quick)
        why = comparable(quick, load.peak)
        for r in adapted:
            row = dict(benchmark=name, **r)
            row["verdict"] = verdict(row)
            row["load_average_peak"] = load.peak
            row["not_comparable"] = why if row["verdict"] else ""
            rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    m = machine()
    lines = [f"machine: {m['processor']}, {m['cores']} cores, {m['system']}, Python "
             f"{m['python']}, NumPy {m['numpy']}"]
    head = (f"{'figure':46s} {'value':>11s} {'unit':9s} {'target':9s} {'in-run baseline':38s} "
            f"{'baseline':>11s} {'ratio':>7s} {'verdict':10s}")
    lines += [head, "-" * len(head)]
    notes = []
    reasons: list[str] = []
    for r in rows:
        v = r.get("verdict", verdict(r))
        why = r.get("not_comparable", "")
        if v and why:
            if why not in reasons:
                reasons.append(why)
            v = f"{v} (n/c{reasons.index(why) + 1})"
        bv = r.get("baseline_value")
        ratio = r.get("ratio")
        if r.get("value") is None:
            value = str(r.get("status", "n/a"))
            if r.get("note") and r["note"] not in notes:
                notes.append(r["note"])
        else:
            value = f"{float(r['value']):11.4g}"
        lines.append(f"{str(r['name'])[:46]:46s} {value:>11s} {r['unit']:9s} "
                     f"{str(r.get('target', '')):9s} {str(r.get('baseline', ''))[:38]:38s} "
                     f"{(f'{bv:11.4g}' if bv is not None else ''):>11s} "
                     f"{(f'{ratio:7.3g}' if ratio is not None else ''):>7s} {v}"
                     + (" (ratio IQR {:.3g}-{:.3g})".format(*r["ratio_range"])
                        if r.get("ratio_range") else ""))
    lines += [f"note: {n}" for n in notes]
    lines += [f"n/c{i + 1}: not comparable with the target: {w}" for i, w in enumerate(reasons)]
    return "\n".join(lines)
