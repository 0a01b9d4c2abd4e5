"""The controllers' fast evaluation paths against the plain ones: implicit-differentiation
slopes of the contraction against finite differences of the library's equilibrium, and the
buffered CasADi call against the ordinary one."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tcp_muscle.controllers.buffered import BufferedFunction
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.model import TCPModelError, coil_equilibrium, presets

P = presets.paper_3x3()
PR = prediction(P)


def _contraction(T: float, F: float) -> float:
    return coil_equilibrium(P, T, F).contraction


@pytest.mark.parametrize("T", [300.0, 330.0, 365.0, 395.0])
@pytest.mark.parametrize("F", [0.1, 1.0, 1.8])
def test_contraction_slopes_match_finite_differences_of_the_library(T, F):
    try:
        _contraction(T + 0.01, F + 1e-3)
    except TCPModelError:
        pytest.fail(f"the grid point T = {T} K, F = {F} N must be a valid equilibrium")
    c, dT, dF = (float(v) for v in PR.contraction_slopes(T, F))
    assert c == pytest.approx(_contraction(T, F), abs=1e-12)
    hT, hF = 1e-3, 1e-4
    fdT = (_contraction(T + hT, F) - _contraction(T - hT, F)) / (2 * hT)
    fdF = (_contraction(T, F + hF) - _contraction(T, F - hF)) / (2 * hF)
    # central differences: truncation O(h^2 c''') well below 1e-6 relative here
    assert dT == pytest.approx(fdT, rel=1e-6)
    assert dF == pytest.approx(fdF, rel=1e-6)


def test_contraction_slopes_equal_automatic_differentiation_of_the_iteration():
    T, F = ca.SX.sym("T"), ca.SX.sym("F")
    y = PR.contraction(T, F)
    ad = ca.Function("ad", [T, F], [ca.jacobian(y, T), ca.jacobian(y, F)])
    for Tv in np.linspace(300.0, 395.0, 9):
        for Fv in (0.0, 0.5, 1.5):
            _, dT, dF = PR.contraction_slopes(Tv, Fv)
            aT, aF = ad(Tv, Fv)
            # the converged iteration: both are the equilibrium's derivatives to round-off
            assert float(dT) == pytest.approx(float(aT), rel=1e-12, abs=1e-15)
            assert float(dF) == pytest.approx(float(aF), rel=1e-12, abs=1e-15)


def _function():
    x, m, s = ca.MX.sym("x", 3), ca.MX.sym("m", 2, 3), ca.MX.sym("s")
    return ca.Function("f", [x, m, s], [ca.mtimes(m, x) * s, m.T * s, ca.sum1(x)])


def test_buffered_call_equals_the_ordinary_call():
    f = _function()
    fb = BufferedFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x, m, s = rng.normal(size=3), rng.normal(size=(2, 3)), float(rng.normal())
        want = [np.asarray(v) for v in f(x, m, s)]
        got = fb(x, m, s)
        np.testing.assert_array_equal(got[0], want[0].ravel())
        np.testing.assert_array_equal(got[1], want[1])
        assert got[1].shape == (3, 2)
        np.testing.assert_array_equal(got[2], want[2].ravel())


def test_buffered_call_refuses_a_wrong_size_and_a_sparse_function():
    fb = BufferedFunction(_function())
    with pytest.raises(ValueError, match="'i0'.* 4 entries; allowed: 3"):
        fb(np.ones(4), np.ones((2, 3)), 1.0)
    with pytest.raises(TypeError, match="takes 3 inputs"):
        fb(np.ones(3), np.ones((2, 3)))
    x = ca.SX.sym("x", 2)
    sparse = ca.Function("g", [x], [ca.diag(x)])
    with pytest.raises(ValueError, match="sparse"):
        BufferedFunction(sparse)


def _reference_solution(T: float, F: float):
    z = np.zeros(3)
    return PR.contraction_continuation(6)(T, F, T, F, np.asarray(PR.reference_state), z, z)


def test_continuation_from_the_reference_state_is_the_contraction():
    for T in (300.0, 350.0, 395.0):
        for F in (0.0, 1.0, 1.8):
            y, dT, x, _, _, res = _reference_solution(T, F)
            _, sT, _ = PR.contraction_slopes(T, F)
            # the same iterations (in another order of the same operations: round-off)
            assert float(y) == pytest.approx(float(PR.contraction(T, F)), abs=1e-15)
            assert float(dT) == pytest.approx(float(sT), rel=1e-12)
            assert float(res) < 1e-12
            state = coil_equilibrium(P, T, F)
            np.testing.assert_allclose(np.asarray(x).ravel(), state.x, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("dT,dF", [(0.5, 0.0), (5.0, 0.05), (10.0, 0.3), (-10.0, -0.3)])
def test_two_corrections_from_a_neighbour_reach_the_library_equilibrium(dT, dF):
    T0, F0 = 340.0, 1.0
    _, _, x, sT, sF, _ = _reference_solution(T0, F0)
    warm = PR.contraction_continuation()
    y, _, _, _, _, res = warm(T0 + dT, F0 + dF, T0, F0, x, sT, sF)
    assert float(res) < 1e-12
    assert float(y) == pytest.approx(_contraction(T0 + dT, F0 + dF), abs=1e-12)


def test_the_mpc_restarts_the_continuation_when_its_residual_is_not_small():
    from tcp_muscle.controllers.mpc import MPC

    mpc = MPC(P)
    K = mpc.K
    To = np.full(K, 320.0)
    mpc._output_slopes(To, 0.5)
    restarts = mpc.newton_restarts
    # a load far from the previous one: the predictor's start is far off
    y, dy = (v.copy() for v in mpc._output_slopes(To + 60.0, 2.0))
    assert mpc.newton_restarts == restarts + 1
    want, slope, _, _, _, _ = _reference_solution(380.0, 2.0)
    np.testing.assert_allclose(y, float(want), rtol=0, atol=1e-15)
    np.testing.assert_allclose(dy, float(slope), rtol=1e-14)
    # near the previous one it continues
    mpc._output_slopes(To + 61.0, 2.0)
    assert mpc.newton_restarts == restarts + 1
