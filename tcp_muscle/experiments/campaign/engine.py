"""Running a campaign on Dask ``distributed``: a local cluster of worker processes, or any
cluster whose scheduler address is given.

Every run is one task (key ``run-<id>``), submitted with ``retries=1``: a run that raises is
run once more, and a run that raises again is recorded as failed with its error. At most
about two tasks per worker thread are in flight, so the client's memory does not grow with the
number of runs. The local cluster runs with ``distributed.scheduler.allowed-failures = 0``: a
worker's death fails the tasks it was running or holding at once (``KilledWorker``); the
client runs each of them again at the end, alone on the cluster, and records as failed only
a run whose worker dies then. Results are stored in batches
(:class:`~tcp_muscle.experiments.campaign.store.ResultStore`), so an interrupted campaign
resumes where it stopped: the ids already stored are skipped.

The FMU reaches the workers once, through a worker plugin that writes it to each worker's
temporary folder (also on workers that join or restart later) and imports what a run needs;
tasks name the FMU by its hash.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import logging
import math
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
#: columns filled at the end, at compaction (see :func:`derived_filler`)
DERIVED = ("pid_run_id", "rmse_over_pid")

_KINDS = {"run_id": "str", "plant": "str", "controller": "str", "controller_type": "str",
          "use_temperature": "bool", "scenario": "str", "seed": "int", "status": "str",
          "error": "str", "plant_error_limit": "str", "limit_violations": "int",
          "pid_run_id": "str", "settings": "str"}


@dataclasses.dataclass
class CampaignResult:
    """What a campaign call did: the counts, the times, and (read when asked) the rows."""

    skipped: int          # runs already stored at the start
    ran: int              # runs finished in this call (ok, plant error or failed)
    failed: int           # runs of the spec recorded as failed
    out: Path
    elapsed_s: float      # wall time from the first submission to the last result [s]
    workers: int
    client_s: float = 0.0        # the client's time handling results (store, traces) [s]
    first_submit_s: float = 0.0  # from the call to the first submission [s]
    alone: int = 0               # runs run again alone after their worker died

    @property
    def rows(self) -> dict[str, dict[str, Any]]:
        """The stored rows by id (read from ``out/results`` at each access)."""
        import pyarrow.parquet as pq

        d = self.out / "results"
        if not d.is_dir() or not any(d.glob("*.parquet")):
            return {}
        return {r["run_id"]: r for r in pq.read_table(d).to_pylist()}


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


def pid_references(spec: CampaignSpec) -> dict[str, str]:
    """Per run id, the id of its comparison run: the spec's first PID controller with the
    same measurement (``use_temperature``) on the same plant, scenario, seed and limits."""
    def group(r: Run) -> str:
        s = {k: v for k, v in r.settings.items() if k != "controller"}
        return canonical(s | {"use_temperature": r.settings["controller"]["use_temperature"]})

    order = {name: i for i, name in enumerate(dict.fromkeys(r.controller for r in spec.runs))}
    pid: dict[str, str] = {}
    groups = {r.run_id: group(r) for r in spec.runs}
    for r in sorted(spec.runs, key=lambda r: order[r.controller]):
        if r.settings["controller"]["type"] == "pid":
            pid.setdefault(groups[r.run_id], r.run_id)
    return {rid: ref for rid, g in groups.items() if (ref := pid.get(g)) is not None}


def derived_filler(spec: CampaignSpec, rmse: dict[str, float | None]):
    """A function filling ``pid_run_id`` and ``rmse_over_pid`` of a ``pyarrow.Table`` of rows:
    the ratio of a run's RMSE to its comparison run's (:func:`pid_references`), where both
    ran; ``rmse`` holds the stored runs' RMSE by id."""
    import pyarrow as pa

    refs = pid_references(spec)

    def fill(t):
        ids = t.column("run_id").to_pylist()
        own = t.column("rmse").to_pylist()
        ref_ids = [refs.get(i) for i in ids]
        ratio = []
        for r, ref in zip(own, ref_ids, strict=True):
            base = rmse.get(ref) if ref else None
            ok = base is not None and r is not None and base > 0
            ratio.append(r / base if ok else None)
        t = t.set_column(t.column_names.index("pid_run_id"), "pid_run_id",
                         pa.array(ref_ids, pa.string()))
        return t.set_column(t.column_names.index("rmse_over_pid"), "rmse_over_pid",
                            pa.array(ratio, pa.float64()))

    return fill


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
    # a worker's death fails the tasks it held at once (KilledWorker): the client runs them
    # again alone, so only the run that kills its worker ends as failed
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        # ":0": the scheduler's HTTP server (which runs even without a dashboard) on a free
        # port, so no "port 8787 is already in use" warning reaches the user
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=DASHBOARD, silence_logs=logging.CRITICAL)
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
            cluster.close()


