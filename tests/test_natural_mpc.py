"""The MPC with the ``natural`` heat loss (natural convection and radiation): its prediction
step against an adaptive integration of the library's ODE, the Gauss-Newton sensitivities
against finite differences, the two-node exponential-Euler step (exact for the linear heat
loss, against an adaptive integration for the natural one), and the closed loops on the
standard scenario against the tracking bound under the same limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.controllers.mpc import MPC
from tcp_muscle.controllers.prediction import exponential_euler_2, prediction, state_matrices
from tcp_muscle.experiments.loop import TrackingSettings, run_experiment
from tcp_muscle.model import presets, thermal

NATURAL = presets.paper_3x3().replace(heat_loss_model="natural")
T_MAX = 393.15


def test_prediction_step_matches_an_adaptive_integration():
    pr = prediction(NATURAL)
    worst = 0.0
    for T0 in np.linspace(298.15, 400.0, 9):
        for P in (0.0, 1.0, 3.0, 5.0):
            a = float(pr.step(T0, P, 298.15, 0.2))
            b = thermal.advance(NATURAL, float(T0), P, 298.15, 0.2)   # LSODA, rtol 1e-12
            worst = max(worst, abs(a - b))
    assert worst < 2e-5


@pytest.mark.slow
def test_gauss_newton_sensitivities_match_finite_differences():
    mpc = MPC(NATURAL)
    f = mpc.trajectory_sensitivities()
    z0, u = np.array([340.0]), np.linspace(1.0, 3.0, mpc.N)
    T, S = (np.asarray(v) for v in f(z0, u, 298.15, 0.1))
    idx = mpc.node_idx
    for j in (0, mpc.N // 2, mpc.N - 1):
        du = np.zeros(mpc.N)
        du[j] = 1e-4
        Tp, _ = f(z0, u + du, 298.15, 0.1)
        Tm, _ = f(z0, u - du, 298.15, 0.1)
        fd = (np.asarray(Tp) - np.asarray(Tm)).ravel()[idx] / 2e-4
        assert np.max(np.abs(S[idx, j] - fd)) < 1e-3 * np.max(np.abs(S[idx, :]))
    # and the temperatures are those of the prediction stepped sample by sample
    pr, Tk, Tt = prediction(NATURAL), 340.0, []
    for j in mpc.block:
        Tk = float(pr.step(Tk, u[j] + 0.1, 298.15, mpc.s.dt))
        Tt.append(Tk)
    assert np.max(np.abs(T.ravel()[idx] - np.asarray(Tt)[idx])) < 1e-4


def test_two_node_exponential_euler_is_exact_for_linear_heat_loss():
    """For the linear heat loss the two-node exponential-Euler step is the exact ZOH solution:
    it equals the matrix exponential of the augmented system (scipy's expm)."""
    p = presets.paper_3x3().replace(thermal_nodes="two")
    Ad, bd, ed = state_matrices(p, 0.2)
    z0 = np.array([350.0, 340.0])
    zn, E, B = exponential_euler_2(p, z0, 2.0, 298.15, 0.2)
    assert np.max(np.abs(np.asarray(zn).ravel() - (Ad @ z0 + bd * 2.0 + ed * 298.15))) < 1e-9
    assert np.max(np.abs(np.asarray(E) - Ad)) < 1e-12
    assert np.max(np.abs(np.asarray(B).ravel() - bd)) < 1e-12


def test_two_node_natural_step_matches_an_adaptive_integration():
    p = NATURAL.replace(thermal_nodes="two")
    step = prediction(p).state_step(0.2)
    worst = 0.0
    for Tc in np.linspace(298.15, 400.0, 5):
        for P in (0.0, 2.0, 5.0):
            z0 = [float(Tc), max(298.15, float(Tc) - 5.0)]
            sol = solve_ivp(lambda _t, x, P=P: thermal.state_rhs(p, x, P, 298.15), (0.0, 0.2),
                            z0, method="LSODA", rtol=1e-12, atol=1e-10)
            worst = max(worst, float(np.max(np.abs(np.asarray(step(z0, P, 298.15)).ravel()
                                                   - sol.y[:, -1]))))
    assert worst < 2e-3          # second order: the heat loss's curvature near ambient


def test_exact_two_node_discretisation_refuses_natural_heat_loss_by_name():
    with pytest.raises(ValueError, match=r"heat_loss_model = 'natural' with thermal_nodes = "
                                         r"'two'.*allowed: heat_loss_model 'linear'"):
        state_matrices(NATURAL.replace(thermal_nodes="two"), 0.2)


@pytest.mark.slow
def test_two_node_natural_mpc_with_self_sensing_holds_T_max():
    """Two nodes and natural heat loss in plant and model, the resistance (which senses the
    core) as the only temperature sensor: no plant error, the core never above T_max, and
    the tracking within 2 % of the one-node natural MPC on the same scenario (its first 60 s:
    the upward steps and the hottest hold, +0.04 from 35 s)."""
    p = NATURAL.replace(thermal_nodes="two")
    two = run_experiment(TrackingSettings(controller="mpc", params=p, plant="library",
                                          measure_resistance=True, duration=60.0))
    one = run_experiment(TrackingSettings(controller="mpc", params=NATURAL, plant="library",
                                          measure_resistance=True, duration=60.0))
    assert two["status"] == "ok" and one["status"] == "ok"
    assert two["limit_violations"] == 0
    assert two["max_temperature"] < T_MAX
    assert two["rmse"] <= 1.02 * one["rmse"]


@pytest.mark.slow
def test_natural_mpc_tracks_the_standard_scenario_and_holds_T_max():
    """Natural heat loss in the plant and the controller's model: the run ends without a
    plant error, never above T_max, and within 2 % of the best RMSE any controller can reach
    on it under the same limits learning of the load step when it happens (the causal
    re-planning figure). The standard scenario to 10 s after its load step."""
    s = run_experiment(TrackingSettings(controller="mpc", params=NATURAL, plant="library",
                                        bound=True, duration=130.0))
    assert s["status"] == "ok"
    assert s["limit_violations"] == 0
    assert s["max_temperature"] < T_MAX
    assert s["rmse_over_replanning"] <= 1.02
    assert s["rmse_over_bound"] >= 1.0
