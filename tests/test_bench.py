"""The bench command's table: every row in the common format, ratios against the baseline."""

from __future__ import annotations

import math

import pytest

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


def test_rows_without_dompc_say_not_run_and_name_the_extra():
    mpc = [r for r in _mpc_sample() if r["name"] != "do-mpc"]
    rows = bench._mpc_rows(mpc, dompc=False)
    missing = [r for r in rows if r["name"].startswith("do-mpc")]
    assert missing, "the do-mpc rows must be listed, as not run"
    for r in missing:
        assert r["value"] is None and r["status"] == "not run"
        assert "bench" in r["note"] and "do-mpc" in r["note"]
    text = bench.format_table(rows)
    assert "not run" in text and "pip install" in text


@pytest.mark.slow
def test_bench_json_without_dompc_checks_first_and_shows_progress(tmp_path):
    """``bench --json`` on a machine without do-mpc: the missing extra is named on stderr
    before any benchmark runs, progress is on stderr, stdout is JSON, no traceback."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    runner = Path(__file__).parent / "fixtures" / "without_dompc.py"
    env = dict(os.environ)
    r = subprocess.run([sys.executable, str(runner), "bench", "--json", "--quick", "--only",
                        "bench_mpc"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    note = r.stderr.find("install the `bench` extra")
    bar = r.stderr.find("bench_mpc")
    assert 0 <= note < bar, r.stderr[:2000]          # checked first, then progress
    assert "100%" in r.stderr                          # progress shown even with --json
    assert "bench_mpc: mpc-gn" in r.stderr             # ... down to each run of a module
    out = json.loads(r.stdout)
    by = {row["name"]: row for row in out["rows"]}
    assert by["do-mpc RMSE (same problem)"]["status"] == "not run"
    assert "bench" in by["do-mpc RMSE (same problem)"]["note"]
    med = by["MPC solve time median (Gauss-Newton + qpOASES)"]
    assert med["value"] > 0 and med["baseline_value"] is None
    rmse = next(v for k, v in by.items() if k.startswith("MPC RMSE"))
    assert 0 < rmse["value"] < rmse["baseline_value"]   # the MPC beats the PID it is run with


@pytest.mark.parametrize("target, value, ratio, expected", [
    ("<= 2x", 9.0, 1.5, "pass"), ("<= 2x", 1.0, 2.5, "FAIL"),       # on the ratio
    ("<= 0.5 PID", 0.01, 0.58, "FAIL"), ("<= 0.5 PID", 0.01, 0.5, "pass"),
    (">= MPC", 0.011, 0.999, "FAIL"), (">= MPC", 0.011, 1.0, "pass"),
    ("0", 0, None, "pass"), ("0", 3, None, "FAIL"),                 # on the value
    ("0.0100+-2%", 0.01019, None, "pass"), ("0.0100+-2%", 0.01021, None, "FAIL"),
    ("< 1e-3", 7.8e-5, None, "pass"), ("< 1e-3", 1e-3, None, "FAIL"),
    ("<= 393.15", 394.0, None, "FAIL"), (">= 1.7", 1.69, 1.69, "FAIL"),
    ("", 1.0, 1.0, ""),
])
def test_verdict_against_each_kind_of_target(target, value, ratio, expected):
    assert bench.verdict(dict(target=target, value=value, ratio=ratio)) == expected


def test_table_has_a_verdict_column_and_says_when_not_comparable():
    rows = [dict(name="fast thing", value=1.0, unit="s", target="<= 2", baseline="",
                 baseline_value=None, ratio=None),
            dict(name="slow thing", value=3.0, unit="s", target="<= 2", baseline="",
                 baseline_value=None, ratio=None)]
    for r in rows:
        r["verdict"] = bench.verdict(r)
    rows[1]["not_comparable"] = bench.comparable(False, load_peak=3.5, cores=2)
    text = bench.format_table(rows)
    assert "verdict" in text.splitlines()[1]
    line = {r["name"]: next(x for x in text.splitlines() if x.startswith(r["name"]))
            for r in rows}
    assert line["fast thing"].rstrip().endswith("pass")
    assert line["slow thing"].rstrip().endswith("FAIL (n/c1)")
    assert "n/c1: not comparable with the target: load average up to 3.5 on 2 cores" in text
    assert bench.comparable(True, 0.0, 2).startswith("--quick")
    assert bench.comparable(False, 1.9, 2) == ""


def test_paired_ratio_cancels_a_machine_that_changes_speed():
    from tcp_muscle.benchmarks.bench_native import paired_ratio

    # a shared host runs at one of two speeds (x1 or x1.6); the true ratio of the two figures
    # is 1.2; the fast phase ended between the two figures of round 2
    base = [200.0 * s for s in (1.6, 1.0, 1.6, 1.6, 1.6)]
    value = [240.0 * s for s in (1.6, 1.6, 1.6, 1.6, 1.6)]
    med, q1, q3 = paired_ratio(value, base)
    assert (med, q1, q3) == pytest.approx((1.2, 1.2, 1.2), rel=1e-12)
    assert min(value) / min(base) == pytest.approx(1.92)   # the ratio of the fastest rounds
    r = paired_ratio([3.0, 2.0, 6.0, 8.0], [1.0, 1.0, 2.0, 2.0])   # ratios 3, 2, 3, 4
    assert r == pytest.approx((3.0, 2.75, 3.25))   # inclusive quartiles of 2, 3, 3, 4
    with pytest.raises(ValueError, match="equally many"):
        paired_ratio([1.0, 2.0], [1.0])


def test_table_shows_the_ratio_range():
    row = dict(name="cycle", value=120.0, unit="ns", target="<= 1.2x", baseline="linear",
               baseline_value=100.0, ratio=1.19, ratio_range=(1.15, 1.22))
    line = bench.format_table([row]).splitlines()[-1]
    assert "ratio IQR 1.15-1.22" in line and "pass" in line
