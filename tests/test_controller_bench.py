"""The controller FMU's benchmark measures the controller's real work: the C driver replaying
the standard scenario's recorded inputs gives the Python PID's commands (no timing asserted
here; the figures are rows of ``tcp-muscle bench``)."""

from __future__ import annotations

import math

from tcp_muscle.benchmarks import bench_controller_fmu as bc
from tcp_muscle.benchmarks.suite import BENCHMARKS


def test_the_replay_gives_the_python_pids_commands(tmp_path):
    rec = bc.record_standard()
    n = len(rec["length"])
    assert n == 1200 and len(rec["u"]) == n            # 240 s at 0.2 s, one command each
    from tcp_muscle.controllers.controller_fmu import build_pid_fmu

    fmu = build_pid_fmu(tmp_path / "c" / "Controller.fmu", rec["controller"], 3)
    out = bc.step_times(fmu, bc.write_inputs(rec, tmp_path / "in.txt"), n, tmp_path)
    # one pass of the recording: the same inputs, so the same commands (equal to 1e-9 each)
    assert math.isclose(out["sum"], float(rec["u"].sum()), rel_tol=0, abs_tol=n * 1e-9)
    assert out["p50_ns"] > 0 and out["p99_ns"] >= out["p50_ns"]
    assert out["rss_1e3_kb"] > 0 and out["rss_end_kb"] >= out["rss_1e3_kb"]


def test_rows_are_in_the_common_format_with_in_run_ratios(monkeypatch):
    assert "bench_controller_fmu" in BENCHMARKS
    """The rows' arithmetic on given measurements (the recording, the build and the driver
    replaced): ratios are the Python PID's time over the FMU's, RSS end over RSS at 1e3."""
    import numpy as np

    import tcp_muscle.controllers.controller_fmu as cf

    rec = dict(length=[0.11], contraction_ref=[0.0], u=[0.0], controller=None,
               seconds=np.array([1e-4, 3e-4]))
    monkeypatch.setattr(bc, "record_standard", lambda: rec)
    monkeypatch.setattr(cf, "build_pid_fmu", lambda *a, **k: None)
    monkeypatch.setattr(bc, "mpc_rows", lambda quick=False: [])   # the MPC's rows: their own
    monkeypatch.setattr(bc, "step_times", lambda *a, **k: dict(
        p50_ns=2000.0, p99_ns=4000.0, rss_1e3_kb=2000.0, rss_end_kb=2100.0, sum=0.0))
    rows = {r["name"]: r for r in bc.run(quick=True)}
    p50 = rows["controller FMU doStep p50 (PID, C driver)"]
    assert math.isclose(p50["ratio"], p50["baseline_value"] / p50["value"])
    assert math.isclose(p50["baseline_value"], 200.0)   # median of the Python times [us]
    rss = next(r for k, r in rows.items() if "peak RSS" in k)
    assert math.isclose(rss["ratio"], 2100.0 / 2000.0)
    for r in rows.values():
        assert {"name", "value", "unit", "target", "baseline", "baseline_value", "ratio"} <= set(r)
