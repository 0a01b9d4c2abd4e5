"""``tcp-muscle step``: the linearisation at each step's operating point, and a current drive
above the safe current that ends as a thermal runaway (one-line error naming the safe
current), not as a mechanical overload."""

from __future__ import annotations

import json

import pytest

from tcp_muscle.model import electrical, presets, thermal

P = presets.paper_3x3()


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    from tcp_muscle.fmu_build.core_build import build_native_fmu

    d = tmp_path_factory.mktemp("steplimits")
    return {"current": build_native_fmu(d / "current" / "M.fmu", P, drive="current"),
            "natural": build_native_fmu(d / "natural" / "M.fmu",
                                        P.replace(heat_loss_model="natural"))}


@pytest.mark.slow
def test_current_above_the_safe_current_is_a_thermal_runaway(fmus, tmp_path, capsys):
    """--current 1.2 A (above the critical 1.154 A: no steady state) ends with a one-line
    error that names the thermal runaway and the safe current; 0.5 A runs normally and the
    summary carries both limits."""
    from tcp_muscle.cli import main

    out = tmp_path / "out"
    rc = main(["step", "--current", "0.5", "--current", "1.2", "--load", "0.981",
               "--duration", "60", "--cooldown", "1", "--dt", "0.5",
               "--fmu", str(fmus["current"]), "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    safe = electrical.safe_current(P)
    assert "thermal runaway" in err[0] and f"{safe:.4g} A" in err[0]
    assert "safe current" in err[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "thermal_runaway"
    assert summary["current_limits"]["safe_current_A"] == pytest.approx(safe, rel=1e-12)
    assert summary["current_limits"]["critical_current_A"] == pytest.approx(
        electrical.critical_current(P), rel=1e-12)
    low, high = summary["responses"]
    assert low["status"] == "ok" and high["status"] == "thermal_runaway"


@pytest.mark.slow
def test_linearisation_at_each_operating_point(fmus, tmp_path):
    """Natural heat loss, steps of 1 and 3 W: the summary gives the linearisation at rest and
    at each step's steady state; the time constant there is the library's at that core
    temperature (an independent path: thermal.time_constant at the steady temperature), and
    the hot one is shorter."""
    from tcp_muscle.experiments.step import run_step_experiment

    p = P.replace(heat_loss_model="natural")
    out = tmp_path / "out"

    summary = run_step_experiment([1.0, 3.0], 0.981, out, p, heat_duration=20.0,
                                  cool_duration=1.0, dt=0.5, fmu_path=fmus["natural"],
                                  plot=False)
    lins = summary["linearisations"]
    assert [x["at"] for x in lins] == ["rest", "final", "final"]
    Ta = p.T_ref
    assert lins[0]["time_constant_s"] == pytest.approx(
        float(thermal.time_constant(p, Ta + 1e-9, Ta)), rel=1e-6)
    for lin, power in zip(lins[1:], (1.0, 3.0), strict=True):
        T = float(thermal.steady_temperature(p, power, Ta))
        assert lin["T_K"] == pytest.approx(T, rel=1e-12)
        assert lin["time_constant_s"] == pytest.approx(float(thermal.time_constant(p, T, Ta)),
                                                       rel=1e-6)
    assert lins[2]["time_constant_s"] < lins[1]["time_constant_s"] < lins[0]["time_constant_s"]
    hot = summary["responses"][1]
    assert hot["time_constant_ratio_final_to_rest"] == pytest.approx(
        lins[2]["time_constant_s"] / lins[0]["time_constant_s"], rel=1e-12)
