"""Step responses (tcp_muscle/experiments/step.py) and the ``tcp-muscle step`` command."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.cli import main
from tcp_muscle.experiments.step import (
    first_order_fit,
    linearise,
    run_step_experiment,
    simulate_step,
    step_metrics,
)
from tcp_muscle.model import coil_equilibrium, presets, thermal
from tcp_muscle.runtime import cache

P = presets.paper_3x3()
TAU = thermal.time_constant(P)
G = thermal.conductance(P)


@pytest.fixture(scope="module")
def real(tcp_fmu):
    return tcp_fmu


def _first_sample_at_or_after(t_grid, t):
    return t_grid[np.searchsorted(t_grid, t - 1e-12)]


# ---------------------------------------------------------------------------------------------
# metrics and fits on exact first-order data
# ---------------------------------------------------------------------------------------------


def test_step_metrics_of_exact_first_order_response():
    tau, dt, H = 2.0, 0.004, 40.0
    t = np.arange(round(H / dt) + 1) * dt
    y = 5.0 + 3.0 * (1 - np.exp(-t / tau))
    m = step_metrics(t, y)
    assert m["RiseTime"] == pytest.approx(tau * math.log(9), abs=dt)
    assert m["SettlingTime"] == pytest.approx(tau * math.log(50), abs=dt)
    assert m["Overshoot"] == 0.0
    assert m["SteadyStateValue"] == pytest.approx(8.0, rel=1e-8)
    assert m["SteadyStateChange"] == pytest.approx(3.0, rel=1e-8)
    fo = first_order_fit(t, y, power=1.5)
    assert fo["gain"] == pytest.approx(2.0, rel=1e-9)
    assert fo["time_constant"] == pytest.approx(tau, rel=1e-9)
    # a response with overshoot is reported as such
    y2 = 1 - np.exp(-t) * (np.cos(2 * t) + 0.5 * np.sin(2 * t))
    assert step_metrics(t, y2)["Overshoot"] > 10


def test_linearisation_matches_library():
    sys_, info = linearise(P, 330.0, 0.981)
    C = thermal.heat_capacity(P)
    assert sys_.A[0, 0] == pytest.approx(-G / C, rel=1e-12)
    assert sys_.B[0, 0] == pytest.approx(1 / C, rel=1e-12)
    assert info["time_constant"] == pytest.approx(TAU, rel=1e-12)
    h = 1e-3
    dc = (coil_equilibrium(P, 330.0 + h, 0.981).contraction
          - coil_equilibrium(P, 330.0 - h, 0.981).contraction) / (2 * h)
    assert sys_.C[1, 0] == pytest.approx(dc, rel=1e-6)
    assert float(np.real(sys_.dcgain()[1, 0])) == pytest.approx(dc / G, rel=1e-9)
    assert info["gain_contraction"] == pytest.approx(dc / G, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# against the FMU
# ---------------------------------------------------------------------------------------------


def test_fmu_temperature_step_has_first_order_metrics(real):
    """The thermal model is linear: python-control's metrics of the FMU's temperature step
    equal the analytic first-order values (rise tau ln 9, 2 % settling tau ln 50, no
    overshoot), to one sample."""
    dt, H = 0.05, 12 * 0.05 * math.ceil(TAU / 0.05)
    case = simulate_step(real, P, 2.0, 0.981, H, 2.0, dt, 298.15)
    m = case.metrics["T"]
    n = round(H / dt)
    t = case.data["time"][: n + 1]
    yf = 1 - math.exp(-H / TAU)  # step_info takes the last sample as the final value
    t10, t90 = -TAU * math.log(1 - 0.1 * yf), -TAU * math.log(1 - 0.9 * yf)
    ts = -TAU * math.log(1 - 0.98 * yf)
    assert m["RiseTime"] == pytest.approx(TAU * math.log(9), abs=dt + 1e-9)
    assert m["SettlingTime"] == pytest.approx(TAU * math.log(50), abs=dt + 1e-9)
    grid_rise = _first_sample_at_or_after(t, t90) - _first_sample_at_or_after(t, t10)
    assert m["RiseTime"] == pytest.approx(grid_rise, abs=1e-9)
    assert m["SettlingTime"] == pytest.approx(_first_sample_at_or_after(t, ts), abs=1e-9)
    assert m["Overshoot"] == 0.0
    assert m["SteadyStateValue"] == pytest.approx(298.15 + 2.0 / G * yf, abs=1e-4)
    fo = case.first_order["T"]
    assert fo["time_constant"] == pytest.approx(TAU, rel=1e-5)
    assert fo["gain"] == pytest.approx(1 / G, rel=1e-5)
    # the linearisation's temperature is exact for the linear thermal model
    assert np.max(np.abs(case.data["lin_T"] - case.data["T"])) < 1e-4


def test_small_step_contraction_follows_linearisation(real):
    """For a small power the FMU's contraction is the linearised response; for a large one the
    gain grows (dL/dT steepens with temperature)."""
    dt, H = 0.1, 60.0
    small = simulate_step(real, P, 0.01, 0.981, H, 10.0, dt, 298.15)
    _, info = linearise(P, 298.15, 0.981)
    dc = small.data["contraction"] - small.data["contraction"][0]
    dlin = small.data["lin_contraction"] - small.data["contraction"][0]
    assert np.max(np.abs(dc - dlin)) < 0.02 * np.max(np.abs(dlin))
    assert small.first_order["contraction"]["gain"] == pytest.approx(
        info["gain_contraction"], rel=0.02)
    assert small.first_order["contraction"]["time_constant"] == pytest.approx(TAU, rel=0.02)
    big = simulate_step(real, P, 3.0, 0.981, H, 10.0, dt, 298.15)
    assert big.first_order["contraction"]["gain"] > 1.5 * info["gain_contraction"]


def test_experiment_writes_csv_png_summary(real, tmp_path):
    out = tmp_path / "out"
    s = run_step_experiment([1.0, 2.5], 0.981, out, P, heat_duration=30.0, cool_duration=20.0,
                            dt=0.2, fmu_path=real, params_source="preset paper_3x3")
    rows = list(csv.DictReader(open(out / "step_response.csv")))
    assert len(rows) == 2 * (round(50.0 / 0.2) + 1)
    assert {r["power_W"] for r in rows} == {"1.0", "2.5"}
    assert {"time_s", "T_K", "contraction", "length_m", "lin_contraction",
            "fo_contraction"} <= set(rows[0])
    assert (out / "step_response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    js = json.loads((out / "summary.json").read_text())
    assert js == json.loads(json.dumps(s))
    r1, r2 = js["responses"]
    for r in (r1, r2):
        assert r["rise_time_s"] > 0 and r["settling_time_s"] > r["rise_time_s"]
        assert r["overshoot_percent"] == 0.0
        assert r["first_order"]["contraction"]["gain_per_W"] > 0
    assert r2["steady_state_contraction"] > r1["steady_state_contraction"]
    lin = js["linearisation"]
    assert lin["time_constant_s"] == pytest.approx(TAU)
    assert lin["A"][0][0] == pytest.approx(-1 / TAU)
    assert js["wall_time_per_simulated_s"] > 0


def test_zero_power_is_a_baseline_run(real, tmp_path):
    """--power 0 next to a heating step: the baseline stays at the start (T = T_amb, the
    contraction of the load alone), its step metrics and time constant are undefined (None,
    JSON null) instead of a failed fit, and the heated response is unaffected."""
    out = tmp_path / "out"
    s = run_step_experiment([0.0, 1.0], 0.981, out, P, heat_duration=20.0, cool_duration=10.0,
                            dt=0.2, fmu_path=real, params_source="preset paper_3x3")
    base, hot = s["responses"]
    assert base["status"] == hot["status"] == "ok" and base["power_W"] == 0.0
    assert base["rise_time_s"] is None and base["overshoot_percent"] is None
    assert base["first_order"]["T"]["time_constant_s"] is None
    assert base["first_order"]["T"]["gain_K_per_W"] == 0.0
    assert base["steady_state_T_K"] == pytest.approx(298.15, abs=1e-9)
    assert base["steady_state_contraction_change"] == pytest.approx(0.0, abs=1e-12)
    assert hot["rise_time_s"] > 0 and hot["first_order"]["T"]["time_constant_s"] > 0
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(s))


@pytest.mark.parametrize("kw", [dict(heat_loss_model="natural"),
                                dict(heat_loss_model="natural", thermal_nodes="two"),
                                dict(thermal_nodes="two")], ids=lambda kw: "-".join(kw.values()))
def test_temperature_dependent_options_step_and_linearisation(kw, tmp_path):
    """The natural heat loss and two nodes: the summary is valid JSON (their time constant is a
    NumPy scalar); the linearisation is the ODE's at the rest state (its slowest time constant
    and DC gain those of the library's closed forms at T = T_amb) and the native FMU's response
    to a small step (0.2 mW, a rise of 0.01 K: the natural h changes fast within the smooth
    magnitude's 0.1 K of ambient) follows it; a large step settles at the library's steady
    temperature."""
    from tcp_muscle.fmu_build.core_build import build_native_fmu

    p = presets.paper_3x3(**kw)
    Ta = 298.15
    _, info = linearise(p, Ta, 0.981, Ta)
    assert info["time_constant"] == pytest.approx(thermal.time_constants(p, Ta, Ta)[0],
                                                  rel=1e-5)
    assert info["gain_T"] == pytest.approx(1.0 / thermal.conductance_at(p, Ta, Ta), rel=1e-5)
    fmu = build_native_fmu(tmp_path / "fmu" / "TCPMuscle.fmu", params=p)
    out = tmp_path / "out"
    s = run_step_experiment([2e-4, 0.8], 0.981, out, p, heat_duration=120.0,
                            cool_duration=10.0, dt=0.5, fmu_path=fmu, ambient=Ta,
                            params_source="temperature-dependent options", plot=False)
    js = json.loads((out / "summary.json").read_text())
    assert js == json.loads(json.dumps(s))
    assert js["library_time_constant_s"] == pytest.approx(thermal.time_constant(p), rel=1e-12)
    small, big = js["responses"]
    assert small["status"] == big["status"] == "ok" and big["settled"] is True
    assert big["steady_state_T_K"] == pytest.approx(
        thermal.steady_temperature(p, 0.8, Ta), abs=0.05)
    rows = [r for r in csv.DictReader(open(out / "step_response.csv"))
            if r["power_W"] == "0.0002"]
    T = np.array([float(r["T_K"]) for r in rows])
    lin_T = np.array([float(r["lin_T_K"]) for r in rows])
    assert np.max(np.abs(lin_T - T)) < 0.02 * (T.max() - Ta)


def test_cached_fmu_is_reused(tmp_path, monkeypatch):
    """The cache builds once per parameter set and reuses the file (build_fmu faked)."""
    import tcp_muscle.fmu_build.build as fb

    calls = []

    def fake_build(out, params=None, causality="isotonic", **kw):
        calls.append(params)
        Path(out).write_bytes(b"fmu " + params.to_json().encode())
        return Path(out)

    monkeypatch.setattr(fb, "build_fmu", fake_build)
    a = cache.cached_fmu(P, cache_dir=tmp_path)
    b = cache.cached_fmu(P, cache_dir=tmp_path)
    c = cache.cached_fmu(P.replace(h_conv=30.0), cache_dir=tmp_path)
    assert a == b != c and a.is_file() and c.is_file()
    assert len(calls) == 2
    monkeypatch.setenv("TCP_MUSCLE_CACHE", str(tmp_path / "env"))
    assert cache.default_cache_dir() == tmp_path / "env"


# ---------------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------------


def test_cli_step_runs(real, tmp_path, capsys):
    rc = main(["step", "--power", "1.5", "--power", "3", "--load", "0.981", "--duration", "20",
               "--cooldown", "10", "--dt", "0.2", "--out", str(tmp_path), "--fmu", str(real)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["power_W"] for r in out["responses"]] == [1.5, 3.0]
    for f in ("step_response.csv", "step_response.png", "summary.json"):
        assert (tmp_path / f).is_file()


@pytest.mark.parametrize("args, needle", [
    (["--power", "-1", "--load", "1"], "--power"),
    (["--power", "1", "--power", "nan", "--load", "1"], "--power"),
    (["--power", "1", "--load", "-0.5"], "--load"),
    (["--power", "1", "--load", "1", "--duration", "0"], "--duration"),
    (["--power", "1", "--load", "1", "--dt", "-0.1"], "--dt"),
    (["--power", "1", "--load", "1", "--duration", "1.05", "--dt", "0.1"], "whole number"),
    (["--power", "1", "--load", "1", "--params", "/no/such/params.json"], "params"),
    (["--power", "1", "--load", "1", "--preset", "nope"], "preset"),
    (["--power", "1", "--load", "1", "--fmu", "/no/such.fmu"], "--fmu"),
])
def test_cli_bad_arguments(args, needle, capsys, tmp_path):
    rc = main(["step", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("tcp-muscle step: error:")
    assert needle in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_cli_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["step", "--power", "1"])  # --load missing
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["step", "--power", "abc", "--load", "1"])
    assert e.value.code == 2


#: ``tcp-muscle`` as a subprocess of this interpreter
CLI = [sys.executable, "-c", "import sys; from tcp_muscle.cli import main; sys.exit(main())"]


class Done:
    """What a command run in this process gave: exit code, stdout, stderr."""

    def __init__(self, returncode: int, stdout: str, stderr: str):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def run_cli(capsys, args: list[str]) -> Done:
    """``tcp-muscle ARGS`` in this process (``main``, as the script calls it: an exception it
    lets through fails the test; the process boundary itself is checked by
    :func:`test_cli_error_in_a_subprocess_has_no_traceback`)."""
    capsys.readouterr()
    code = main(args)
    out = capsys.readouterr()
    return Done(code, out.out, out.err)


def test_cli_error_in_a_subprocess_has_no_traceback(tmp_path):
    r = subprocess.run([*CLI, "step", "--power", "-2", "--load", "1", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_cli_step_past_the_temperature_range_ends_with_one_line_and_writes_what_it_has(
        real, tmp_path, capsys):
    """5 W under 0.5 N heats paper_3x3 towards 454 K, above the model's 453.15 K: the run ends
    where the thermal solution crosses 453.15 K, with a one-line error naming the limit, the
    time and the values, exit 1, CSV and summary of what was recorded, no traceback."""
    power, load, T_top = 5.0, 0.5, 453.15
    out = tmp_path / "out"
    r = run_cli(capsys, ["step", "--power", str(power), "--load", str(load), "--fmu",
                         str(real), "--out", str(out)])
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tcp-muscle step: error:"), r.stderr
    assert "temperature" in err[0] and "453.15" in err[0] and "P_heat = 5 W" in err[0]
    # the time named is the first sample after the analytic crossing of 453.15 K
    T_inf = P.T_ref + power / G
    t_cross = -TAU * math.log(1.0 - (T_top - P.T_ref) / (T_inf - P.T_ref))
    t_err = float(err[0].split("at t = ")[1].split(" s")[0])
    assert t_cross <= t_err <= t_cross + 0.1 + 1e-9, (t_cross, t_err)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "temperature_limit" and s["responses"][0]["status"] == s["status"]
    with open(out / "step_response.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    T = np.array([float(x["T_K"]) for x in rows])
    assert len(rows) == round(t_err / 0.1)            # every sample before the failure
    assert T.max() <= T_top and T[-1] > T_top - 0.5   # it stopped at the limit, not before
    assert s["responses"][0]["recorded_until_s"] == pytest.approx(float(rows[-1]["time_s"]))
    assert (out / "step_response.png").is_file()


@pytest.mark.slow
def test_cli_step_overload_names_the_strain_limit(real, tmp_path, capsys):
    """Heating under 1.5 N reaches the strain limit (library: OverloadError); the CLI names
    it, with the load, and exits 1; the other power's response is complete."""
    from tcp_muscle.model import OverloadError

    with pytest.raises(OverloadError):
        coil_equilibrium(P, 420.0, 1.5)
    r = run_cli(capsys, ["step", "--power", "1", "--power", "5", "--load", "1.5",
                         "--duration", "30", "--fmu", str(real), "--out", str(tmp_path)])
    assert r.returncode == 1 and "Traceback" not in r.stderr + r.stdout
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "overload" in err[0] and "strain_limit" in err[0], r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [x["status"] for x in s["responses"]] == ["ok", "overload"]
    assert s["responses"][0]["rise_time_s"] > 0


@pytest.mark.parametrize("content", [b"not an fmu", b"PK\x05\x06" + b"\0" * 18])
def test_cli_step_fmu_that_is_not_an_fmu_exits_2(tmp_path, content, capsys):
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(content)     # a text file, and an empty zip archive
    r = run_cli(capsys, ["step", "--power", "1", "--load", "0.5", "--fmu", str(bad),
                         "--out", str(tmp_path / "out")])
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "--fmu" in err[0] and "bad.fmu" in err[0], r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
def test_plant_error_names_the_limit_and_keeps_the_record(real, interface):
    """Both FMI interfaces: heating under 1.5 N ends in a PlantError that names the strain
    limit (the library raises OverloadError there), with the time, the inputs and the samples
    recorded before it; the last recorded temperature is below the library's limit."""
    from tcp_muscle.model import OverloadError
    from tcp_muscle.runtime.plant import FMUPlant, PlantError, run_open_loop

    F = 1.5
    T_fail = next(T for T in np.arange(300.0, 453.0, 0.5)
                  if _fails(lambda T=T: coil_equilibrium(P, float(T), F), OverloadError))
    start = {"T": P.T_ref, "T_amb": P.T_ref, "F_load": F, "P_heat": 0.0}
    with FMUPlant(real, interface=interface, start=start) as plant:
        with pytest.raises(PlantError) as e:
            run_open_loop(plant, [(0.0, {"P_heat": 4.5})], 100.0, 0.1)
    err = e.value
    assert err.limit == "overload" and "strain_limit" in str(err)
    assert "F_load = 1.5 N" in str(err) and "\n" not in str(err)
    rec = err.partial
    assert len(rec["time"]) >= 2 and rec["time"][-1] <= err.time
    assert rec["T"][-1] < T_fail <= rec["T"][-1] + 5.0    # it ended at the limit, not before
    assert np.all(np.isfinite(rec["contraction"]))


def _fails(fn, exc) -> bool:
    try:
        fn()
    except exc:
        return True
    return False
