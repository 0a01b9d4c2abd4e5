"""Running a campaign on Dask ``distributed``: a local cluster of worker processes, or any
cluster whose scheduler address is given.

Every run is one task (key ``run-<id>``), submitted with ``retries=1``: a run that raises is
run once more, and a run that raises again is recorded as failed with its error. A worker that
dies while running a task has the task rescheduled by the scheduler; the local cluster is
started with ``distributed.scheduler.allowed-failures = 1``, so a task whose worker dies twice
ends as ``KilledWorker`` and is recorded as failed too. Results are stored as each run
finishes (:class:`~tcp_muscle.experiments.campaign.store.ResultStore`), so an interrupted
campaign resumes where it stopped: the ids already stored are skipped.

The FMU reaches the workers once, through a worker plugin that writes it to each worker's
temporary folder (also on workers that join or restart later) and imports what a run needs;
tasks name the FMU by its hash.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from tcp_muscle.model import Params

from .run import METRICS, execute, fmu_file
from .spec import CampaignSpec, Run, canonical

#: columns before the plant inputs and the metrics
ID_COLUMNS = ("run_id", "plant", "controller", "controller_type", "use_temperature",
              "scenario", "seed")
#: columns filled once every run of a comparison group is in (see :func:`derived`)
DERIVED = ("pid_run_id", "rmse_over_pid")

_KINDS = {"run_id": "str", "plant": "str", "controller": "str", "controller_type": "str",
          "use_temperature": "bool", "scenario": "str", "seed": "int", "status": "str",
          "error": "str", "plant_error_limit": "str", "limit_violations": "int",
          "pid_run_id": "str", "settings": "str"}


@dataclasses.dataclass
class CampaignResult:
    """What a campaign call did: the rows of the spec's runs by id and the counts."""

    rows: dict[str, dict[str, Any]]
    skipped: int          # runs already stored at the start
    ran: int              # runs finished in this call (ok, plant error or failed)
    failed: int           # runs of the spec recorded as failed
    out: Path
    elapsed_s: float      # wall time from the first submission to the last result [s]
    workers: int


def columns(spec: CampaignSpec) -> tuple[list[str], dict[str, str]]:
    """The table's columns and their kinds for ``spec`` (its perturbed parameters as
    ``plant.<name>`` inputs)."""
    defaults = {f.name: f.default for f in dataclasses.fields(Params)}
    inputs = [f"plant.{k}" for k in spec.perturbed]
    cols = [*ID_COLUMNS, *inputs, *METRICS, *DERIVED, "settings"]
    kinds = {c: _KINDS.get(c, "float") for c in cols}
    for k in spec.perturbed:
        d = defaults[k]
        kinds[f"plant.{k}"] = ("str" if isinstance(d, str) else "bool" if isinstance(d, bool)
                               else "float")
    return cols, kinds


def make_row(run: Run, spec: CampaignSpec, metrics: dict[str, Any]) -> dict[str, Any]:
    """One table row: the run's labels and inputs, its metrics, its settings (JSON)."""
    c = run.settings["controller"]
    row: dict[str, Any] = {
        "run_id": run.run_id, "plant": run.plant, "controller": run.controller,
        "controller_type": c["type"], "use_temperature": c["use_temperature"],
        "scenario": run.scenario, "seed": run.seed, "settings": canonical(run.settings)}
    params = run.settings["plant"]["params"] or {}
    for k in spec.perturbed:
        row[f"plant.{k}"] = params.get(k)
    row.update({k: metrics.get(k) for k in METRICS})
    row.update({k: None for k in DERIVED})
    return row


def failed_metrics(error: BaseException) -> dict[str, Any]:
    """The metrics of a run that failed twice: status ``failed`` and the error's one line."""
    text = " ".join(str(error).split())
    return {"status": "failed", "error": f"{type(error).__name__}: {text}"[:2000]}


