"""``tcp-muscle step --voltage``: steps of an FMU driven by voltage, the baseline run, and the
errors when the flag and the FMU's heating input do not match."""

from __future__ import annotations

import json
import math

import pytest

from tcp_muscle.model import presets, thermal
from tests.fixtures.fmu_builds import built

P = presets.paper_3x3()


@pytest.fixture(scope="module")
def fmus():
    return {drive: built("native", "M.fmu", P, drive=drive) for drive in ("power", "voltage")}


def _steady_voltage(V: float, Ta: float) -> float:
    """T with V^2 / (R_ref (1 + alpha_R (T - T_ref))) = G (T - T_a), the root above T_a of
    G a x^2 + G (1 + a (T_a - T_ref)) x - V^2 / R_ref = 0 (x = T - T_a), written out here."""
    G, a = thermal.conductance(P), P.alpha_R
    A, B, C = G * a, G * (1.0 + a * (Ta - P.T_ref)), -V * V / P.R_ref
    return Ta + (-B + math.sqrt(B * B - 4.0 * A * C)) / (2.0 * A)


@pytest.mark.slow
def test_voltage_steps_reach_the_closed_form_steady_state(fmus, tmp_path):
    """--voltage 0 and 3: the baseline stays at T_amb; the 3 V step settles at the root of
    V^2/R(T) = G (T - T_amb) (to 1e-4 K after 10 time constants); the summary and CSV carry
    the voltage, the heating power at the end of the heating and R."""
    from tcp_muscle.cli import main

    out = tmp_path / "out"
    tau = thermal.time_constant(P)
    dur = 0.5 * math.ceil(20.0 * tau / 0.5)
    rc = main(["step", "--voltage", "0", "--voltage", "3", "--load", "0.981", "--duration",
               str(dur), "--dt", "0.5", "--fmu", str(fmus["voltage"]), "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    base, hot = summary["responses"]
    assert summary["drive"] == "voltage"
    assert base["voltage_V"] == 0.0 and base["steady_state_T_K"] == pytest.approx(P.T_ref)
    T_inf = _steady_voltage(3.0, P.T_ref)
    assert hot["voltage_V"] == 3.0
    assert hot["steady_state_T_K"] == pytest.approx(T_inf, abs=1e-4)
    R = P.R_ref * (1.0 + P.alpha_R * (T_inf - P.T_ref))
    assert hot["power_W"] == pytest.approx(9.0 / R, rel=1e-5)
    header = (out / "step_response.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "voltage_V" and "V_V" in header and "R_Ohm" in header


@pytest.mark.slow
def test_a_flag_that_does_not_match_the_fmu_is_an_error(fmus, tmp_path, capsys):
    from tcp_muscle.cli import main

    for flag, fmu, has in (("--voltage", fmus["power"], "power"),
                           ("--power", fmus["voltage"], "voltage")):
        rc = main(["step", flag, "1", "--load", "0.981", "--duration", "2", "--dt", "0.5",
                   "--fmu", str(fmu), "--out", str(tmp_path / "x")])
        err = capsys.readouterr().err
        assert rc == 2, err
        assert f"driven by {has}" in err and f"--drive {flag[2:]}" in err, err
        assert not (tmp_path / "x").exists()


def test_exactly_one_heating_flag(tmp_path, capsys):
    from tcp_muscle.cli import main

    for args in (["--power", "1", "--voltage", "2"], []):
        rc = main(["step", *args, "--load", "1", "--out", str(tmp_path / "y")])
        assert rc == 2
        assert "exactly one of --power W, --voltage V, --current A" in capsys.readouterr().err
    rc = main(["step", "--voltage", "-1", "--load", "1", "--out", str(tmp_path / "y")])
    assert rc == 2 and "--voltage -1.0" in capsys.readouterr().err
