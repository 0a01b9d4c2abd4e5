"""A campaign's report: the worst runs' traces and ``report.md`` with distribution plots.

The worst runs are ranked per metric of ``WORST_METRICS`` and per controller (larger is worse;
ties by id, so the choice does not depend on the order runs finished), each by a heap of
``worst`` entries. Their traces are kept as ``traces/<run_id>.csv`` and ``.png``; a trace not
at hand (a run finished in an earlier, interrupted call) is made again by running that run
once more, which gives the same trace. The report reads only a few columns of the table.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .spec import CampaignSpec, Run

#: metric column -> its label in the report (for each, larger is worse)
WORST_METRICS = {"rmse": "RMSE [1]", "temperature_margin": "max T - T_max [K]"}

#: hex digits in reverse order: (value, _inv(id)) ranks a smaller id as worse among ties
_INV = str.maketrans("0123456789abcdef", "fedcba9876543210")


def _value(row: dict[str, Any], metric: str) -> float | None:
    v = row.get(metric)
    if row.get("status") == "failed" or v is None or not math.isfinite(v):
        return None
    return float(v)


def worst(rows: dict[str, dict[str, Any]], metric: str, k: int) -> list[str]:
    """The ids of the ``k`` runs with the largest ``metric`` (ties by id)."""
    scored = [(-v, rid) for rid, r in rows.items() if (v := _value(r, metric)) is not None]
    return [rid for _, rid in sorted(scored)[:k]]


class TraceKeeper:
    """Keeps on disk the traces of the worst runs seen so far, per metric and controller.

    Each (metric, controller) has a heap of at most ``spec.worst`` entries, so offering a
    result costs O(log k) whatever the number of runs; a trace is written (CSV) when its run
    enters a heap and removed when it has left every heap. The plots are drawn at the end
    (:meth:`complete`). Memory: the kept runs' rows and traces only.
    """

    def __init__(self, spec: CampaignSpec, out: Path,
                 stored: dict[str, tuple[Any, ...]] | None = None):
        self.spec = spec
        self.k = spec.worst
        self.dir = Path(out) / "traces"
        self.heaps: dict[tuple[str, str], list[tuple[float, str]]] = {}
        self.members: dict[str, set[tuple[str, str]]] = {}
        self.rows: dict[str, dict[str, Any]] = {}       # rows of the kept runs (this call)
        for rid, (status, controller, rmse, margin) in (stored or {}).items():
            if status == "failed":
                continue
            for metric, v in (("rmse", rmse), ("temperature_margin", margin)):
                if v is not None and math.isfinite(v):
                    self._push(metric, controller, float(v), rid)

    def path(self, run_id: str) -> Path:
        """The trace CSV of a run."""
        return self.dir / f"{run_id}.csv"

    def _push(self, metric: str, controller: str, v: float, rid: str) -> tuple[bool, str | None]:
        """Offer ``rid`` to a heap: (entered, evicted id or None)."""
        if self.k == 0:
            return False, None
        h = self.heaps.setdefault((metric, controller), [])
        item = (v, rid.translate(_INV))
        evicted = None
        if len(h) < self.k:
            heapq.heappush(h, item)
        elif item > h[0]:
            evicted = heapq.heapreplace(h, item)[1].translate(_INV)
        else:
            return False, None
        self.members.setdefault(rid, set()).add((metric, controller))
        if evicted is not None:
            m = self.members.get(evicted)
            if m is not None:
                m.discard((metric, controller))
        return True, evicted

    def kept(self, metric: str, controller: str) -> list[str]:
        """The ids kept for ``metric`` and ``controller``, worst first."""
        h = self.heaps.get((metric, controller), [])
        return [i.translate(_INV) for _, i in sorted(h, reverse=True)]

    def offer(self, row: dict[str, Any], trace: dict[str, np.ndarray] | None) -> None:
        """Keep ``trace`` if its run is now among the worst of a metric for its controller
        (and drop the traces of runs no heap holds any more)."""
        if self.k == 0 or row.get("status") == "failed":
            return
        rid = row["run_id"]
        entered = False
        gone = []
        for metric in WORST_METRICS:
            v = _value(row, metric)
            if v is None:
                continue
            e, ev = self._push(metric, row["controller"], v, rid)
            entered |= e
            if ev is not None:
                gone.append(ev)
        if entered:
            self.rows[rid] = row
            if trace is not None:
                self._write_csv(rid, trace)
        for ev in gone:
            if not self.members.get(ev):
                self.members.pop(ev, None)
                self.rows.pop(ev, None)
                for suffix in (".csv", ".png"):
                    self.path(ev).with_suffix(suffix).unlink(missing_ok=True)

    def keep(self) -> set[str]:
        """Every id some heap holds."""
        return {rid for rid, m in self.members.items() if m}

    def _prune(self, keep: set[str]) -> None:
        if self.dir.is_dir():
            for f in self.dir.iterdir():
                if f.name.startswith(".") or (f.suffix in (".csv", ".png")
                                              and f.stem not in keep):
                    f.unlink()

    def _write_csv(self, rid: str, arrays: dict[str, np.ndarray]) -> None:
        from tcp_muscle.experiments.loop import Trace, write_csv

        self.dir.mkdir(parents=True, exist_ok=True)
        columns: dict[str, Any] = {k: np.asarray(v, dtype=float) for k, v in arrays.items()}
        tmp = self.dir / f".{rid}.csv.tmp"
        write_csv(Trace(**columns), tmp)
        tmp.replace(self.path(rid))

    def _write_png(self, row: dict[str, Any]) -> None:
        from tcp_muscle.experiments.loop import write_png

        rid = row["run_id"]
        tr = _read_trace(self.path(rid))
        P_max = row.get("P_max")
        write_png(tr, self.dir / f"{rid}.png", float(row["T_max"]),
                  float(P_max) if P_max is not None else float(np.nanmax(tr.P)),
                  f"{row['controller']} - {row['scenario']} - {row['plant']}: "
                  f"RMSE {row['rmse']:.4g}")

    def complete(self, rows: dict[str, dict[str, Any]],
                 rerun: Callable[[Run], dict[str, Any]]) -> None:
        """Make the kept traces (CSV and plot) exactly those of the worst runs, running again
        those whose trace is not at hand; ``rows`` holds the stored rows of the kept ids."""
        keep = self.keep()
        ids = self.spec.by_id()
        for rid in sorted(keep):
            if not self.path(rid).is_file():
                self._write_csv(rid, rerun(ids[rid])["trace"])
            if not self.path(rid).with_suffix(".png").is_file():
                self._write_png(rows[rid])
        self._prune(keep)


def _read_trace(path: Path):
    """A trace CSV (:func:`~tcp_muscle.experiments.loop.write_csv`) as a ``Trace``."""
    from tcp_muscle.experiments.loop import Trace

    names = {"P_heat": "P", "contraction_measured": "measured"}
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    cols: dict[str, Any] = {names.get(h, h): data[:, i] for i, h in enumerate(header)}
    return Trace(**cols)


def keep_traces(spec: CampaignSpec, out: Path,
                stored: dict[str, tuple[Any, ...]] | None = None) -> TraceKeeper:
    """A :class:`TraceKeeper` for ``spec`` in ``out``, knowing the runs already stored (the
    store's :meth:`~tcp_muscle.experiments.campaign.store.ResultStore.index`)."""
    return TraceKeeper(spec, out, stored)


# ------------------------------------------------------------------------------ report.md
#: the columns the report reads from the table (never the settings)
REPORT_COLUMNS = ("run_id", "plant", "controller", "scenario", "seed", "status", "error",
                  "rmse", "rmse_over_pid", "temperature_margin", "limit_violations")
#: failed runs and plant errors listed in the report at most (the table holds them all)
LISTED_FAILURES = 200


def _groups(spec: CampaignSpec, table) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """Per (controller, scenario), in spec order: the report's columns as arrays."""
    order = list(dict.fromkeys((r.controller, r.scenario) for r in spec.runs))
    labels = {r.run_id: (r.controller, r.scenario) for r in spec.runs}
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in
            ("run_id", "status", "rmse", "rmse_over_pid", "temperature_margin",
             "limit_violations")}
    members: dict[tuple[str, str], list[int]] = {g: [] for g in order}
    for i, rid in enumerate(cols["run_id"]):
        g = labels.get(rid)
        if g is not None:
            members[g].append(i)
    by = {}
    for g in order:
        m = np.asarray(members[g], dtype=int)
        by[g] = {c: v[m] for c, v in cols.items()}
    return by


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _ok_values(g: dict[str, np.ndarray], metric: str) -> np.ndarray:
    v = np.array([np.nan if x is None else x for x in g[metric]], dtype=float)
    return v[(g["status"] != "failed") & np.isfinite(v)]