#: the client sleeps at most this long at a time while it waits for a result [s] (it wakes
#: when a result arrives, or when the open batch is due to be stored)
_WAIT_CAP_S = 1.0
#: woken by a result, the client lets those arriving with it queue up this long [s], so that
#: a stream of short runs is handled in batches, not with a wake-up (and the GIL taken from
#: Dask's event loop) per result
_GATHER_S = 0.002
#: the sleep of :func:`_wait_ready` on a Dask whose ``as_completed`` has no
#: ``thread_condition`` (an attribute Dask does not document) [s]
_FALLBACK_SLEEP_S = 0.002


def _wait_ready(ac, timeout: float | None) -> None:
    """Block until ``ac`` (a ``distributed.as_completed``) holds a finished result, at most
    ``timeout`` [s] (None: :data:`_WAIT_CAP_S`). ``as_completed`` notifies its
    ``thread_condition`` after each result it queues; the check runs under that condition,
    so a result queued between the check and the wait still wakes it."""
    cap = _WAIT_CAP_S if timeout is None else max(0.0, min(timeout, _WAIT_CAP_S))
    cond = getattr(ac, "thread_condition", None)
    if cond is None:      # a Dask without it: a short sleep (the loop checks again)
        time.sleep(min(cap, _FALLBACK_SLEEP_S))
        return
    with cond:
        cond.wait_for(ac.has_ready, cap)


def _killed_worker(e: BaseException) -> bool:
    from distributed import KilledWorker

    return isinstance(e, KilledWorker)


def check_out(spec: CampaignSpec, out: Path) -> None:
    """Refuse an ``out`` holding the results of another spec: ``SpecError`` naming the
    differing keys (or, for the same file, that the files it names changed)."""
    from .spec import SpecError, differing_keys

    f = out / ".campaign" / "spec.json"
    if not f.is_file():
        return
    try:
        old = json.loads(f.read_text())
    except ValueError:
        return
    keys = differing_keys(old.get("spec", {}), spec.data)
    if keys:
        more = f" and {len(keys) - 8} more" if len(keys) > 8 else ""
        raise SpecError(f"{spec.path.name}: --out {out} holds the results of another spec; "
                        f"differing keys: {', '.join(keys[:8])}{more}; give a new --out")
    if old.get("runs") != _runs_digest(spec):
        raise SpecError(f"{spec.path.name}: --out {out} holds the results of this spec with "
                        "other runs: a file it names (model params, FMU, reference) changed; "
                        "give a new --out")


def _runs_digest(spec: CampaignSpec) -> str:
    h = hashlib.sha256()
    for rid in sorted(r.run_id for r in spec.runs):
        h.update(rid.encode())
    return h.hexdigest()


def _write_spec_json(spec: CampaignSpec, out: Path) -> None:
    d = out / ".campaign"
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / "spec.json.tmp"
    tmp.write_text(json.dumps({"spec": spec.data, "runs": _runs_digest(spec)}, sort_keys=True,
                              default=str))
    os.replace(tmp, d / "spec.json")