def derived(spec: CampaignSpec, rows: dict[str, dict[str, Any]]) -> None:
    """Fill ``pid_run_id`` and ``rmse_over_pid`` in place: the ratio of a run's RMSE to the
    RMSE of the spec's first PID controller with the same measurement (``use_temperature``)
    on the same plant, scenario, seed and limits, where both ran."""
    def group(r: Run) -> str:
        s = {k: v for k, v in r.settings.items() if k != "controller"}
        return canonical(s | {"use_temperature": r.settings["controller"]["use_temperature"]})

    pid: dict[str, str] = {}
    order = {name: i for i, name in enumerate(dict.fromkeys(r.controller for r in spec.runs))}
    for r in sorted(spec.runs, key=lambda r: order[r.controller]):
        if r.settings["controller"]["type"] == "pid":
            pid.setdefault(group(r), r.run_id)
    for r in spec.runs:
        row = rows.get(r.run_id)
        if row is None:
            continue
        ref = pid.get(group(r))
        row["pid_run_id"] = ref
        base_rmse = rows.get(ref, {}).get("rmse") if ref else None
        ok = base_rmse is not None and row.get("rmse") is not None and base_rmse > 0
        row["rmse_over_pid"] = row["rmse"] / base_rmse if ok else None


class _WorkerSetup(WorkerPlugin):
    """Prepares each worker when it starts (also a worker that joins or restarts later):
    writes the campaign's FMU into its temporary folder and imports what a run needs, so
    that no run's time holds the imports."""

    name = "tcp-muscle-campaign"

    def __init__(self, data: bytes | None):
        self.data = data

    def setup(self, worker: Any) -> None:
        import tcp_muscle.controllers.mpc  # noqa: F401
        import tcp_muscle.controllers.pid  # noqa: F401
        import tcp_muscle.experiments.loop  # noqa: F401

        if self.data is not None:
            fmu_file(self.data)


def _fmu_bytes(spec: CampaignSpec) -> bytes | None:
    if not any(r.settings["plant"]["kind"] == "fmu" for r in spec.runs):
        return None
    if spec.fmu is not None:
        return spec.fmu.read_bytes()
    from tcp_muscle.experiments.loop import fmu_for

    return fmu_for(spec.model).read_bytes()


#: the local cluster's dashboard on a free port the system picks (None means Dask's 8787,
#: and a "Port 8787 is already in use" warning when another cluster holds it)
DASHBOARD = ":0"


@contextlib.contextmanager
def _client(workers: int, scheduler: str | None):
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise OSError(f"--scheduler {scheduler!r}: cannot reach the Dask scheduler "
                          f"({' '.join(str(e).split())})") from None
        try:
            yield client
        finally:
            client.close()
        return
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=DASHBOARD, silence_logs=logging.ERROR)
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
            cluster.close()