def _stats(vals: np.ndarray) -> tuple[float | None, float | None, float | None]:
    if not vals.size:
        return None, None, None
    return float(np.median(vals)), float(np.percentile(vals, 95)), float(np.max(vals))


def _plot(by: dict, metric: str, label: str, path: Path, line: float | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [f"{c}\n{s}" for c, s in by]
    data = [_ok_values(g, metric) for g in by.values()]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(names) + 2), 4.2))
    pos = np.arange(1, len(names) + 1)
    if any(d.size for d in data):
        ax.boxplot([d if d.size else [np.nan] for d in data], positions=pos, widths=0.5,
                   showfliers=False)
    rng = np.random.default_rng(0)        # fixed jitter: the same report for the same table
    for p, d in zip(pos, data, strict=True):
        if d.size > 2000:                 # a fixed subsample: the plot stays readable
            d = np.sort(d)[np.linspace(0, d.size - 1, 2000).astype(int)]
        ax.plot(p + rng.uniform(-0.12, 0.12, len(d)), d, "o", ms=3, alpha=0.6, color="C0")
    if line is not None:
        ax.axhline(line, color="r", ls="--", lw=1)
    ax.set_xticks(pos, names, fontsize=8)
    ax.set_ylabel(label)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plant_label(row: dict[str, Any], perturbed: tuple[str, ...]) -> str:
    """The plant's label with its perturbed parameter values (SI)."""
    vals = [f"{k} = {row[f'plant.{k}']:.4g}" if isinstance(row.get(f"plant.{k}"), float)
            else f"{k} = {row.get(f'plant.{k}')}" for k in perturbed
            if row.get(f"plant.{k}") is not None]
    return f"{row['plant']} ({', '.join(vals)})" if vals else str(row["plant"])


