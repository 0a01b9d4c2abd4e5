"""identify on synthetic truths the fitting model lacks or has only when told: each truth is
integrated here independently (scipy's LSODA on the ODE written in the test, exact switching
times), with noise, and fitted without telling the tool what is in it. Where the model lacks
the mechanism a misfit warning must fire; where it has it (offsets, drift, switching delay
fitted) the truth must lie inside the reported 3-sigma intervals and within 1 %."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.identification.data import make_run
from tcp_muscle.identification.identify import DEFAULT_FIT, identify
from tcp_muscle.model import coil_equilibrium_batch, presets, thermal

START = presets.paper_3x3()
TRUE = START.replace(h_conv=START.h_conv * 1.25, specific_heat=START.specific_heat * 0.8,
                     coil_radius=START.coil_radius * 1.15, thermal_torsion_efficiency=0.75)
MOVED = ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency")
C, G = thermal.heat_capacity(TRUE), thermal.conductance(TRUE)
SIGMA_L, SIGMA_T, T_AMB, DT, DURATION = 1e-5, 0.2, 298.15, 0.5, 120.0
SCHEDULES = [(0.3, [(5.0, 2.5), (60.0, 0.0)]), (0.6, [(5.0, 1.5), (50.0, 3.0), (90.0, 0.5)]),
             (1.0, [(5.0, 3.0), (70.0, 1.0)])]


def linear(x, P, Ta):
    return [(P - G * (x[0] - Ta)) / C]


def truth_runs(rhs=linear, nodes=1, shift=0.0, length_offset=0.0, T_offset=0.0, drift=0.0,
               schedules=SCHEDULES, T0=T_AMB, event_rows=False, seed=0):
    """Noisy runs of the ODE ``rhs(x, P, T_amb)`` (x[0] the measured temperature) with the
    power switched ``shift`` seconds after the scheduled (logged) times, an ambient drift
    [K/s] and sensor offsets; with ``event_rows`` the file gets two rows at each switch."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(DURATION / DT) + 1) * DT
    runs = []
    for k, (F, steps) in enumerate(schedules, start=1):
        def power(tt, steps=steps):
            return ([w for ts, w in steps if tt >= ts + shift] or [0.0])[-1]
        switch = [ts + shift for ts, _ in steps]
        grid = np.union1d(t, switch) if event_rows else t
        edges = sorted({0.0, DURATION, *switch})
        x, T = [T0] * nodes, np.empty(grid.size)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            P, m = power(0.5 * (a + b)), (grid >= a) & (grid <= b)
            sol = solve_ivp(lambda tt, y, P=P: rhs(y, P, T_AMB + drift * tt), (a, b), x,
                            method="LSODA", rtol=1e-11, atol=1e-10, dense_output=True)
            T[m], x = sol.sol(grid[m])[0], list(sol.y[:, -1])     # x: the state at b
        L = coil_equilibrium_batch(TRUE, T, np.full(grid.size, F)).length
        L = L + length_offset + rng.normal(0.0, SIGMA_L, grid.size)
        Tm = T + T_offset + rng.normal(0.0, SIGMA_T, grid.size)
        if event_rows:        # a row before the switch (old power) and one after (new power)
            rows = [(tt, power(tt), ll, tm) for tt, ll, tm in zip(grid, L, Tm, strict=True)]
            rows += [(s, power(s - 1e-9), ll, tm) for s, ll, tm in
                     zip(switch, L[np.searchsorted(grid, switch)],
                         Tm[np.searchsorted(grid, switch)], strict=True)]
            rows.sort(key=lambda r: (r[0], r[1] != power(r[0] - 1e-9)))
            tt, P, L, Tm = (np.array(c) for c in zip(*rows, strict=True))
        else:
            tt, P = grid, np.array([power(s) for s in grid])
        runs.append(make_run(f"run{k}", tt, P, L, np.full(tt.size, F), np.full(tt.size, T_AMB),
                             Tm))
    return runs


def kinds(ident):
    return {w.kind for w in ident.warnings}


def check_truth(ident, extra=()):
    """Every moved parameter inside 3 sigma and 1 % of the truth; ``extra`` (name, true value,
    absolute tolerance) inside 3 sigma and the tolerance."""
    f = ident.fit
    for name in MOVED:
        v, s, true = f.value(name), f.stderr(name), getattr(TRUE, name)
        assert abs(v - true) <= 3 * s, (name, v, true, s)
        assert abs(v / true - 1) <= 0.01, (name, v, true)
    for name, true, tol in extra:
        v, s = f.value(name), f.stderr(name)
        assert abs(v - true) <= 3 * s and abs(v - true) <= tol, (name, v, true, s)


def misfit_runs(ident):
    return {r for w in ident.warnings if w.kind == "misfit" for r in w.runs}


