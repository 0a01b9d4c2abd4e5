"""identify with the heater's resistance as a measured output: logs with voltage, current and
resistance columns, the fit of R_ref and alpha_R on a voltage-driven truth integrated here
(scipy's LSODA on the ODE and the resistance law written in the test), the warnings when the
data cannot separate them, and the natural heat loss's emissivity against its convection
factor."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.cli.main import main
from tcp_muscle.identification.data import make_run, read_run, write_run
from tcp_muscle.identification.identify import DEFAULT_FIT, default_fit, identify
from tcp_muscle.model import coil_equilibrium_batch, presets, thermal

START = presets.paper_3x3()
R_TRUE, ALPHA_TRUE = 4.4, 4.5e-3               # the start has R_ref 4 Ohm, alpha_R 6e-3 /K
TRUE = START.replace(h_conv=START.h_conv * 1.25, specific_heat=START.specific_heat * 0.8,
                     coil_radius=START.coil_radius * 1.15, thermal_torsion_efficiency=0.75,
                     R_ref=R_TRUE, alpha_R=ALPHA_TRUE)
C, G = thermal.heat_capacity(TRUE), thermal.conductance(TRUE)
T_AMB, DT, DURATION = 298.15, 0.5, 120.0
#: noise of the readings: 2 mV, 1 mA, 10 um, 0.2 K
SIGMA_V, SIGMA_I, SIGMA_L, SIGMA_T = 2e-3, 1e-3, 1e-5, 0.2
#: (load [N], [(time [s], voltage [V]), ...]) of each run
VOLTAGE_STEPS = [(0.3, [(5.0, 3.5), (60.0, 0.0)]),
                 (0.6, [(5.0, 2.8), (50.0, 4.0), (90.0, 1.5)]),
                 (1.0, [(5.0, 4.0), (70.0, 2.0)])]


#: temperatures [K] at which the truth's contraction is tabulated for the resistance
T_GRID = np.linspace(290.0, 420.0, 521)


def resistance(T, c=0.0, R_contraction=0.0):
    """The truth's resistance law, written here: R_ref (1 + alpha_R (T - T_ref))
    (1 + R_contraction c) [Ohm]."""
    return R_TRUE * (1.0 + ALPHA_TRUE * (T - TRUE.T_ref)) * (1.0 + R_contraction * c)


def voltage_logs(steps=VOLTAGE_STEPS, T0=T_AMB, seed=0, R_contraction=0.0):
    """Noisy logs {time, V, I, length, F_load, T_amb, T} of a muscle driven by held voltages:
    the heating is V^2 / R along the integration, the current read at each sample is V / R,
    with R of :func:`resistance` at the temperature and the contraction (tabulated against
    the temperature for each load, interpolated)."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(DURATION / DT) + 1) * DT
    logs = []
    for F, sched in steps:
        c_grid = coil_equilibrium_batch(TRUE, T_GRID, np.full(T_GRID.size, F)).contraction

        def R_of(T, c_grid=c_grid):
            return resistance(T, np.interp(T, T_GRID, c_grid), R_contraction)

        def volt(tt, sched=sched):
            return ([v for ts, v in sched if tt >= ts] or [0.0])[-1]
        edges = sorted({0.0, DURATION, *[ts for ts, _ in sched]})
        T, x = np.empty(t.size), [T0]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            V, m = volt(0.5 * (a + b)), (t >= a) & (t <= b)
            sol = solve_ivp(lambda _t, y, V=V: [(V * V / R_of(y[0]) - G * (y[0] - T_AMB)) / C],
                            (a, b), x, method="LSODA", rtol=1e-11, atol=1e-10,
                            dense_output=True)
            T[m], x = sol.sol(t[m])[0], list(sol.y[:, -1])
        V = np.array([volt(s) for s in t])
        L = coil_equilibrium_batch(TRUE, T, np.full(t.size, F)).length
        logs.append(dict(time=t, V=V + rng.normal(0.0, SIGMA_V, t.size),
                         I=V / R_of(T) + rng.normal(0.0, SIGMA_I, t.size),
                         length=L + rng.normal(0.0, SIGMA_L, t.size), F_load=np.full(t.size, F),
                         T_amb=np.full(t.size, T_AMB), T=T + rng.normal(0.0, SIGMA_T, t.size)))
    return logs