def run_campaign(spec: CampaignSpec, out: str | Path, workers: int | None = None,
                 scheduler: str | None = None, progress: bool = True,
                 retry_failed: bool = False,
                 on_result: Callable[[dict, Any], None] | None = None,
                 task: Callable[..., dict] | None = None) -> CampaignResult:
    """Run the runs of ``spec`` not yet stored in ``out`` and write the table and the report.

    Parameters
    ----------
    spec : CampaignSpec
        From :func:`~tcp_muscle.experiments.campaign.spec.load_spec`.
    out : path
        Output folder: ``results/`` (Parquet), ``results.csv``, ``traces/``, ``report.md``.
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores); ignored with
        ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``): run there instead.
    progress : bool
        A progress bar on stderr with the counts of done, failed and remaining runs.
    retry_failed : bool
        Run again the runs stored as failed (the new row replaces the old).
    on_result : callable, optional
        Called as ``on_result(row, client)`` after each row is stored.
    task : callable, optional
        The function a worker runs per run, ``task(settings, fmu, trace)`` (default
        :func:`~tcp_muscle.experiments.campaign.run.execute`).
    """
    from .report import keep_traces, write_report
    from .store import ResultStore

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if spec.path.resolve() != (out / "spec.toml").resolve():
        shutil.copyfile(spec.path, out / "spec.toml")
    cols, kinds = columns(spec)
    store = ResultStore(out, cols, kinds)
    stored = store.rows()
    store.start_csv()
    ids = spec.by_id()
    done = {k for k, r in stored.items() if k in ids
            and not (retry_failed and r.get("status") == "failed")}
    pending = [r for r in spec.runs if r.run_id not in done]
    workers = int(workers or os.cpu_count() or 1)
    fn = task or execute
    traces = keep_traces(spec, out, stored)
    ran = failed = 0
    elapsed = 0.0
    n_workers = 0
    bar = _bar(len(spec.runs), len(done), progress,
               sum(1 for k in done if stored[k].get("status") == "failed"))
    if pending:
        from distributed import as_completed

        data = _fmu_bytes(spec)
        token = f"sha256:{hashlib.sha256(data).hexdigest()[:20]}" if data else None
        with _client(workers, scheduler) as client:
            client.register_plugin(_WorkerSetup(data))
            n_workers = len(client.scheduler_info()["workers"])
            t0 = time.perf_counter()
            futures = {client.submit(fn, r.settings, token, True, key=f"run-{r.run_id}",
                                     retries=1, pure=False): r for r in pending}
            try:
                for fut in as_completed(futures):
                    run = futures[fut]
                    try:
                        # blocks if the result was lost with a worker since it finished:
                        # the scheduler computes it again
                        res = fut.result()
                        row = make_row(run, spec, res["metrics"])
                    except Exception as e:      # raised twice, died twice, or cancelled
                        res = None
                        row = make_row(run, spec, failed_metrics(e))
                        failed += 1
                    store.append(row)
                    stored[run.run_id] = row
                    ran += 1
                    if res is not None and res.get("trace") is not None:
                        traces.offer(row, res["trace"])
                    bar.update(row["status"] == "failed")
                    if on_result is not None:
                        on_result(row, client)
                    fut.release()
            finally:
                elapsed = time.perf_counter() - t0
                bar.close()
    else:
        bar.close()
    rows = {k: stored[k] for k in ids if k in stored}
    derived(spec, rows)
    for k, r in rows.items():
        stored[k] = r
    store.compact(stored)
    traces.complete(rows, lambda run: fn(run.settings, _local_fmu(spec), True))
    write_report(spec, rows, out, traces)
    failed_total = sum(1 for r in rows.values() if r.get("status") == "failed")
    return CampaignResult(rows, len(done), ran, failed_total, out, elapsed, n_workers)


def _local_fmu(spec: CampaignSpec) -> Path | None:
    if spec.fmu is not None:
        return spec.fmu
    if not any(r.settings["plant"]["kind"] == "fmu" for r in spec.runs):
        return None
    from tcp_muscle.experiments.loop import fmu_for

    return fmu_for(spec.model)


def run_one(spec: CampaignSpec, run_id: str, out: str | Path) -> dict[str, Any]:
    """Run one run of ``spec`` alone, in this process, writing ``track.csv``, ``track.png``
    and ``summary.json`` to ``out``; returns its table row."""
    from tcp_muscle.experiments.loop import run_experiment

    from .run import settings_to_tracking, with_structure

    ids = spec.by_id()
    if run_id not in ids:
        raise ValueError(f"--run {run_id!r}: no run of {spec.path.name} has this id "
                         f"({len(ids)} runs)")
    run = ids[run_id]
    res = execute(run.settings, _local_fmu(spec), False)
    st, plant = with_structure(settings_to_tracking(run.settings, _local_fmu(spec)),
                               run.settings)
    try:
        run_experiment(st, Path(out))
    finally:
        if plant is not None:
            plant.close()
    row = make_row(run, spec, res["metrics"])
    row["settings"] = json.loads(row["settings"])
    return row


class _Bar:
    def __init__(self, total: int, done: int, enabled: bool, failed: int):
        from tqdm import tqdm

        self.total, self.done, self.failed = total, done, failed
        self.bar = tqdm(total=total, initial=done, disable=not enabled, file=sys.stderr,
                        unit="run", desc="campaign", dynamic_ncols=True)
        self._post()

    def _post(self, refresh: bool = True) -> None:
        self.bar.set_postfix_str(f"done {self.done - self.failed}, failed {self.failed}, "
                                 f"remaining {self.total - self.done}", refresh=refresh)

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self._post(refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _bar(total: int, done: int, enabled: bool, failed: int) -> _Bar:
    return _Bar(total, done, enabled, failed)
