"""The results table of a campaign, on disk as it grows: a Parquet dataset and a CSV beside it.

``OUT/results/`` is a Parquet dataset: a folder holding only whole ``part-*.parquet`` files
(pyarrow, pandas, polars and DuckDB read the folder, or its ``*.parquet``, as one table, at
any time, also after a kill). Finished runs are gathered in batches: a batch is stored as one
part when it holds :data:`BATCH_ROWS` rows or its first row is :data:`BATCH_SECONDS` old,
and when the campaign ends or stops. A part is written in ``OUT/.campaign/tmp/`` (outside
``results/``), fsynced, then renamed into ``results/``, so a part is whole or absent whatever
stops the process; the batch's lines are appended to ``OUT/results.csv`` (and fsynced) just
before. A killed client loses at most the runs of its open batch, which the next call runs
again.

When more than :data:`MERGE_PARTS` parts of a session accumulate they are merged into one,
part by part (the memory of one part). Rows are keyed by ``run_id``; when an id occurs more
than once (a run redone with ``retry_failed``, a kill between a part and the CSV) the last
written row counts. :meth:`ResultStore.compact` rewrites the dataset as 16 parts
``part-0-<h>.parquet``, one per first hex digit of the id, each sorted by ``run_id`` (so the
folder read in name order is sorted), with one row per id, and the CSV from them; it streams:
one pass over the parts into 16 buckets, then one bucket at a time.

:meth:`ResultStore.index` reads once, at the start, the few columns the client needs per
stored run (id, status, controller, the ranked metrics), never the whole rows.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

#: a batch is stored as one part at this many rows ...
BATCH_ROWS = 500
#: ... or when its first row is this old [s]
BATCH_SECONDS = 10.0
#: a session's parts are merged into one when there are more than this many
MERGE_PARTS = 32
#: the columns :meth:`ResultStore.index` reads
INDEX_COLUMNS = ("run_id", "status", "controller", "rmse", "temperature_margin")

_HEX = "0123456789abcdef"


def _arrow_type(column: str, kinds: dict[str, str]) -> pa.DataType:
    return {"str": pa.string(), "int": pa.int64(), "bool": pa.bool_(),
            "float": pa.float64()}[kinds[column]]


def _fsync_replace(tmp: Path, target: Path) -> None:
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, target)


class ResultStore:
    """The results of one ``--out`` folder.

    Parameters
    ----------
    out : Path
        The campaign's output folder.
    columns : sequence of str
        The table's columns, in order (``run_id`` first).
    kinds : dict
        Each column's kind: ``"str"``, ``"int"``, ``"bool"`` or ``"float"``.
    batch_rows, batch_seconds : int, float
        When a batch is stored (:data:`BATCH_ROWS`, :data:`BATCH_SECONDS`).

    Opening a store removes what a killed process may have left: temporary files in
    ``OUT/.campaign/tmp/`` and, from older versions, in ``results/``.
    """

    def __init__(self, out: Path, columns: Sequence[str], kinds: dict[str, str],
                 batch_rows: int = BATCH_ROWS, batch_seconds: float = BATCH_SECONDS):
        self.out = Path(out)
        self.parts = self.out / "results"
        self.csv = self.out / "results.csv"
        self.tmp = self.out / ".campaign" / "tmp"
        self.columns = list(columns)
        self.kinds = dict(kinds)
        self.schema = pa.schema([(c, _arrow_type(c, kinds)) for c in self.columns])
        self.batch_rows = int(batch_rows)
        self.batch_seconds = float(batch_seconds)
        self._seq = 0
        self._stamp = time.time_ns()
        self._batch: list[dict[str, Any]] = []
        self._batch_t0 = 0.0
        self._session_parts: list[Path] = []
        self._clean()

    def _clean(self) -> None:
        if self.tmp.is_dir():
            shutil.rmtree(self.tmp, ignore_errors=True)
        if self.parts.is_dir():
            for f in self.parts.iterdir():
                if f.name.startswith(".") and f.name.endswith(".tmp"):
                    f.unlink(missing_ok=True)

    # ---------------------------------------------------------------- reading
    def part_files(self) -> list[Path]:
        """The part files, in the order they were written (the name order)."""
        return sorted(self.parts.glob("part-*.parquet")) if self.parts.is_dir() else []

    def index(self) -> dict[str, tuple[Any, ...]]:
        """Per stored ``run_id``: ``(status, controller, rmse, temperature_margin)`` of its
        last written row; reads only these columns."""
        out: dict[str, tuple[Any, ...]] = {}
        for f in self.part_files():
            t = pq.read_table(f, columns=list(INDEX_COLUMNS))
            cols = [t.column(c).to_pylist() for c in INDEX_COLUMNS]
            for rid, *rest in zip(*cols, strict=True):
                out[rid] = tuple(rest)
        return out

    def read(self, columns: Sequence[str] | None = None,
             ids: set[str] | None = None) -> pa.Table:
        """The stored table (one row per id, the last written), optionally only ``columns``
        and the rows of ``ids``."""
        cols = list(columns) if columns is not None else self.columns
        need = cols if "run_id" in cols else ["run_id", *cols]
        tables = []
        for f in self.part_files():
            t = pq.read_table(f, columns=need)
            if ids is not None:
                t = t.filter(pc.is_in(t.column("run_id"), pa.array(sorted(ids), pa.string())))
            tables.append(t)
        if not tables:
            return pa.Table.from_pylist([], schema=pa.schema(
                [self.schema.field(c) for c in need]))
        return _last_per_id(pa.concat_tables(tables)).select(cols)

    # ---------------------------------------------------------------- writing
    def _new_name(self) -> str:
        self._seq += 1
        return f"part-1-{self._stamp:020d}-{self._seq:08d}.parquet"

    def _tmp_path(self, name: str) -> Path:
        self.tmp.mkdir(parents=True, exist_ok=True)
        return self.tmp / name

    def _typed(self, row: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for c in self.columns:
            v = row.get(c)
            if v is not None and self.kinds[c] == "float":
                v = float(v)
            out[c] = v
        return out

    def _csv_cell(self, v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return ""
        return repr(v) if isinstance(v, float) else str(v)

    def start_csv(self) -> None:
        """Keep ``results.csv`` when its header is this campaign's columns (then rows are
        appended to it); else write it afresh from the stored parts."""
        if self.csv.is_file():
            with self.csv.open(newline="") as fh:
                header = next(csv.reader(fh), None)
            if header == self.columns:
                return
        self._rewrite_csv(self._iter_tables(self.part_files()))

    def _iter_tables(self, files: Sequence[Path]) -> Iterator[pa.Table]:
        for f in files:
            yield pq.read_table(f)

    def _rewrite_csv(self, tables: Iterator[pa.Table]) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        tmp = self._tmp_path("results.csv")
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for t in tables:
                for r in t.select(self.columns).to_pylist():
                    w.writerow([self._csv_cell(r.get(c)) for c in self.columns])
        _fsync_replace(tmp, self.csv)

    def append(self, row: dict[str, Any]) -> None:
        """Add one finished run to the open batch; stores the batch when it is full or old."""
        if not self._batch:
            self._batch_t0 = time.monotonic()
        self._batch.append(row)
        if len(self._batch) >= self.batch_rows or self.due():
            self.flush()

    def due(self) -> bool:
        """Whether the open batch is older than ``batch_seconds``."""
        return bool(self._batch) and time.monotonic() - self._batch_t0 >= self.batch_seconds

    def seconds_to_due(self) -> float | None:
        """Time until the open batch is due [s] (0 when it is; None when no batch is open)."""
        if not self._batch:
            return None
        return max(0.0, self.batch_seconds - (time.monotonic() - self._batch_t0))

    def flush(self) -> None:
        """Store the open batch: its CSV lines (fsynced), then one Parquet part."""
        if not self._batch:
            return
        rows, self._batch = self._batch, []
        self.out.mkdir(parents=True, exist_ok=True)
        with self.csv.open("a", newline="") as fh:
            w = csv.writer(fh)
            for row in rows:
                w.writerow([self._csv_cell(row.get(c)) for c in self.columns])
            fh.flush()
            os.fsync(fh.fileno())
        name = self._new_name()
        tmp = self._tmp_path(name)
        table = pa.Table.from_pylist([self._typed(r) for r in rows], schema=self.schema)
        pq.write_table(table, tmp)
        self.parts.mkdir(parents=True, exist_ok=True)
        _fsync_replace(tmp, self.parts / name)
        self._session_parts.append(self.parts / name)
        if len(self._session_parts) > MERGE_PARTS:
            self._merge_session_parts()

    def _merge_session_parts(self) -> None:
        """Merge this session's parts into one, streaming (one part in memory)."""
        files = list(self._session_parts)
        # sorts right after the last merged part, before any later one
        name = files[-1].name.replace(".parquet", "m.parquet")
        tmp = self._tmp_path(name)
        with pq.ParquetWriter(tmp, self.schema) as w:
            for f in files:
                w.write_table(pq.read_table(f))
        _fsync_replace(tmp, self.parts / name)
        for f in files:
            f.unlink()
        self._session_parts = []

    def compact(self, fill: Callable[[pa.Table], pa.Table] | None = None) -> None:
        """Rewrite the dataset as one part per first hex digit of the id, each sorted by
        ``run_id`` with one row per id, and the CSV from them. ``fill(table)``, if given,
        returns each bucket's table with columns filled in (the derived ones).

        Streams: one pass over the parts into 16 bucket files (in ``OUT/.campaign/tmp/``),
        then one bucket at a time in memory."""
        self.flush()
        old = self.part_files()
        seq_field = pa.field("_seq", pa.int64())
        schema = self.schema.append(seq_field)
        writers: dict[str, pq.ParquetWriter] = {}
        n = 0
        try:
            for f in old:
                t = pq.read_table(f).select(self.columns)
                t = t.append_column(seq_field, pa.array(range(n, n + t.num_rows), pa.int64()))
                n += t.num_rows
                first = pc.utf8_slice_codeunits(t.column("run_id"), 0, 1)
                for h in _HEX:
                    part = t.filter(pc.equal(first, h))
                    if part.num_rows:
                        if h not in writers:
                            writers[h] = pq.ParquetWriter(self._tmp_path(f"bucket-{h}.parquet"),
                                                          schema)
                        writers[h].write_table(part)
        finally:
            for w in writers.values():
                w.close()
        new = []
        for h in _HEX:
            if h not in writers:
                continue
            t = pq.read_table(self.tmp / f"bucket-{h}.parquet")
            t = _last_per_id(t).drop_columns(["_seq"])
            if fill is not None:
                t = fill(t)
            name = f"part-0-{h}.parquet"
            tmp = self._tmp_path(name)
            pq.write_table(t.select(self.columns).cast(self.schema), tmp)
            (self.tmp / f"bucket-{h}.parquet").unlink()
            self.parts.mkdir(parents=True, exist_ok=True)
            _fsync_replace(tmp, self.parts / name)
            new.append(self.parts / name)
        for f in old:
            if f not in new:
                f.unlink()
        self._session_parts = []
        self._rewrite_csv(self._iter_tables(new))


def _last_per_id(t: pa.Table) -> pa.Table:
    """``t`` sorted by ``run_id`` with the last row (in table order, or by ``_seq`` when it
    has that column) of each id."""
    if t.num_rows == 0:
        return t
    if "_seq" not in t.column_names:
        t = t.append_column("_order", pa.array(range(t.num_rows), pa.int64()))
        key = "_order"
    else:
        key = "_seq"
    t = t.sort_by([("run_id", "ascending"), (key, "descending")])
    ids = t.column("run_id")
    keep = pc.not_equal(ids[1:], ids[:-1])
    mask = pa.concat_arrays([pa.array([True]), keep.combine_chunks()])
    t = t.filter(mask)
    return t.drop_columns(["_order"]) if key == "_order" else t
