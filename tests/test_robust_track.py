"""Tracking that holds on a muscle unlike the controller's model: plant FMUs built from
perturbed parameters, the strain limit, ambient changes, plant errors, and the metrics on
constructed traces with known answers. Runs are short; seeds fixed."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tcp_muscle.controllers.limits import StrainLimit, strain_temperature
from tcp_muscle.experiments.loop import (
    ARRAYS,
    LibraryPlant,
    Trace,
    fmu_params,
    run_tracking,
    summarize,
)
from tcp_muscle.model import coil_equilibrium, presets
from tcp_muscle.model.coil import surface_strain
from tests.fixtures.fmu_builds import built

T_MAX = 393.15
P = presets.paper_3x3()


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fmu_cache")


@pytest.fixture(scope="module")
def plants():
    """Every plant FMU of the module, built before any runs (a run imports the FMU's bundled
    packages into this interpreter) and shared with the other modules of the test run
    (``tests.fixtures.fmu_builds``): nominal; ``hot`` cools 30 % worse than the controller's
    model (heats more easily); ``cool`` cools 40 % better; ``weak`` has a strain limit of
    0.08 where the controller believes 0.1; ``fast`` has 30 % less heat capacity (a faster
    thermal response); ``tight`` a 10 % smaller coil radius (less contraction per K)."""
    return {"nominal": built(params=P),
            "fast": built(params=dataclasses.replace(P, specific_heat=0.7 * P.specific_heat)),
            "tight": built(params=dataclasses.replace(P, coil_radius=0.9 * P.coil_radius)),
            "hot": built(params=dataclasses.replace(P, h_conv=0.7 * P.h_conv)),
            "cool": built(params=dataclasses.replace(P, h_conv=1.4 * P.h_conv)),
            "weak": built(params=dataclasses.replace(P, strain_limit=0.08))}


@pytest.fixture(scope="module")
def fmu(plants):
    return plants["nominal"]


@pytest.fixture(scope="module")
def fmu_hot(plants):
    return plants["hot"]


@pytest.fixture(scope="module")
def fmu_cool(plants):
    return plants["cool"]


@pytest.fixture(scope="module")
def fmu_weak(plants):
    return plants["weak"]


def _run(controller, scenario, duration, fmu, **kw):
    return run_tracking(controller, scenario, duration=duration, fmu_path=fmu, png=False,
                        return_trace=True, **kw)


# ------------------------------------------------------------------------------ strain limit
def test_strain_temperature_is_the_library_limit():
    for F in (2.2, 2.5, 3.0, 4.0):
        T = strain_temperature(P, F, 298.15, T_MAX, tol=1e-4)
        assert 298.15 < T < T_MAX
        below = surface_strain(P, coil_equilibrium(P, T - 0.01, F))
        assert below <= P.strain_limit
        with pytest.raises(Exception, match="strain"):
            coil_equilibrium(P, T + 0.05, F)
    assert strain_temperature(P, 1.0, 298.15, T_MAX) == T_MAX     # light load: no limit
    table = StrainLimit(P, 298.15, T_MAX, fraction=1.0)
    for F in (2.3, 3.3):       # interpolation between grid loads is on the safe side
        assert table.temperature(F) <= strain_temperature(P, F, 298.15, T_MAX) + 1e-3


def test_strain_constraint_keeps_a_heavy_load_run_alive(fmu):
    """Under 2.5 N the strain limit is reached at about 381 K, below T_max: told the limit, the
    MPC stays under it; without it the plant fails and the run ends with a plant error."""
    s = _run("mpc", "unreachable", 20.0, fmu, load=2.5)
    assert s["status"] == "ok" and len(s["_trace"].time) == 100
    assert s["max_temperature"] < strain_temperature(P, 2.5, 298.15, T_MAX)
    assert any("strain limit" in w for w in s["warnings"])
    off = _run("mpc", "unreachable", 20.0, fmu, load=2.5, strain_limit=False)
    assert off["status"] == "plant_error"
    assert off["plant_error"]["limit"] == "strain_limit"
    assert 0 < len(off["_trace"].time) < 100
    assert "t = " in off["error"] and "2.5 N" in off["error"]


def test_pid_strain_guard(fmu):
    s = _run("pid", "unreachable", 20.0, fmu, load=2.5)
    assert s["status"] == "ok"
    assert s["strain_guard_contraction"] < 0.12
    assert s["max_temperature"] < strain_temperature(P, 2.5, 298.15, T_MAX)


def test_plant_error_summary_and_outputs(fmu_weak, tmp_path):
    """The plant's strain limit is lower than the controller believes: the plant fails, the
    run writes what it recorded and says which limit, when and at what values."""
    s = run_tracking("pid", "unreachable", out_dir=tmp_path, duration=20.0, load=2.0,
                     fmu_path=fmu_weak)
    assert s["status"] == "plant_error"
    pe = s["plant_error"]
    assert pe["limit"] == "strain_limit" and "0.08" in pe["message"]
    n = len(np.genfromtxt(tmp_path / "track.csv", delimiter=",", names=True))
    assert 0 < n < 100
    assert pe["time"] == pytest.approx((n - 1) * 0.2)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "plant_error" and summary["error"] == s["error"]
    assert (tmp_path / "track.png").stat().st_size > 10_000
    # the summary's model is the plant's (read from the FMU), not the controller's
    assert summary["warnings_model"].startswith("plant")


def test_fmu_params_round_trip(fmu_hot):
    q = fmu_params(fmu_hot)
    assert q == dataclasses.replace(P, h_conv=0.7 * P.h_conv)


# ------------------------------------------------------------------------------ mismatch
def test_limit_holds_for_a_plant_that_heats_more_easily(fmu_hot):
    """With the temperature measured, the heat-flow state makes the limit hold for the plant;
    the two-state filter with a fixed temperature noise (every steady error booked to the
    load, the measured T trusted little, and without the reaction to inconsistent
    measurements) overshoots on the same run."""
    s = _run("mpc", "unreachable", 30.0, fmu_hot, use_temperature=True)
    assert s["limit_violations"] == 0 and s["max_temperature"] <= T_MAX
    assert s["max_temperature"] > T_MAX - 3.0
    old = _run("mpc", "unreachable", 30.0, fmu_hot, use_temperature=True,
               estimator={"heat_disturbance": False, "q_T_rel": 0.0, "monitor": False})
    assert old["limit_violations"] > 0


def test_offset_free_on_a_plant_that_cools_better(fmu_cool):
    """h_conv x1.4: with T measured, no steady offset after the unannounced load step."""
    s = _run("mpc", "load_step", 60.0, fmu_cool, use_temperature=True)
    tr = s["_trace"]
    late = tr.time >= 45.0
    e = tr.contraction[late] - tr.reference[late]
    assert abs(e.mean()) < 1e-3 and np.abs(e).max() < 3e-3
    hit = (tr.time > 30.0) & (tr.time < 32.0)
    assert np.abs(tr.contraction[hit] - tr.reference[hit]).max() > 0.02


# the tracking loop's earlier tuning: a load random walk 10x larger, a heat-flow one 5x
# smaller, no
# rate-proportional temperature noise, no load prior
OLD_LENGTH_ONLY = {"q_F": 0.003, "q_d": 0.004, "q_T_rel": 0.0, "load_prior_sigma": 0.0}


@pytest.mark.slow
def test_length_only_fast_plant_not_worse_than_pid(plants):
    """Heat capacity x0.7, length only: the first heating transient runs faster than the
    model's. Without the rate-proportional temperature noise the filter books it to the load
    (and the load's random walk keeps it there), believes the muscle hotter than it is and
    stops short: a steady offset, RMSE above the PID's. With it, the MPC beats the PID."""
    fast = plants["fast"]
    new = _run("mpc", "standard", 60.0, fast)
    pid = _run("pid", "standard", 60.0, fast)
    old = _run("mpc", "standard", 60.0, fast, estimator=OLD_LENGTH_ONLY)
    assert new["rmse"] < pid["rmse"] < old["rmse"]
    tr = new["_trace"]
    late = (tr.time > 50.0) & (tr.time < 60.0)          # hold of +0.04 from 35 s
    assert abs((tr.contraction[late] - tr.reference[late]).mean()) < 1e-3


def test_length_only_limit_margin_on_a_tighter_coil(plants):
    """Coil radius x0.9, length only, unreachable reference: the plant contracts less per K
    than the model, which no single length can tell from a lighter load. Keeping the load
    nearly constant between detected jumps holds the plant within T_max + 2 K (it was 8 K
    over with the earlier tuning)."""
    tight = plants["tight"]
    s = _run("mpc", "unreachable", 30.0, tight)
    assert s["max_temperature"] <= T_MAX + 2.0
    old = _run("mpc", "unreachable", 30.0, tight, estimator=OLD_LENGTH_ONLY)
    assert old["max_temperature"] > T_MAX + 5.0


@pytest.mark.parametrize("use_temperature", [False, True])
def test_offset_free_after_unannounced_ambient_step(fmu, use_temperature):
    """Ambient +20 K at 30 s, not told: the heat-flow state takes it up; no steady offset."""
    s = _run("mpc", "ambient_step", 70.0, fmu, use_temperature=use_temperature)
    tr = s["_trace"]
    assert tr.T_amb[0] == 298.15 and tr.T_amb[-1] == 318.15
    late = tr.time >= 55.0
    e = tr.contraction[late] - tr.reference[late]
    assert abs(e.mean()) < 1e-3
    assert s["limit_violations"] == 0
    # the disturbance was real: holding the same temperature at 20 K warmer ambient takes
    # G x 20 K less power (lumped heat balance)
    from tcp_muscle.model import thermal

    early, later = (tr.time > 20.0) & (tr.time < 30.0), tr.time >= 55.0
    drop = tr.P[early].mean() - tr.P[later].mean()
    assert drop == pytest.approx(thermal.conductance(P) * 20.0, rel=0.1)


# ------------------------------------------------------------------------------ metrics
def _trace(t, r, y, T=None, F=0.981, Ta=298.15):
    n = len(t)
    cols = {k: np.full(n, np.nan) for k in ARRAYS}
    cols.update(time=t, reference=r, contraction=y, T=np.full(n, 320.0) if T is None else T,
                P=np.zeros(n), F_load=np.full(n, F), T_amb=np.broadcast_to(Ta, (n,)).copy())
    return Trace(**cols)


def test_settled_error_is_not_capped_by_the_band():
    """A steady offset of 0.0385 after a step is the settled error (the old definition, which
    called every out-of-band sample a transition, reported < 0.005)."""
    dt = 0.2
    t = np.arange(0, 60, dt)
    r = np.where(t < 10, -0.05, 0.0)
    y = r + np.where(t < 10, 0.0, 0.0385)
    s = summarize(_trace(t, r, y), T_MAX, 4.5, dt, P)
    assert s["max_abs_error_settled"] == pytest.approx(0.0385)
    holds = {h["start"]: h["mean_error"] for h in s["hold_offsets"]}
    assert holds[10.0] == pytest.approx(0.0385)
    assert s["max_hold_offset"] == pytest.approx(0.0385)
    # the settling time of a step never reached is None
    (st,) = s["settling_times"]
    assert st["time"] == pytest.approx(10.0) and st["settling_time"] is None


def test_settled_window_excludes_transients_only():
    """A 1 s spike right after a step is transition; the same spike 20 s later is settled."""
    dt = 0.2
    t = np.arange(0, 60, dt)
    r = np.where(t < 10, -0.05, 0.0)
    spike = lambda a: np.where((t >= a) & (t < a + 1), 0.01, 0.0)   # noqa: E731
    s1 = summarize(_trace(t, r, r + spike(10.0)), T_MAX, 4.5, dt, P)
    s2 = summarize(_trace(t, r, r + spike(30.0)), T_MAX, 4.5, dt, P)
    assert s1["max_abs_error_settled"] == pytest.approx(0.0, abs=1e-15)
    assert s2["max_abs_error_settled"] == pytest.approx(0.01)
    mid = (t >= 10 + 50 / 3) & (t < 10 + 100 / 3)
    assert s2["max_hold_offset"] == pytest.approx(0.01 * ((t >= 30) & (t < 31) & mid).sum()
                                                  / mid.sum())


def test_reachability_uses_the_actual_ambient():
    """The contraction at 298.15 K is reachable, but not below a 318.15 K ambient."""
    dt = 0.2
    t = np.arange(0, 20, dt)
    c_amb = coil_equilibrium(P, 298.15, 0.981).contraction
    r = np.full(t.size, c_amb + 1e-3)
    s_cold = summarize(_trace(t, r, r), T_MAX, 4.5, dt, P)
    s_hot = summarize(_trace(t, r, r, Ta=318.15), T_MAX, 4.5, dt, P,
                      ambient_steps=[(0.0, 318.15)])
    assert not any("below" in w for w in s_cold["warnings"])
    assert any("below the contraction at ambient" in w for w in s_hot["warnings"])


# ------------------------------------------------------------------------------ interfaces
def test_protocols_are_implemented(fmu):
    from tcp_muscle.controllers.estimator import EKF
    from tcp_muscle.controllers.protocols import Controller, Estimator, Plant
    from tcp_muscle.experiments.loop import make_controller, make_plant

    lib = LibraryPlant(P)
    fm = make_plant("fmu", P, 298.15, 298.15, 0.981, 0.0, 0, fmu)
    try:
        assert isinstance(lib, Plant) and isinstance(fm, Plant)
    finally:
        fm.close()
    assert isinstance(EKF(P), Estimator)
    for name in ("mpc", "pid"):
        assert isinstance(make_controller(name, P), Controller)
    assert not isinstance(object(), Plant)


# ------------------------------------------------------------------------------ CLI
def _cli(*argv, env_cache):
    """``tcp-muscle track`` in a child process (what a user runs: the exit code, the FMU's log
    kept off the terminal)."""
    env = dict(os.environ, TCP_MUSCLE_CACHE=str(env_cache))
    return subprocess.run([sys.executable, "-m", "tcp_muscle.cli", "track", *argv],
                          capture_output=True, text=True, env=env, check=False)


def _cli_here(capsys, *argv):
    """``tcp-muscle track`` called in this process (``cli.main.main``, argparse's exit caught):
    the same return code and output as the child process of :func:`_cli`, without its start."""
    from tcp_muscle.cli.main import main

    capsys.readouterr()
    try:
        rc = main(["track", *argv])
    except SystemExit as e:                       # argparse errors
        rc = e.code
    out = capsys.readouterr()
    return subprocess.CompletedProcess(["tcp-muscle", "track", *argv], rc, out.out, out.err)


def _one_line_error(proc):
    lines = [x for x in proc.stderr.splitlines() if x.strip() and "[ERROR]" not in x
             and not x.startswith(" ")]
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    errs = [x for x in lines if ": error: " in x]
    assert len(errs) == 1, proc.stderr
    return errs[0]


@pytest.mark.parametrize("argv, msg", [
    (["--noise", "-1"], "--noise"),
    (["--t-max", "500"], "--t-max"),
    (["--plant", "library", "--fmu", __file__], "--plant library"),
    (["--fmu", __file__], "not an FMU"),
])
def test_cli_refuses_bad_arguments(argv, msg, tmp_path, capsys):
    proc = _cli_here(capsys, *argv, "--duration", "1", "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert msg in _one_line_error(proc)


@pytest.mark.slow
def test_cli_plant_error_exit_1(fmu_weak, tmp_path, cache):
    out = tmp_path / "o"
    proc = _cli("--controller", "pid", "--scenario", "unreachable", "--load", "2",
                "--duration", "20", "--fmu", str(fmu_weak), "--out", str(out), env_cache=cache)
    assert proc.returncode == 1
    line = _one_line_error(proc)
    assert "strain_limit" in line and "t = " in line and "K" in line
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "plant_error"
    # the FMU's own message is kept (its log is captured, not printed)
    assert "exceeds strain_limit 0.08" in s["plant_error"]["plant_message"]
    assert (out / "track.csv").is_file() and (out / "track.png").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pid", "mpc"])
def test_cli_heavy_load_runs(controller, fmu, tmp_path, capsys):
    """--load 5 used to end in a traceback: the strain guard keeps the run alive."""
    out = tmp_path / controller
    proc = _cli_here(capsys, "--controller", controller, "--load", "5", "--duration", "15",
                     "--fmu", str(fmu), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok" and s["duration_s"] == pytest.approx(15.0)


@pytest.mark.slow
def test_cli_warns_about_a_load_step_after_the_end(fmu, tmp_path, capsys):
    proc = _cli_here(capsys, "--controller", "pid", "--load-step", "500:1.2", "--duration",
                     "2", "--fmu", str(fmu), "--out", str(tmp_path / "w"))
    assert proc.returncode == 0
    assert "warning: load step at t = 500 s is after the end of the run" in proc.stderr


def test_reference_csv_runs_to_its_last_time(fmu, tmp_path):
    ref = tmp_path / "ref.csv"
    ref.write_text("time,contraction\n0,-0.09\n3,-0.09\n3,-0.03\n13.4,-0.03\n")
    s = run_tracking("pid", reference=ref, fmu_path=fmu, png=False, load_steps=[(8.0, 1.2)])
    assert s["duration_s"] == pytest.approx(13.4)
    assert [st["kind"] for st in s["settling_times"]] == ["reference", "load"]


@pytest.mark.slow
def test_told_ambient_needs_no_heat_flow_correction(fmu):
    """With T measured, an untold +20 K ambient shows as a heat-flow error of G x 20 K (the
    lumped heat balance); told, the estimate needs none."""
    from tcp_muscle.model import thermal

    G = thermal.conductance(P)
    untold = _run("mpc", "ambient_step", 60.0, fmu, use_temperature=True)["_trace"]
    told = _run("mpc", "ambient_step", 60.0, fmu, use_temperature=True,
                tell_ambient=True)["_trace"]
    assert untold.d_est[-1] == pytest.approx(G * 20.0, rel=0.1)
    assert abs(told.d_est[-1]) < 0.05 * G * 20.0


def test_bound_uses_the_plant_parameters(fmu_cool):
    """Against an FMU with other parameters the bound is computed for the plant (read from the
    FMU), and it is a bound for the run: no larger than the controller's RMSE."""
    s = run_tracking("mpc", "step", duration=20.0, fmu_path=fmu_cool, png=False, bound=True)
    assert s["bound_model"].startswith("plant")
    assert 0 < s["rmse_bound"] <= s["rmse"] * 1.001
    assert s["warnings_model"].startswith("plant")


def test_plant_error_at_an_unannounced_load_step_names_the_limit(fmu, tmp_path):
    """12 N hung on at t = 4 s overloads the muscle even at ambient (the library refuses
    12 N at 300 K): the run stops there and names the overload, the time and the load."""
    with pytest.raises(Exception) as exc:
        coil_equilibrium(P, 300.0, 12.0)
    assert "strain" in str(exc.value)
    s = run_tracking("pid", "standard", out_dir=tmp_path, duration=10.0, load=0.981,
                     load_steps=[(4.0, 12.0)], fmu_path=fmu)
    assert s["status"] == "plant_error"
    pe = s["plant_error"]
    assert pe["limit"] == "overload", pe
    assert pe["time"] == pytest.approx(4.0)
    assert "12 N" in pe["message"] and "t = 4 s" in pe["message"]
