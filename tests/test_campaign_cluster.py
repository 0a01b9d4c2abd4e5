"""The cluster recipe of docs/campaigns.md, tested: ``dask scheduler`` and two ``dask worker``
processes started on 127.0.0.1 (free ports, no dashboard), a small campaign given the
scheduler's address, one run that SIGKILLs the worker running it and one ``dask worker``
SIGKILLed from outside mid-campaign. Every run is in the table once; only the run that kills
its worker is failed (``KilledWorker``), after one more attempt alone."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tcp_muscle.experiments.campaign import load_spec, run_campaign
from tests.test_campaign import table, write_spec

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    """A scheduler and two workers (each a nanny restarting its worker process), the way the
    docs start them, with the attempts of every run counted in ``attempts/``."""
    from distributed import Client

    attempts = tmp_path / "attempts"
    attempts.mkdir()
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TCP_MUSCLE_TEST_ATTEMPTS": str(attempts),
           "TCP_MUSCLE_TEST_STUB_S": "0.3",
           "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
           "DASK_DISTRIBUTED__SCHEDULER__WORK_STEALING": "False"}
    dask = [sys.executable, "-m", "dask"]        # the `dask` command, of this Python
    procs = []
    logs = []

    def start(args: list[str], name: str) -> subprocess.Popen:
        log = (tmp_path / f"{name}.log").open("w")
        logs.append(log)
        p = subprocess.Popen([*dask, *args], env=env, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True, cwd=tmp_path)
        procs.append(p)
        return p

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
               "--dashboard-address", "127.0.0.1:0"], "scheduler")      # its HTTP server
        workers = [start(["worker", addr, "--host", "127.0.0.1", "--nthreads", "1",
                          "--no-dashboard", "--name", f"w{i}"], f"worker{i}") for i in range(2)]
        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(addr, timeout="2s") as c:
                    c.wait_for_workers(2, timeout=60)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        yield addr, workers, attempts
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
        for log in logs:
            log.close()


@pytest.mark.slow
def test_a_real_cluster_loses_only_the_run_that_kills_its_worker(cluster, tmp_path, capfd):
    from tests.fixtures.campaign_task import killer, killer_run

    addr, workers, attempts = cluster
    def no_traces(data):
        data["campaign"]["worst"] = 0          # no plots: the test is about the table
        return data

    spec = load_spec(write_spec(tmp_path / "spec"), no_traces)
    killed = []

    def kill_second_worker(row, client):
        if not killed and len(list(attempts.iterdir())) >= 4:
            os.killpg(workers[1].pid, signal.SIGKILL)          # the nanny and its worker
            killed.append(workers[1].pid)

    res = run_campaign(spec, tmp_path / "out", scheduler=addr, progress=False, task=killer,
                       on_result=kill_second_worker)
    assert killed, res
    rows = table(tmp_path / "out")
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in spec.runs)
    culprit = [r for r in spec.runs if killer_run(r.settings)]
    assert len(culprit) == 1
    by = {r["run_id"]: r for r in rows}
    bad = by[culprit[0].run_id]
    assert bad["status"] == "failed" and bad["error"].startswith("KilledWorker")
    assert all(r["status"] == "ok" for k, r in by.items() if k != culprit[0].run_id)
    assert res.failed == 1 and res.ran == len(spec.runs)
    # the culprit ran at most twice (with others, then alone), and was alone at least once;
    # the runs that shared a dying worker were run again alone
    assert 1 <= len((attempts / culprit[0].run_id).read_text().split()) <= 2
    assert res.alone >= 2
    # nothing of the cluster's logging reached the user
    err = capfd.readouterr().err
    assert "dashboard" not in err.lower() and "Traceback" not in err
