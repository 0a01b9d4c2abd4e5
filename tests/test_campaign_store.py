"""The campaign's table on disk and the client's bookkeeping, without a cluster: batched parts,
streaming compaction (one row per id, sorted), the folder read by pyarrow, pandas, polars and
DuckDB at any time (also after the writing process is SIGKILLed), and the bounded ranking of
the worst runs equal to a full sort."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tcp_muscle.experiments.campaign.report import TraceKeeper, worst
from tcp_muscle.experiments.campaign.store import ResultStore

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ["run_id", "controller", "status", "rmse", "temperature_margin", "seed"]
KINDS = {"run_id": "str", "controller": "str", "status": "str", "rmse": "float",
         "temperature_margin": "float", "seed": "int"}


def row(i: int, rmse: float | None = None) -> dict:
    rid = f"{(i * 2654435761) % 2 ** 64:016x}"
    return {"run_id": rid, "controller": "mpc" if i % 2 else "pid", "status": "ok",
            "rmse": float(i) / 10 if rmse is None else rmse, "temperature_margin": -float(i),
            "seed": i}


def read_all(folder: Path) -> dict[str, int]:
    """The number of rows each reader the docs name finds in ``folder`` (as the docs say)."""
    import duckdb
    import pandas as pd
    import polars as pl

    return {"pyarrow": pq.read_table(folder).num_rows,
            "pandas": len(pd.read_parquet(folder)),
            "polars": pl.read_parquet(folder).height,
            "duckdb": duckdb.sql(f"select count(*) from read_parquet('{folder}/*.parquet')")
            .fetchall()[0][0]}


def test_batches_merge_and_compact_to_one_sorted_row_per_id(tmp_path, monkeypatch):
    import tcp_muscle.experiments.campaign.store as store_mod

    monkeypatch.setattr(store_mod, "MERGE_PARTS", 4)
    s = ResultStore(tmp_path, COLUMNS, KINDS, batch_rows=3, batch_seconds=1e9)
    for i in range(20):
        s.append(row(i))
    assert len(s.part_files()) <= 4 + 1 and s._batch             # merged; 2 rows still open
    s.flush()
    s.append(row(3, rmse=99.0))                                   # an id written again
    s.flush()
    idx = ResultStore(tmp_path, COLUMNS, KINDS).index()
    assert len(idx) == 20 and idx[row(3)["run_id"]][2] == 99.0    # the last row counts
    s.compact()
    files = s.part_files()
    assert all(f.name.startswith("part-0-") for f in files)
    t = pq.read_table(tmp_path / "results")
    ids = t.column("run_id").to_pylist()
    assert ids == sorted(row(i)["run_id"] for i in range(20))     # sorted, once each
    assert dict(zip(ids, t.column("rmse").to_pylist(), strict=True))[row(3)["run_id"]] == 99.0
    with (tmp_path / "results.csv").open() as fh:
        assert [x.split(",")[0] for x in fh.read().splitlines()[1:]] == ids
    assert set(read_all(tmp_path / "results").values()) == {20}
    assert not any((tmp_path / ".campaign" / "tmp").iterdir())


WRITER = """
import sys, time
sys.path.insert(0, {root!r})
from tests.test_campaign_store import COLUMNS, KINDS, row
from tcp_muscle.experiments.campaign.store import ResultStore
s = ResultStore({out!r}, COLUMNS, KINDS, batch_rows=1)
i = 0
while True:
    s.append(row(i))
    i += 1
"""


def test_every_reader_opens_the_folder_after_the_writer_is_killed(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", WRITER.format(root=str(ROOT), out=str(out))])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and len(
                list((out / "results").glob("*.parquet")) if (out / "results").is_dir()
                else []) < 40:
            time.sleep(0.02)
        assert proc.poll() is None, "the writer stopped"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    # a leftover of an older version inside results/ is removed when the store opens
    (out / "results" / ".part-x.parquet.tmp").write_bytes(b"PAR1 half")
    assert {p.name for p in (out / "results").iterdir()} - {".part-x.parquet.tmp"}
    s = ResultStore(out, COLUMNS, KINDS)
    assert all(p.suffix == ".parquet" for p in (out / "results").iterdir())
    counts = read_all(out / "results")
    assert len(set(counts.values())) == 1 and counts["pyarrow"] >= 40, counts
    assert len(s.index()) == s.read().num_rows <= counts["pyarrow"]   # merges: an id twice


def test_bounded_ranking_keeps_the_worst_runs_per_controller_like_a_full_sort(tmp_path):
    class Spec:
        worst = 3

        def by_id(self):
            return {}

    rng = random.Random(4)
    keeper = TraceKeeper(Spec(), tmp_path, {})
    rows = {}
    for i in range(2000):
        r = row(i, rmse=rng.choice([0.1, 0.2, 0.3, rng.random()]))   # many ties
        r["temperature_margin"] = rng.choice([-1.0, float("nan"), rng.uniform(-5, 5)])
        if i % 97 == 0:
            r["status"] = "failed"
        rows[r["run_id"]] = r
        keeper.offer(r, None)
    for c in ("mpc", "pid"):
        mine = {k: v for k, v in rows.items() if v["controller"] == c}
        for metric in ("rmse", "temperature_margin"):
            assert keeper.kept(metric, c) == worst(mine, metric, 3)
    # the same from the stored index (a resumed campaign)
    index = {k: (r["status"], r["controller"], r["rmse"], r["temperature_margin"])
             for k, r in rows.items()}
    again = TraceKeeper(Spec(), tmp_path, index)
    assert again.heaps == keeper.heaps


@pytest.mark.parametrize("n", [0, 1])
def test_empty_and_single_row_stores_compact(tmp_path, n):
    s = ResultStore(tmp_path, COLUMNS, KINDS)
    for i in range(n):
        s.append(row(i))
    s.compact()
    assert len(s.index()) == n and s.read().num_rows == n
