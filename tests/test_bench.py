"""The bench command's table: every row in the common format, ratios against the baseline."""

from __future__ import annotations

import math

from tcp_muscle.benchmarks import suite as bench


def _fmu_sample():
    rows = []
    for sc, (t, o) in {"heating": (0.6, 0.9), "idle": (0.4, 0.2)}.items():
        rows.append(dict(scenario=sc, fmu="trivial", wall_s=t, cycle_outputs_us=20.0))
        rows.append(dict(scenario=sc, fmu="tcp-muscle", wall_s=o, cycle_outputs_us=30.0))
        rows.append(dict(scenario=sc, fmu="ratio", wall_s=o / t, cycle_outputs_us=1.5))
    return rows


def _mpc_sample():
    base = dict(scenario_s=100.0, limit_violations=0, solve_p95_ms=2.0)
    return [dict(name="pid", rmse=0.02, solve_p50_ms=0.03, **base),
            dict(name="mpc-gn", rmse=0.011, solve_p50_ms=1.0, **base),
            dict(name="do-mpc", rmse=0.011, solve_p50_ms=80.0, **{**base, "solve_p95_ms": 120.0}),
            dict(name="mpc-ipopt", rmse=0.011, solve_p50_ms=140.0, **base)]


def test_adapters_give_common_rows_with_ratios():
    rows = bench._fmu_rows(_fmu_sample()) + bench._mpc_rows(_mpc_sample())
    for r in rows:
        assert {"name", "value", "unit", "target", "baseline", "baseline_value", "ratio"} <= set(r)
        if r["ratio"] is not None and r["baseline"] in ("trivial 1-state FMU, same vars",):
            assert math.isclose(r["ratio"], r["value"] / r["baseline_value"])
    by = {r["name"]: r for r in rows}
    assert math.isclose(by["FMU ME 1000 s, output 0.1 s (heating)"]["ratio"], 1.5)
    med = by["MPC solve time median (Gauss-Newton + qpOASES)"]
    assert math.isclose(med["ratio"], 80.0)          # do-mpc / ours: speed-up
    rmse = next(r for r in rows if r["name"].startswith("MPC RMSE"))
    assert math.isclose(rmse["ratio"], 0.011 / 0.02)


def test_table_names_the_machine_and_every_row():
    rows = bench._fmu_rows(_fmu_sample()) + bench._mpc_rows(_mpc_sample())
    text = bench.format_table(rows)
    assert text.splitlines()[0].startswith("machine: ")
    assert "cores" in text.splitlines()[0]
    for r in rows:
        assert r["name"][:46] in text