def voltage_runs(steps=VOLTAGE_STEPS, T0=T_AMB, seed=0, with_T=True, R_contraction=0.0):
    """The runs of :func:`voltage_logs` (no P_heat column: computed from V and I)."""
    return [make_run(f"run{k}", g["time"], None, g["length"], g["F_load"], g["T_amb"],
                     g["T"] if with_T else None, voltage=g["V"], current=g["I"])
            for k, g in enumerate(voltage_logs(steps, T0, seed, R_contraction), start=1)]


def within(f, name, true, rel):
    v, s = f.value(name), f.stderr(name)
    assert abs(v - true) <= 3 * s and abs(v / true - 1) <= rel, (name, v, true, s)


# ---------------------------------------------------------------------------------------------
# reading the electrical columns
# ---------------------------------------------------------------------------------------------


def _csv(path, header, cols):
    lines = [",".join(header)] + [",".join("" if isinstance(x, float) and math.isnan(x)
                                           else repr(float(x)) for x in row)
                                  for row in zip(*cols, strict=True)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return str(path)


def _columns(n=20):
    t = np.arange(n) * 0.5
    V = np.where(t >= 2.0, 3.0, 0.0)
    R = 4.0 + 0.01 * t
    return t, V, V / R, R, np.full(n, 0.1), np.full(n, 300.0)


def test_short_names_any_case_and_units_of_the_electrical_columns(tmp_path):
    t, V, Cur, R, L, Ta = _columns()
    f = _csv(tmp_path / "vi.csv", ["time", "v [mV]", "I [mA]", "length", "T_amb"],
             [t, V * 1e3, Cur * 1e3, L, Ta])
    r = read_run(f, load=0.5)
    # no P_heat: V x I, the trapezoid of the two readings within a held voltage, the power
    # before a switch held to it, and notes that say so
    P = V * Cur
    expect = np.r_[np.where(V[:-1] == V[1:], 0.5 * (P[:-1] + P[1:]), P[:-1]), P[-1]]
    np.testing.assert_allclose(r.P_heat, expect, rtol=1e-12)
    assert any("computed as voltage x current" in n for n in r.notes)
    assert any("converted from mV to V" in n for n in r.notes)
    # the resistance is read where current flows only
    assert r.R_at is not None and r.R is not None
    np.testing.assert_array_equal(r.R_at, np.flatnonzero(V > 0))
    np.testing.assert_allclose(r.R, R[V > 0], rtol=1e-12)
    assert any("resistance is read as voltage / current at 16 of 20" in n for n in r.notes)


def test_a_resistance_column_with_blanks_and_the_power_from_v_and_r(tmp_path):
    t, V, Cur, R, L, Ta = _columns()
    Rb = np.where(np.arange(t.size) % 3 == 0, np.nan, R * 1e3)       # some cells blank
    f = _csv(tmp_path / "r.csv", ["time", "P_heat", "R [mOhm]", "length", "T_amb"],
             [t, V * Cur, Rb, L, Ta])
    r = read_run(f, load=0.5)
    np.testing.assert_array_equal(r.P_heat, V * Cur)          # the logged power is kept
    assert r.R_at is not None and r.R is not None
    np.testing.assert_array_equal(r.R_at, np.flatnonzero(np.arange(t.size) % 3 != 0))
    np.testing.assert_allclose(r.R, R[r.R_at], rtol=1e-12)
    # voltage and resistance give the power V^2 / R; written and read back unchanged
    f2 = _csv(tmp_path / "vr.csv", ["time", "V", "r", "length", "T_amb"], [t, V, R, L, Ta])
    r2 = read_run(f2, load=0.5)
    assert any("voltage^2 / resistance" in n for n in r2.notes)
    write_run(tmp_path / "back.csv", r)
    back = read_run(tmp_path / "back.csv")
    np.testing.assert_array_equal(back.R_at, r.R_at)
    np.testing.assert_allclose(back.R, r.R, rtol=1e-15)


@pytest.mark.parametrize("header, cols, message", [
    (["time", "V", "length", "T_amb"], "V", "two of voltage [V], current [A] and resistance"),
    (["time", "P_heat", "R", "length", "T_amb"], "Rneg", "resistance = -1 Ohm is out of range"),
    (["time", "I", "R", "length", "T_amb"], "Rblank", "resistance is blank"),
])
def test_bad_electrical_columns_are_one_line_errors(tmp_path, capsys, header, cols, message):
    t, V, Cur, R, L, Ta = _columns()
    second = {"V": [V], "Rneg": [V * Cur, np.where(t == 1.0, -1.0, R)],
              "Rblank": [Cur, np.where(t == 1.0, np.nan, R)]}[cols]
    f = _csv(tmp_path / "bad.csv", header, [t, *second, L, Ta])
    assert main(["identify", "--data", f, "--load", "0.5"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_log_without_electrical_columns_fits_as_before():
    t = np.arange(0.0, 60.0, 0.5)
    r = make_run("p", t, np.where(t > 5, 2.0, 0.0), np.full(t.size, 0.1), np.full(t.size, 0.5),
                 np.full(t.size, T_AMB))
    assert r.R is None and r.R_at is None
    assert default_fit([r]) == DEFAULT_FIT
    assert default_fit(voltage_runs()[:1]) == DEFAULT_FIT + ("R_ref", "alpha_R")
    with pytest.raises(ValueError, match="alpha_R is fitted but no run carries a resistance"):
        identify([r], START, fit=("h_conv", "alpha_R"))


# ---------------------------------------------------------------------------------------------
# the fit of the resistance law
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_resistance_law_recovered_from_a_voltage_driven_log():
    ident = identify(voltage_runs(), START)          # the default fit adds R_ref, alpha_R
    assert ident.warnings == ()
    f = ident.fit
    within(f, "R_ref", R_TRUE, 0.005)
    within(f, "alpha_R", ALPHA_TRUE, 0.005)
    for name in ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency"):
        within(f, name, getattr(TRUE, name), 0.01)
    # the resistance is scored like the other outputs, and was fitted
    R_fits = [g for g in ident.goodness if g.output == "R"]
    assert len(R_fits) == 3 and all(g.fitted and 0.7 < g.rms_ratio < 1.3 for g in R_fits)
    # the expected noise of V / I: about 2 to 3 mOhm per 1 mA of current noise at 1 A
    assert 0.003 < ident.sigma_R < 0.03
    doc = json.loads(json.dumps(ident.as_dict()))
    names = doc["fit"]["names"]
    for name in ("R_ref", "alpha_R"):
        i = names.index(name)
        assert doc["fit"]["sigma"][i] is not None and doc["fit"]["sigma"][i] > 0
    assert any("computed as voltage x current" in n for n in doc["notes"])
    assert ident.params.R_ref == pytest.approx(f.value("R_ref"))


@pytest.mark.slow
def test_contraction_term_misfit_then_fitted_from_several_loads():
    # touching coil turns short part of the heater: R falls by 30 % per unit contraction; the
    # three loads give other contractions at the same temperature
    runs = voltage_runs(R_contraction=-0.3)
    blind = identify(runs, START)
    R_misfits = [w for w in blind.warnings if w.kind == "misfit" and "R residual" in w.message]
    assert R_misfits and all("resistance term in the contraction" in w.message
                             for w in R_misfits)
    told = identify(runs, START, fit=DEFAULT_FIT + ("R_ref", "alpha_R", "R_contraction"))
    assert told.warnings == (), [w.line() for w in told.warnings]
    within(told.fit, "R_contraction", -0.3, 0.01)
    within(told.fit, "R_ref", R_TRUE, 0.005)
    within(told.fit, "alpha_R", ALPHA_TRUE, 0.005)


@pytest.mark.slow
def test_self_sensing_log_without_a_thermocouple():
    # no T column: the temperature is seen through the resistance and the length only
    ident = identify(voltage_runs(with_T=False, seed=3), START)
    assert {w.kind for w in ident.warnings} <= {"correlation"}
    within(ident.fit, "R_ref", R_TRUE, 0.005)
    within(ident.fit, "alpha_R", ALPHA_TRUE, 0.01)


@pytest.mark.slow
def test_constant_temperature_does_not_determine_alpha_R():
    # a muscle held at its steady state by a constant voltage: the resistance never changes
    # with temperature, so it fixes R(T_ss) only, not R_ref and alpha_R apart
    from scipy.optimize import brentq

    V = 3.0
    T_ss = brentq(lambda T: V * V / resistance(T) - G * (T - T_AMB), T_AMB, T_AMB + 300.0)
    runs = voltage_runs(steps=[(0.5, [(0.0, V)])], T0=T_ss)
    # the thermal and mechanical parameters known (the truth's), the resistance law not
    ident = identify(runs, TRUE.replace(R_ref=START.R_ref, alpha_R=START.alpha_R),
                     fit=("R_ref", "alpha_R"))
    flagged = [w for w in ident.warnings if "alpha_R" in w.parameters
               and w.kind in ("identifiability", "excitation", "correlation")]
    assert flagged, [w.line() for w in ident.warnings]
    assert "every parameter is determined" not in ident.text()
    i, j = ident.fit.names.index("R_ref"), ident.fit.names.index("alpha_R")
    assert abs(ident.fit.correlation[i, j]) > 0.99


# ---------------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_fits_a_voltage_current_log_and_reports_the_resistance_law(tmp_path, capsys):
    files = []
    for k, g in enumerate(voltage_logs(), start=1):
        # a logger's file: V and I in mV and mA, no P_heat column
        files.append(_csv(tmp_path / f"run{k}.csv",
                          ["time [s]", "V [mV]", "I [mA]", "length [mm]", "F_load [N]",
                           "T_amb [K]", "T [K]"],
                          [g["time"], g["V"] * 1e3, g["I"] * 1e3, g["length"] * 1e3,
                           g["F_load"], g["T_amb"], g["T"]]))
    out = tmp_path / "fitted.json"
    rc = main(["identify", *[a for f in files for a in ("--data", f)], "--structure",
               "one-linear", "--out", str(out), "--report", str(tmp_path / "rep"), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    names = doc["fit"]["names"]
    for name, true in (("R_ref", R_TRUE), ("alpha_R", ALPHA_TRUE)):
        i = names.index(name)
        v, s = doc["fit"]["values"][i], doc["fit"]["sigma"][i]
        assert abs(v - true) <= 3 * s and abs(v / true - 1) <= 0.005, (name, v, s)
    assert doc["sigma_R"] > 0 and any(g["output"] == "R" for g in doc["goodness"])
    # the report plots and tabulates the measured and the fitted resistance
    head = (tmp_path / "rep" / "run1.csv").read_text().splitlines()[0]
    assert head.endswith("R [Ohm],R_fit [Ohm]")
    assert "sigma_R" in (tmp_path / "rep" / "report.md").read_text()
    saved = json.loads(out.read_text())
    assert saved["params"]["R_ref"] == pytest.approx(doc["fit"]["values"][names.index("R_ref")])


def test_the_fmu_carries_every_structure_identify_fits():
    from tcp_muscle.cli.identify import fmu_refusal
    from tcp_muscle.identification.structures import STRUCTURES

    for opts in STRUCTURES.values():
        assert fmu_refusal(START.replace(**opts)) == "", opts


@pytest.mark.slow
def test_cli_fit_of_a_voltage_log_gives_a_voltage_driven_two_state_fmu(tmp_path, capsys):
    import zipfile
    from xml.etree import ElementTree

    files = [_csv(tmp_path / f"run{k}.csv", ["time", "V", "I", "length", "F_load", "T_amb", "T"],
                  [g[c] for c in ("time", "V", "I", "length", "F_load", "T_amb", "T")])
             for k, g in enumerate(voltage_logs()[1:], start=1)]
    # a two-node parameter set given, the resistance law fitted: the FMU carries both
    two = TRUE.replace(thermal_nodes="two", core_fraction=0.7, internal_conductance=0.5,
                       R_ref=START.R_ref, alpha_R=START.alpha_R)
    (tmp_path / "two.json").write_text(json.dumps(two.to_dict()), encoding="utf-8")
    fmu = tmp_path / "fitted.fmu"
    rc = main(["identify", *[a for f in files for a in ("--data", f)], "--params",
               str(tmp_path / "two.json"), "--structure", "given", "--fit", "R_ref", "alpha_R",
               "--fmu", str(fmu), "--fmu-drive", "voltage", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    fitted = dict(zip(doc["fit"]["names"], doc["fit"]["values"], strict=True))
    with zipfile.ZipFile(fmu) as z:
        md = ElementTree.fromstring(z.read("modelDescription.xml"))
    var = {v.get("name"): v for v in md.iter() if v.get("valueReference") is not None}
    assert var["V"].get("causality") == "input" and var["R"].get("causality") == "output"
    assert "T_surface" in var and "der(T_surface)" in var            # the second state
    for name in ("R_ref", "alpha_R"):
        assert float(var[name].get("start")) == pytest.approx(fitted[name], rel=1e-12), name
    assert abs(fitted["R_ref"] / R_TRUE - 1) < 0.005
    assert float(var["internal_conductance"].get("start")) == pytest.approx(0.5)
