"""Closed loop against the muscle FMU (``FMUPlant``) and the ``tcp-muscle track`` CLI.

Shortened scenarios keep the module within ~1 min; seeds are fixed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tcp_muscle.cli import main
from tcp_muscle.experiments.loop import run_tracking
from tcp_muscle.model import coil_equilibrium, presets

T_MAX = 393.15
P = presets.paper_3x3()


@pytest.fixture(scope="module")
def fmu(tcp_fmu):
    """The FMU of ``paper_3x3`` (the run's shared build)."""
    return tcp_fmu


def _run(controller, scenario, duration, fmu, **kw):
    return run_tracking(controller, scenario, duration=duration, fmu_path=fmu, png=False,
                        return_trace=True, **kw)


@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_fmu_closed_loop_settles_to_step(controller, fmu):
    s = _run(controller, "step", 20.0, fmu)
    tr = s["_trace"]
    assert s["plant"] == "fmu"
    (st,) = [x for x in s["settling_times"] if x["kind"] == "reference"]
    # stated tolerance: within +-0.005 contraction (0.5 %) in < 8 s, and 1e-3 at the end
    assert st["settling_time"] is not None and st["settling_time"] < 8.0
    assert np.abs(tr.contraction[-10:] - tr.reference[-10:]).max() < 1e-3
    assert s["limit_violations"] == 0 and s["max_temperature"] <= T_MAX


def test_mpc_previews_and_beats_pid_on_step(fmu):
    mpc = _run("mpc", "step", 20.0, fmu)
    pid = _run("pid", "step", 20.0, fmu)
    # the MPC sees the step coming (reference preview) and heats before t = 2 s
    tr = mpc["_trace"]
    assert tr.P[(tr.time > 0.5) & (tr.time < 2.0)].max() > 1.0
    assert mpc["rmse"] < 0.8 * pid["rmse"]


@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_offset_free_after_unannounced_load_step(controller, fmu):
    s = _run(controller, "load_step", 50.0, fmu)          # +50 % load at 30 s, not told
    tr = s["_trace"]
    late = tr.time >= 42.0
    assert np.abs(tr.contraction[late] - tr.reference[late]).max() < 1e-3
    assert abs(np.mean(tr.contraction[late] - tr.reference[late])) < 3e-4
    # the disturbance was real: the error after the step exceeded the settle band
    hit = (tr.time > 30.0) & (tr.time < 32.0)
    assert np.abs(tr.contraction[hit] - tr.reference[hit]).max() > 0.02
    if controller == "mpc":
        # length only, the load estimate shares a steady error with the heat-flow state (the
        # load stays between detected jumps): the estimate lies on the plant's contraction
        # (the library's equilibrium at the estimated T and F), the load within 0.1 N
        c_est = [coil_equilibrium(P, T, F).contraction
                 for T, F in zip(tr.T_est[-20:], tr.F_est[-20:], strict=True)]
        assert np.abs(np.asarray(c_est) - tr.contraction[-20:]).max() < 3e-4
        assert abs(tr.F_est[-1] - 1.4715) < 0.1


def test_mpc_estimator_recovers_wrong_initial_temperature_in_loop(fmu):
    s = _run("mpc", "step", 20.0, fmu, T0=320.0, T0_guess=298.15)
    tr = s["_trace"]
    assert abs(tr.T_est[0] - tr.T[0]) < 5.0          # first iterated update
    assert np.abs(tr.T_est[5:50] - tr.T[5:50]).max() < 1.0
    # later the length alone leaves the split of T and the heat-flow state free: the estimate
    # stays on the plant's contraction, its temperature within a few K
    c_est = [coil_equilibrium(P, T, F).contraction
             for T, F in zip(tr.T_est[-20:], tr.F_est[-20:], strict=True)]
    assert np.abs(np.asarray(c_est) - tr.contraction[-20:]).max() < 3e-4
    assert np.abs(tr.T_est[-20:] - tr.T[-20:]).max() < 3.0


@pytest.mark.slow
def test_unreachable_reference_warns_without_violation(fmu):
    s = _run("mpc", "unreachable", 50.0, fmu)             # asks for +0.12, then a fast drop
    assert s["limit_violations"] == 0
    assert s["max_temperature"] <= T_MAX
    # length only, the heat-balance state costs working range (the estimate's temperature is
    # a few K off along the unobservable direction); with T measured it rides the limit
    assert s["max_temperature"] > T_MAX - 10.0
    sT = _run("mpc", "unreachable", 50.0, fmu, use_temperature=True)
    assert sT["limit_violations"] == 0
    assert T_MAX - 2.0 < sT["max_temperature"] <= T_MAX
    assert any("unreachable" in w for w in s["warnings"])
    assert any("not reached" in w for w in s["warnings"])   # the drop is faster than cooling
    assert s["reference_reachable"] is False


def test_reachable_scenario_has_no_warning(fmu):
    s = _run("mpc", "standard", 30.0, fmu)
    assert s["warnings"] == [] and s["reference_reachable"] is True


@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_cli_track_writes_outputs(controller, fmu, tmp_path, capsys):
    out = tmp_path / controller
    rc = main(["track", "--controller", controller, "--scenario", "standard", "--duration",
               "12", "--load-step", "8:1.47", "--fmu", str(fmu), "--out", str(out)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["controller"] == controller
    summary = json.loads((out / "summary.json").read_text())
    for key in ("rmse", "max_abs_error_settled", "settling_times", "max_temperature",
                "limit_violations", "energy_J", "solve_p50_ms", "solve_p95_ms",
                "solve_max_ms", "warnings"):
        assert key in summary
    assert summary["load_steps"] == [[8.0, 1.47]]
    assert (out / "track.png").stat().st_size > 10_000
    head = (out / "track.csv").read_text().splitlines()
    assert head[0].startswith("time,reference,contraction")
    assert len(head) == 1 + 60


def test_cli_track_reference_csv(fmu, tmp_path, capsys):
    ref = tmp_path / "ref.csv"
    ref.write_text("time,contraction\n0,-0.09\n3,-0.09\n3,-0.03\n10,-0.03\n")
    out = tmp_path / "csv"
    rc = main(["track", "--controller", "pid", "--reference", str(ref), "--duration", "10",
               "--load", "0.981", "--fmu", str(fmu), "--out", str(out)])
    assert rc == 0
    d = np.genfromtxt(out / "track.csv", delimiter=",", names=True)
    assert d["reference"][0] == pytest.approx(-0.09)
    assert d["reference"][-1] == pytest.approx(-0.03)
    assert abs(d["contraction"][-1] + 0.03) < 2e-3
    capsys.readouterr()


@pytest.mark.parametrize("argv, msg", [
    (["--controller", "lqr"], "invalid choice"),
    (["--load-step", "5"], "TIME:N"),
    (["--dt", "0.5"], "dt"),
    (["--reference", "/no/such.csv"], "no such file"),
    (["--load", "-1"], "load"),
])
def test_cli_track_bad_arguments(argv, msg, tmp_path, capsys):
    try:
        rc = main(["track", *argv, "--duration", "1", "--out", str(tmp_path / "x")])
    except SystemExit as e:                       # argparse errors
        rc = e.code
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_library_plant_responds_to_a_load_change_at_once(fmu):
    """The library stand-in and the FMU agree on the sample of a load change (the length of
    an isotonic muscle follows its load instantly; the temperature does not move)."""
    from tcp_muscle.experiments.loop import make_plant
    from tcp_muscle.model import coil_equilibrium
    from tcp_muscle.runtime.library_plant import LibraryPlant

    p = presets.paper_3x3()
    lib = LibraryPlant(p, {"T": 340.0, "F_load": 0.981})
    fm = make_plant("fmu", p, 340.0, 298.15, 0.981, 0.0, 0, fmu)
    try:
        for plant in (lib, fm):
            plant.set_inputs(F_load=1.4715)
            got = plant.read("contraction", "T")
            assert got["T"] == pytest.approx(340.0, abs=1e-9)
            assert got["contraction"] == pytest.approx(
                coil_equilibrium(p, 340.0, 1.4715).contraction, abs=1e-9)
    finally:
        fm.close()


def test_cli_track_bound(fmu, tmp_path, capsys):
    out = tmp_path / "b"
    rc = main(["track", "--scenario", "standard", "--duration", "20", "--bound", "--fmu",
               str(fmu), "--out", str(out)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert printed["rmse_bound"] == summary["rmse_bound"]
    assert 0 < summary["rmse_bound"] <= summary["rmse"] * 1.02
    assert summary["rmse_over_bound"] == pytest.approx(summary["rmse"] / summary["rmse_bound"])