def write_report(spec: CampaignSpec, table, out: Path, traces: TraceKeeper,
                 worst_rows: dict[str, dict[str, Any]]) -> Path:
    """Write ``report.md`` (with ``rmse.png`` and ``temperature_margin.png``) to ``out``.

    ``table`` holds the :data:`REPORT_COLUMNS` of the stored runs (a ``pyarrow.Table``);
    ``worst_rows`` the full rows of the runs ``traces`` keeps. Rerun commands carry absolute
    paths, so they work from any folder."""
    import shlex

    out = Path(out)
    by = _groups(spec, table)
    n = len(spec.runs)
    status = table.column("status").to_pylist()
    n_stored = table.num_rows
    lines = [f"# Campaign `{spec.name}`", "",
             f"Spec `{spec.path.name}` (copied as `spec.toml`): {n} runs; stored "
             f"{n_stored}: {status.count('ok')} ok, {status.count('plant_error')} ended at "
             f"a plant error, {status.count('failed')} failed; {n - n_stored} not run yet. "
             "The table is `results/` (Parquet) and `results.csv`, one row per run, "
             "keyed by `run_id`.", "",
             "## By controller and scenario", "",
             "| controller | scenario | runs | ok | plant error | failed | RMSE median | "
             "RMSE p95 | RMSE max | RMSE / PID median | worst max T - T_max [K] | "
             "samples > T_max |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (c, s), g in by.items():
        st = list(g["status"])
        med, p95, mx = _stats(_ok_values(g, "rmse"))
        ratio, _, _ = _stats(_ok_values(g, "rmse_over_pid"))
        _, _, margin = _stats(_ok_values(g, "temperature_margin"))
        viol = sum(int(v or 0) for v, x in zip(g["limit_violations"], g["status"], strict=True)
                   if x != "failed")
        lines.append(f"| {c} | {s} | {len(st)} | {st.count('ok')} | {st.count('plant_error')} "
                     f"| {st.count('failed')} | {_fmt(med)} | {_fmt(p95)} | {_fmt(mx)} | "
                     f"{_fmt(ratio, '.3f')} | {_fmt(margin, '+.2f')} | {viol} |")
    _plot(by, "rmse", "RMSE [1]", out / "rmse.png")
    _plot(by, "temperature_margin", "max T - T_max [K]", out / "temperature_margin.png", 0.0)
    lines += ["", "![RMSE per controller and scenario](rmse.png)", "",
              "![Temperature margin per controller and scenario](temperature_margin.png)", ""]
    lines += ["## Worst runs", "",
              f"The {spec.worst} worst runs per metric and controller. Each can be run alone, in "
              "one process, with the command beside it (it writes `track.csv`, `track.png` "
              "and `summary.json`); the paths are absolute, so it runs from any folder.", ""]
    spec_arg = shlex.quote(str(spec.path.resolve()))
    controllers = list(dict.fromkeys(r.controller for r in spec.runs))
    for metric, label in WORST_METRICS.items():
        for c in controllers:
            ids = [i for i in traces.kept(metric, c) if i in worst_rows]
            if not ids:
                continue
            lines += [f"### {label}: {c}", "", "| run_id | plant | scenario | seed | "
                      f"{label} | trace | rerun alone |", "|---|---|---|---|---|---|---|"]
            for rid in ids:
                r = worst_rows[rid]
                trace = f"[csv](traces/{rid}.csv), [png](traces/{rid}.png)" if \
                    traces.path(rid).is_file() else "-"
                dest = shlex.quote(str((out / f"rerun-{rid}").resolve()))
                lines.append(f"| `{rid}` | {_plant_label(r, spec.perturbed)} | "
                             f"{r['scenario']} | {r['seed']} | {_fmt(r.get(metric))} | "
                             f"{trace} | `tcp-muscle campaign {spec_arg} --run {rid} "
                             f"--out {dest}` |")
            lines.append("")
    bad = table.filter(pc.is_in(table.column("status"),
                                pa.array(["failed", "plant_error"])))
    if bad.num_rows:
        bad = bad.sort_by("run_id")
        listed = bad.slice(0, LISTED_FAILURES).to_pylist()
        lines += ["## Failed runs and plant errors", "",
                  "| run_id | plant | controller | scenario | status | error |",
                  "|---|---|---|---|---|---|"]
        for r in listed:
            err = str(r.get("error") or "").replace("|", "\\|")
            lines.append(f"| `{r['run_id']}` | {r['plant']} | {r['controller']} | "
                         f"{r['scenario']} | {r['status']} | {err} |")
        if bad.num_rows > len(listed):
            lines.append(f"\n{bad.num_rows - len(listed)} more: the table's `status` column "
                         "holds them all.")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