def run_campaign(spec: CampaignSpec, out: str | Path, workers: int | None = None,
                 scheduler: str | None = None, progress: bool = True,
                 retry_failed: bool = False,
                 on_result: Callable[[dict, Any], None] | None = None,
                 task: Callable[..., dict] | None = None,
                 batch_rows: int | None = None,
                 batch_seconds: float | None = None) -> CampaignResult:
    """Run the runs of ``spec`` not yet stored in ``out`` and write the table and the report.

    Parameters
    ----------
    spec : CampaignSpec
        From :func:`~tcp_muscle.experiments.campaign.spec.load_spec`.
    out : path
        Output folder: ``results/`` (Parquet), ``results.csv``, ``traces/``, ``report.md``.
        A folder holding another spec's results is refused (``SpecError``).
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
        Called as ``on_result(row, client)`` after each row is handled.
    task : callable, optional
        The function a worker runs per run, ``task(settings, fmu, trace)`` (default
        :func:`~tcp_muscle.experiments.campaign.run.execute`).
    batch_rows, batch_seconds : optional
        When results are stored as a Parquet part (default
        :data:`~tcp_muscle.experiments.campaign.store.BATCH_ROWS` rows or
        :data:`~tcp_muscle.experiments.campaign.store.BATCH_SECONDS` s).

    Notes
    -----
    At most a few tasks per worker thread are in flight. A run whose worker died while it
    ran or waited there (``KilledWorker``) is run again at the end, alone on the cluster;
    only if it kills its worker then is it stored as failed.
    """
    from .report import REPORT_COLUMNS, keep_traces, write_report
    from .store import BATCH_ROWS, BATCH_SECONDS, ResultStore

    t_call = time.perf_counter()
    out = Path(out).resolve()
    check_out(spec, out)
    out.mkdir(parents=True, exist_ok=True)
    if spec.path.resolve() != (out / "spec.toml").resolve():
        shutil.copyfile(spec.path, out / "spec.toml")
    _write_spec_json(spec, out)
    cols, kinds = columns(spec)
    store = ResultStore(out, cols, kinds, batch_rows or BATCH_ROWS,
                        batch_seconds if batch_seconds is not None else BATCH_SECONDS)
    index = store.index()
    store.start_csv()
    ids = spec.by_id()
    done = {k for k, r in index.items() if k in ids
            and not (retry_failed and r[0] == "failed")}
    pending = [r for r in spec.runs if r.run_id not in done]
    workers = int(workers or os.cpu_count() or 1)
    fn = task or execute
    traces = keep_traces(spec, out, {k: v for k, v in index.items() if k in done})
    ran = alone_n = 0
    elapsed = client_s = first_submit = 0.0
    n_workers = 0
    bar = _bar(len(spec.runs), len(done), progress,
               sum(1 for k in done if index[k][0] == "failed"))

    def handle(run: Run, res: dict | None, error: BaseException | None, client) -> None:
        nonlocal ran
        row = make_row(run, spec, res["metrics"] if res is not None else
                       failed_metrics(error))         # type: ignore[arg-type]
        store.append(row)
        index[run.run_id] = (row["status"], row["controller"], row.get("rmse"),
                             row.get("temperature_margin"))
        ran += 1
        traces.offer(row, res.get("trace") if res is not None else None)
        bar.update(row["status"] == "failed")
        if on_result is not None:
            on_result(row, client)

    try:
        if pending:
            data = _fmu_bytes(spec)
            token = f"sha256:{hashlib.sha256(data).hexdigest()[:20]}" if data else None
            with _client(workers, scheduler) as client:
                client.register_plugin(_WorkerSetup(data))
                n_workers = len(client.scheduler_info()["workers"])
                t0 = time.perf_counter()
                first_submit = t0 - t_call
                try:
                    suspects, client_s = _run_window(client, fn, token, pending, handle, store)
                    alone_n = len(suspects)
                    client_s += _run_alone(client, fn, token, suspects, handle)
                finally:
                    elapsed = time.perf_counter() - t0
        store.flush()
    finally:
        store.flush()
        bar.close()
    rmse = {k: v[2] for k, v in index.items()}
    store.compact(derived_filler(spec, rmse))
    kept = traces.keep()
    worst_rows = {r["run_id"]: r for r in store.read(ids=kept).to_pylist()}
    traces.complete(worst_rows, lambda run: fn(run.settings, _local_fmu(spec), True))
    summary = store.read(REPORT_COLUMNS)
    write_report(spec, summary, out, traces, worst_rows)
    failed_total = sum(1 for k, v in index.items() if k in ids and v[0] == "failed")
    return CampaignResult(len(done), ran, failed_total, out, elapsed, n_workers, client_s,
                          first_submit, alone_n)


def _window(client) -> int:
    """Tasks kept in flight: twice the cluster's threads, and 64 more (the scheduler keeps
    those a worker has no room for, so short runs do not wait for a round trip each)."""
    return 2 * max(1, sum(client.nthreads().values())) + 64


