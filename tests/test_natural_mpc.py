"""The MPC with the ``natural`` heat loss (natural convection and radiation): its prediction
step against an adaptive integration of the library's ODE, the Gauss-Newton sensitivities
against finite differences, the two-node refusal, and the closed loop on the standard
scenario against the tracking bound under the same limits."""

from __future__ import annotations

import numpy as np
import pytest

from tcp_muscle.controllers.mpc import MPC
from tcp_muscle.controllers.prediction import prediction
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


def test_two_node_natural_prediction_is_refused_by_name():
    p = NATURAL.replace(thermal_nodes="two")
    with pytest.raises(ValueError, match=r"heat_loss_model = 'natural' with thermal_nodes = "
                                         r"'two'.*allowed"):
        MPC(p)


@pytest.mark.slow
def test_natural_mpc_tracks_the_standard_scenario_and_holds_T_max():
    """Natural heat loss in the plant and the controller's model: the run ends without a
    plant error, never above T_max, and within 2 % of the best RMSE any controller can reach
    on it under the same limits (the causal tracking bound)."""
    s = run_experiment(TrackingSettings(controller="mpc", params=NATURAL, plant="library",
                                        bound=True))
    assert s["status"] == "ok"
    assert s["limit_violations"] == 0
    assert s["max_temperature"] < T_MAX
    assert s["rmse_over_bound"] <= 1.02
