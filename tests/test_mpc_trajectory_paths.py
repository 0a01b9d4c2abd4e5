"""The MPC result's planned trajectory (``MPCResult.temperatures`` and ``.outputs``), whose
contraction is continued from the last linearisation's equilibria, against the library's own
equilibrium solver (:func:`tcp_muscle.model.coil_equilibrium`) at the temperatures of the
plan: on samples of a closed loop (linear and natural heat loss, one and two thermal nodes)
and for points far from the previous equilibria, which must be solved again."""

from __future__ import annotations

import numpy as np
import pytest

from tcp_muscle.controllers.mpc import MPC
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.model import coil_equilibrium, presets

T_AMB = 298.15
LOAD, LOAD_AFTER = 0.981, 1.4        # [N]; the load steps at sample STEP_AT
STEP_AT = 12
SAMPLES = 20
CHECKED = (0, 1, 5, STEP_AT, STEP_AT + 1, SAMPLES - 1)


def _plan_temperatures(mpc: MPC, z0: np.ndarray, plan: np.ndarray, d: float) -> np.ndarray:
    """Core temperature [K] at every sample of the horizon: the prediction's thermal step
    over each sample, the moves held over their blocks."""
    step = prediction(mpc.params).state_step(mpc.s.dt)
    z, Ts = np.asarray(z0, dtype=float), []
    for j in mpc.block:
        z = np.asarray(step(z, plan[j] + d, T_AMB)).ravel()
        Ts.append(z[0])
    return np.asarray(Ts)


def _library_outputs(p, T: np.ndarray, F: float) -> np.ndarray:
    return np.asarray([coil_equilibrium(p, float(Ti), F).contraction for Ti in T])


def _reference(t: np.ndarray) -> np.ndarray:
    """A contraction step up, then a smaller one down [1]."""
    return np.where(t < 2.0, 0.0, np.where(t < 20.0, 0.03, 0.015))


def _check(mpc: MPC, res, z0: np.ndarray, F: float, d: float = 0.0) -> None:
    Ts = _plan_temperatures(mpc, z0, res.plan, d)
    # the temperatures are those of the plan (the same step, evaluated here by itself)
    np.testing.assert_allclose(res.temperatures, Ts[mpc.node_idx], rtol=0, atol=1e-9)
    want = _library_outputs(mpc.params, Ts[mpc.out_idx], F)
    # dc/dT ~ 1e-3 / K: a 1e-9 K difference in temperature is 1e-12 in contraction
    np.testing.assert_allclose(res.outputs, want, rtol=1e-9, atol=1e-12)


CASES = {
    "linear-one-node": presets.paper_3x3(),
    "natural-one-node": presets.paper_3x3(heat_loss_model="natural"),
    "linear-two-node": presets.paper_3x3(thermal_nodes="two"),
    "natural-two-node": presets.paper_3x3(heat_loss_model="natural", thermal_nodes="two"),
}


@pytest.fixture(scope="module")
def mpcs() -> dict[str, MPC]:
    """The cases' MPCs, each built once in the module (a natural heat loss's takes seconds)."""
    return {}


def _mpc(mpcs: dict[str, MPC], case: str) -> MPC:
    if case not in mpcs:
        mpcs[case] = MPC(CASES[case], T_amb=T_AMB)
    return mpcs[case]


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_trajectory_equals_the_library_equilibrium(mpcs, case):
    p = CASES[case]
    mpc = _mpc(mpcs, case)
    step = prediction(p).state_step(mpc.s.dt)
    z = np.full(mpc.nz, T_AMB)
    P_prev, restarts_steady = 0.0, []
    for k in range(SAMPLES):
        F = LOAD if k < STEP_AT else LOAD_AFTER
        before = mpc.newton_restarts
        res = mpc.solve(z, F, _reference(k * mpc.s.dt + mpc.out_times), P_prev)
        if k in CHECKED:
            _check(mpc, res, z, F)
        if 2 <= k < STEP_AT:
            restarts_steady.append(mpc.newton_restarts - before)
        P_prev = res.power
        z = np.asarray(step(z, P_prev, T_AMB)).ravel()
    assert res.plan.max() > 0.0               # the loop heats: the check covers a transient
    # between the start and the load step the continuation holds (no cold solves), so the
    # checks above are of the continued equilibria
    assert sum(restarts_steady) == 0