def _outcome(fut, result) -> tuple[dict | None, BaseException | None]:
    """(result, None) or (None, the error) of a finished future and what ``as_completed``
    gathered for it."""
    if fut.status == "error":
        exc = result[1] if isinstance(result, tuple) else result
        return None, exc if isinstance(exc, BaseException) else RuntimeError(str(exc))
    if isinstance(result, BaseException):          # cancelled
        return None, result
    return result, None


def _run_window(client, fn, token, pending: list[Run], handle, store) -> tuple[list[Run], float]:
    """Run ``pending`` with a bounded number of tasks in flight, submitted in chunks; the
    results are gathered in the background (``as_completed(with_results=True)``). Between
    results the client sleeps (:func:`_wait_ready`) until one arrives or the open batch is due.
    Returns the runs whose worker died (to run alone) and the client's handling time [s]."""
    from distributed import as_completed

    todo = iter(pending)
    futures: dict[Any, Run] = {}
    ac = as_completed(with_results=True, raise_errors=False)
    width = _window(client)
    t_width = time.monotonic()
    suspects: list[Run] = []
    busy = 0.0

    def top_up() -> None:
        room = width - len(futures)
        if room < min(32, max(1, width // 4)) and futures:
            return                  # submit in chunks: one message for many tasks
        runs = list(itertools.islice(todo, room))
        if not runs:
            return
        fs = client.map(fn, [r.settings for r in runs], [token] * len(runs),
                        [True] * len(runs), key=[f"run-{r.run_id}" for r in runs],
                        retries=1, pure=False)
        for f, r in zip(fs, runs, strict=True):
            futures[f] = r
        ac.update(fs)

    top_up()
    while futures:
        if not ac.has_ready():
            if store.due():
                store.flush()
            _wait_ready(ac, store.seconds_to_due())    # a blocking wait, not a poll
            if ac.has_ready():
                time.sleep(_GATHER_S)
            continue
        t = time.perf_counter()
        for fut, result in ac.next_batch(block=False):
            run = futures.pop(fut)
            res, err = _outcome(fut, result)
            fut.release()
            if err is not None and _killed_worker(err):
                suspects.append(run)
            else:
                handle(run, res, err, client)
        if time.monotonic() - t_width > 5.0:       # workers may have joined or left
            width, t_width = _window(client), time.monotonic()
        top_up()
        busy += time.perf_counter() - t
    return suspects, busy


def _run_alone(client, fn, token, suspects: list[Run], handle) -> float:
    """Run each of ``suspects`` alone on the cluster, one after another: a run whose worker
    dies now is the one that kills it, and is stored as failed."""
    busy = 0.0
    for r in suspects:
        f = client.submit(fn, r.settings, token, True, key=f"run-{r.run_id}-alone", retries=1,
                          pure=False)
        try:
            res, err = f.result(), None
        except Exception as e:
            res, err = None, e
        t = time.perf_counter()
        f.release()
        handle(r, res, err, client)
        busy += time.perf_counter() - t
    return busy


def _local_fmu(spec: CampaignSpec) -> Path | None:
    if spec.fmu is not None:
        return spec.fmu
    if not any(r.settings["plant"]["kind"] == "fmu" for r in spec.runs):
        return None
    from tcp_muscle.experiments.loop import fmu_for

    return fmu_for(spec.model)


def run_one(spec: CampaignSpec, run_id: str, out: str | Path) -> dict[str, Any]:
    """Run one run of ``spec`` alone, in this process (one simulation), writing
    ``track.csv``, ``track.png`` and ``summary.json`` (valid JSON: ``null`` where a number
    is undefined) to ``out``; returns its table row (JSON values, ``None`` for NaN)."""
    from .run import execute_to

    ids = spec.by_id()
    if run_id not in ids:
        raise ValueError(f"--run {run_id!r}: no run of {spec.path.name} has this id "
                         f"({len(ids)} runs)")
    run = ids[run_id]
    res = execute_to(run.settings, _local_fmu(spec), Path(out))
    row = make_row(run, spec, res["metrics"])
    row["settings"] = json.loads(row["settings"])
    return json_safe(row)


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float replaced by ``None`` (strict JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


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