@pytest.mark.slow
def test_model_truth_has_no_warning_and_white_residuals():
    ident = identify(truth_runs(), START)
    assert ident.warnings == ()
    check_truth(ident)
    assert all(g.white and 0.8 < g.rms_ratio < 1.2 and g.nrmse_fit > 98 for g in ident.goodness)
    assert ident.fit.covariance == "classical"


@pytest.mark.slow
def test_sensor_offsets_misfit_then_fitted():
    runs = truth_runs(length_offset=2e-4, T_offset=2.0)
    blind = identify(runs, START)
    assert "misfit" in kinds(blind) and misfit_runs(blind) == {"run1", "run2", "run3"}
    w = next(w for w in blind.warnings if w.kind == "misfit")
    assert "x the noise" in w.message and "lag-1 autocorrelation" in w.message
    told = identify(runs, START, fit=DEFAULT_FIT + ("length_offset", "T_offset"))
    assert told.warnings == ()
    check_truth(told, [("length_offset", 2e-4, 2e-6), ("T_offset", 2.0, 0.02)])


@pytest.mark.slow
def test_unlogged_ambient_drift_misfit_then_fitted():
    drift = 3.0 / DURATION                 # 3 K over the run, not in the T_amb column
    runs = truth_runs(drift=drift)
    blind = identify(runs, START)
    assert "misfit" in kinds(blind)
    assert any("ambient drift" in w.message for w in blind.warnings if w.kind == "misfit")
    told = identify(runs, START, fit=DEFAULT_FIT + ("ambient_drift",))
    assert told.warnings == ()
    check_truth(told, [(f"ambient_drift[{k}]", drift, 0.01 * drift) for k in (1, 2, 3)])


@pytest.mark.slow
def test_power_switching_between_samples():
    # the switch happens 0.2 s before the sample that shows the new power (logger not
    # synchronised with the switch)
    runs = truth_runs(shift=-0.2)
    blind = identify(runs, START)
    assert "misfit" in kinds(blind)
    assert any("switch_delay" in w.message for w in blind.warnings)
    told = identify(runs, START, fit=DEFAULT_FIT + ("switch_delay",))
    assert told.warnings == ()
    check_truth(told, [("switch_delay", -0.2, 0.02 * DT)])


@pytest.mark.slow
def test_exact_switching_times_from_repeated_time_stamps():
    runs = truth_runs(shift=-0.2, event_rows=True)
    assert all("repeated time stamp" in n for r in runs for n in r.notes)
    ident = identify(runs, START)
    assert ident.warnings == ()
    check_truth(ident)


def test_constant_power_from_cold_is_identified_without_an_excitation_warning():
    runs = truth_runs(schedules=[(0.6, [(0.0, 2.0)])])
    ident = identify(runs, START, fit=("h_conv", "specific_heat", "coil_radius",
                                       "thermal_torsion_efficiency"))
    assert ident.warnings == ()              # no power change, yet the heating transient
    check_truth(ident)                       # fixes the time constant


def test_no_temperature_fit_still_checks_the_temperature_column():
    runs = truth_runs(T_offset=3.0)          # the thermocouple reads 3 K high
    ident = identify(runs, START, use_temperature=False)
    T_misfits = [w for w in ident.warnings if w.kind == "misfit" and "T residual" in w.message]
    assert len(T_misfits) == 3 and all("not fitted" in w.message for w in T_misfits)
    assert not any(w.kind == "misfit" and "length residual" in w.message
                   for w in ident.warnings)


@pytest.mark.slow
def test_heat_loss_rising_with_temperature_is_a_misfit():
    beta = 0.01                              # h grows by 1 %/K of temperature rise

    def rising(x, P, Ta):
        return [(P - G * (x[0] - Ta) * (1.0 + beta * (x[0] - Ta))) / C]

    ident = identify(truth_runs(rising), START)
    assert misfit_runs(ident) == {"run1", "run2", "run3"}
    assert any("heat loss rising with temperature" in w.message for w in ident.warnings)


@pytest.mark.slow
def test_two_node_truth_is_a_misfit():
    Cc, Cs, Gi = 0.5 * C, 0.5 * C, 5.0 * G

    def two(x, P, Ta):
        return [(P - Gi * (x[0] - x[1])) / Cc, (Gi * (x[0] - x[1]) - G * (x[1] - Ta)) / Cs]

    ident = identify(truth_runs(two, nodes=2), START)
    assert misfit_runs(ident) == {"run1", "run2", "run3"}
    assert any("second thermal node" in w.message for w in ident.warnings)


# ---------------------------------------------------------------------------------------------
# the thermal structures of the model: comparison by BIC, and the linear model for control
# ---------------------------------------------------------------------------------------------