@pytest.fixture(scope="module")
def linear_mpc():
    return MPC(presets.paper_3x3(), T_amb=T_AMB)


def _plan(mpc: MPC) -> tuple[np.ndarray, np.ndarray, float]:
    """A heating plan from 330 K under 0.8 N: (z0, moves [W], load [N])."""
    return np.array([330.0]), np.linspace(0.5, 1.5, mpc.N), 0.8


def test_points_far_from_the_previous_equilibria_are_solved_again(linear_mpc):
    mpc = linear_mpc
    z0, plan, F = _plan(mpc)
    To = _plan_temperatures(mpc, z0, plan, 0.0)[mpc.out_idx]
    want = _library_outputs(mpc.params, To, F)
    # previous equilibria: the first half of the points at the plan's temperatures, the
    # second half 60 K hotter (the predictor starts far off there)
    half = mpc.K // 2
    To_prev = To.copy()
    To_prev[half:] += 60.0
    mpc._output_slopes(To_prev, F)
    restarts = mpc.newton_restarts
    _, y = mpc._planned_outputs(z0, plan, T_AMB, F, 0.0, True)
    assert mpc.newton_restarts == restarts + 1
    np.testing.assert_allclose(y, want, rtol=1e-9, atol=1e-12)
    # from the plan's own equilibria every point continues (no restart), to the same values
    mpc._output_slopes(To, F)
    restarts = mpc.newton_restarts
    _, y = mpc._planned_outputs(z0, plan, T_AMB, F, 0.0, True)
    assert mpc.newton_restarts == restarts
    np.testing.assert_allclose(y, want, rtol=1e-9, atol=1e-12)


def test_a_residual_inside_the_guarantee_but_above_the_newton_tolerance_is_solved_again(
        linear_mpc):
    """From equilibria 20 K and 0.8 N away two corrections leave a residual of about 1e-10:
    inside the library's guarantee, yet the contraction there is off by about that much."""
    mpc = linear_mpc
    z0, plan, F = _plan(mpc)
    To = _plan_temperatures(mpc, z0, plan, 0.0)[mpc.out_idx]
    mpc._output_slopes(To + 20.0, F + 0.8)
    restarts = mpc.newton_restarts
    _, y = mpc._planned_outputs(z0, plan, T_AMB, F, 0.0, True)
    assert mpc.newton_restarts == restarts + 1
    np.testing.assert_allclose(y, _library_outputs(mpc.params, To, F), rtol=1e-9, atol=1e-12)


def test_without_a_linearisation_every_point_is_solved_from_the_reference_state(mpcs):
    p = CASES["natural-one-node"]
    # the closed loop's MPC when it ran before (the cold path uses none of its past solves);
    # never one the closed loop would then start from
    mpc = mpcs.get("natural-one-node") or MPC(p, T_amb=T_AMB)
    z0 = np.array([360.0])
    plan = np.full(mpc.N, 1.0)
    F = 1.2
    restarts = mpc.newton_restarts
    Tt, y = mpc._planned_outputs(z0, plan, T_AMB, F, 0.1, False)
    assert mpc.newton_restarts == restarts          # not a fallback: the cold path itself
    Ts = _plan_temperatures(mpc, z0, plan, 0.1)
    np.testing.assert_allclose(Tt, Ts[mpc.node_idx], rtol=0, atol=1e-9)
    np.testing.assert_allclose(y, _library_outputs(p, Ts[mpc.out_idx], F), rtol=1e-9,
                               atol=1e-12)