def test_lti_export_of_one_linear_node_is_the_closed_form():
    from tcp_muscle.identification import lti
    from tcp_muscle.model import coil_equilibrium, coil_sensitivity

    P, F = 1.5, 0.6
    sys, d = lti.linearise(TRUE, P, F, T_AMB)
    T_inf = T_AMB + P / G
    dLdT, _ = coil_sensitivity(TRUE, coil_equilibrium(TRUE, T_inf, F))
    assert d["thermal"]["gain"] == pytest.approx(1.0 / G, rel=1e-6)
    assert d["length"]["gain"] == pytest.approx(dLdT / G, rel=1e-6)
    assert d["time_constants"] == pytest.approx([C / G], rel=1e-6)
    assert d["operating_point"]["T"][0] == pytest.approx(T_inf, rel=1e-12)
    # the step response of the exported model is the first-order lag
    import control

    t = np.linspace(0.0, 5 * C / G, 50)
    resp = control.step_response(sys[0, 0], t)
    np.testing.assert_allclose(np.squeeze(resp.outputs), (1 - np.exp(-t * G / C)) / G,
                               rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("options", [dict(thermal_nodes="two"), dict(heat_loss_model="natural"),
                                     dict(thermal_nodes="two", heat_loss_model="natural")])
def test_thermal_options_simulator_matches_lsoda(options):
    from tcp_muscle.identification.simulate import held_power, temperature_modal, temperature_rk4

    q = TRUE.replace(**options)
    t = np.round(np.arange(0.0, 60.0 + 1e-9, 0.1), 10)
    r = make_run("x", t, np.where((t > 10.05) & (t < 40.0), 2.0, 0.5), np.full(t.size, 0.1),
                 np.full(t.size, 0.5), np.full(t.size, T_AMB))
    drift, delay = 0.01, -0.03           # switch 0.03 s before the sample that shows it
    Pa, Pb, f = held_power(r, delay)
    n = thermal.n_states(q)
    ref, x = np.empty((t.size, n)), thermal.initial_state(q, T_AMB)
    ref[0] = x
    for a, b, P in ((0.0, 10.1 + delay, 0.5), (10.1 + delay, 40.0 + delay, 2.0),
                    (40.0 + delay, 60.0, 0.5)):
        m = (t > a) & (t <= b)
        sol = solve_ivp(lambda tt, y, P=P: thermal.state_rhs(q, list(y), P, T_AMB + drift * tt),
                        (a, b), x, method="LSODA", rtol=1e-11, atol=1e-10, dense_output=True)
        ref[m], x = sol.sol(t[m]).T, list(sol.y[:, -1])
    rk = temperature_rk4(q, t, Pa, r.T_amb, T_AMB, P_end=Pb, switch=f, drift=drift)
    assert np.max(np.abs(rk - ref)) < 2e-5
    if q.heat_loss_model == "linear":
        modal = temperature_modal(q, t, Pa, r.T_amb, T_AMB, P_end=Pb, switch=f, drift=drift)
        assert np.max(np.abs(modal - ref)) < 1e-6


def _model_truth(q):
    return truth_runs(lambda x, P, Ta: thermal.state_rhs(q, list(x), P, Ta),
                      nodes=thermal.n_states(q))


@pytest.mark.slow
def test_structure_comparison_finds_the_natural_heat_loss():
    from tcp_muscle.identification.structures import compare

    q = TRUE.replace(heat_loss_model="natural", convection_factor=1.3)
    ident = compare(_model_truth(q), START)
    sec = ident.extra["structures"]
    assert sec["chosen"] == "one-natural"
    assert {r["structure"]: r["misfits"] for r in sec["table"]}["one-linear"] == 6
    assert ident.params.heat_loss_model == "natural" and ident.warnings == ()
    f = ident.fit
    for name in ("convection_factor", "specific_heat", "coil_radius",
                 "thermal_torsion_efficiency"):
        v, s, true = f.value(name), f.stderr(name), getattr(q, name)
        assert abs(v - true) <= 3 * s and abs(v / true - 1) <= 0.01, (name, v, true, s)


@pytest.mark.slow
def test_structure_comparison_finds_the_second_node():
    from tcp_muscle.identification.structures import compare

    q = TRUE.replace(thermal_nodes="two", core_fraction=0.6, internal_conductance=0.08)
    ident = compare(_model_truth(q), START)
    sec = ident.extra["structures"]
    assert sec["chosen"] == "two-linear" and ident.params.thermal_nodes == "two"
    # the one-node fit misfits every output; the chosen one none (the two-node parameters
    # correlate with h_conv: that is reported, and is the only kind of warning)
    assert {r["structure"]: r["misfits"] for r in sec["table"]}["one-linear"] == 6
    assert {w.kind for w in ident.warnings} <= {"correlation"}
    f = ident.fit
    for name in MOVED + ("core_fraction", "internal_conductance"):
        v, s, true = f.value(name), f.stderr(name), getattr(q, name)
        assert abs(v - true) <= 3 * s and abs(v / true - 1) <= 0.01, (name, v, true, s)
