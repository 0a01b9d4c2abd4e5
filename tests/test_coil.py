"""Coil equilibrium (model/coil.py, Sec. 3.6, Eqs. 49-58): equilibrium, derivatives, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tcp_muscle.model import coil, presets
from tcp_muscle.model.errors import CoilContactError, OverloadError, TCPModelError
from tcp_muscle.model.parameters import rope_envelope_radius
from tcp_muscle.model.section import rope_thermal_strains, section_constants

PRESET_NAMES = ["paper_3x3", "fem_single_fiber", "monofilament"]
VARIANTS = [{}, dict(end_condition="torque_free"), dict(bending="wire_rope")]
CASES = [(n, v) for n in PRESET_NAMES for v in VARIANTS]
CASE_IDS = [f"{n}-{'-'.join(v.values()) or 'default'}" for n, v in CASES]
TEMPS = [298.15, 320.0, 345.0, 370.0]
LOADS = [0.0, 0.02, 0.1, 0.25]


def _p(name, **kw):
    return presets.PRESETS[name](**kw)


def _res(c, x, F, T):
    eth, tth, e2 = rope_thermal_strains(c, T)
    return np.array(coil.residual_jacobian(c, x[0], x[1], x[2], F, eth, tth, e2)[0])


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_equilibrium_residual_and_balance_on_grid(name, kw):
    """Residual <= 1e-10 (re-evaluated here) and the Eq. 56 balances plus end condition hold,
    restated from the section resultants; no NaN in any output."""
    p = _p(name, **kw)
    c = section_constants(p)
    for T in TEMPS:
        for F in LOADS:
            s = coil.coil_equilibrium(p, T, F)
            for f in dataclasses.fields(s):
                v = getattr(s, f.name)
                assert math.isfinite(v), (f.name, T, F)
            x = s.x
            assert np.max(np.abs(_res(c, x, F, T))) <= 1e-10
            assert s.residual <= 1e-10
            eth, tth, e2 = rope_thermal_strains(c, T)
            FT, MB, MT = coil.section_resultants(c, *x, eth, tth, e2)
            st, ct = math.sin(x[1]), math.cos(x[1])
            assert abs(FT - F * st) <= 1e-9 * c.K11                       # Eq. 56a
            assert abs(MT * ct - MB * st - F * x[2]) <= 1e-9 * c.K22 * c.k0   # Eq. 56b-c
            Mc = MB * ct + MT * st
            if p.end_condition == "torque_free":
                assert abs(Mc) <= 1e-9 * c.K22 * c.k0 and s.end_torque == 0.0
            else:   # coil turns conserved: l (1 + eps) cos th / R = l cos th0 / R0
                assert (1 + x[0]) * ct / x[2] == pytest.approx(
                    math.cos(p.coil_angle) / p.coil_radius, rel=1e-10)
                assert s.end_torque == pytest.approx(Mc, rel=1e-9, abs=1e-15)
            L = p.coil_length / math.sin(p.coil_angle) * (1 + x[0]) * st
            assert s.length == pytest.approx(L, rel=1e-13)
            assert s.contraction == pytest.approx((p.coil_length - L) / p.coil_length,
                                                  abs=1e-13)


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_residual_jacobian_against_central_differences(name, kw):
    p = _p(name, **kw)
    c = section_constants(p)
    T, F = 340.0, 0.1
    s = coil.coil_equilibrium(p, T, F)
    # off equilibrium as well as at it
    for x in (s.x, (s.rope_strain + 3e-3, s.coil_angle + 0.02, s.coil_radius * 1.03)):
        eth, tth, e2 = rope_thermal_strains(c, T)
        _, J, drdF = coil.residual_jacobian(c, *x, F, eth, tth, e2)
        J = np.array(J)
        steps = (1e-6, 1e-6, 1e-6 * x[2])
        Jfd = np.zeros((3, 3))
        for j in range(3):
            xp, xm = list(x), list(x)
            xp[j] += steps[j]
            xm[j] -= steps[j]
            Jfd[:, j] = (_res(c, xp, F, T) - _res(c, xm, F, T)) / (2 * steps[j])
        scale = np.abs(J).max(axis=1, keepdims=True)
        assert np.all(np.abs(J - Jfd) <= 1e-6 * scale + 1e-7), (J, Jfd)
        dF = 1e-4
        dfd = (_res(c, x, F + dF, T) - _res(c, x, F - dF, T)) / (2 * dF)
        np.testing.assert_allclose(np.array(drdF), dfd, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_residual_temperature_derivative_against_finite_differences(name, kw):
    p = _p(name, **kw)
    c = section_constants(p)
    s = coil.coil_equilibrium(p, 330.0, 0.05)
    for x in (s.x, (s.rope_strain - 2e-3, s.coil_angle + 0.01, s.coil_radius * 0.98)):
        for T in (300.0, 360.0):
            d = 1e-2
            fd = (_res(c, x, 0.05, T + d) - _res(c, x, 0.05, T - d)) / (2 * d)
            an = np.array(coil.residual_temperature_derivative(c, *x, T))
            np.testing.assert_allclose(an, fd, rtol=1e-7, atol=1e-9 * np.abs(fd).max())
            assert np.abs(fd).max() > 0


def test_residual_vectorised_equals_scalar():
    p = presets.paper_3x3(end_condition="torque_free")
    c = section_constants(p)
    eps = np.array([0.0, 1e-3, -2e-3])
    th = np.array([0.3, 0.35, 0.4])
    R = np.array([1.2e-3, 1.3e-3, 1.4e-3])
    F = np.array([0.0, 0.1, 0.2])
    T = np.array([300.0, 330.0, 360.0])
    eth, tth, e2 = rope_thermal_strains(c, T)
    rv, Jv, dv = coil.residual_jacobian(c, eps, th, R, F, eth, tth, e2, xp=np)
    for k in range(3):
        r, J, d = coil.residual_jacobian(c, eps[k], th[k], R[k], F[k], eth[k], tth[k], e2[k])
        def at(v, k=k):
            return np.broadcast_to(v, eps.shape)[k]   # constant entries stay scalars

        np.testing.assert_allclose([at(v) for v in rv], r, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose([[at(v) for v in row] for row in Jv], J, rtol=1e-14,
                                   atol=1e-12)
        np.testing.assert_allclose([at(v) for v in dv], d, rtol=1e-14, atol=1e-15)


def test_solve3_equals_numpy_linalg_solve():
    rng = np.random.default_rng(12345)
    for _ in range(50):
        A = rng.normal(size=(3, 3)) + 0.5 * np.eye(3)
        b = rng.normal(size=3)
        x = coil.solve3(tuple(map(tuple, A)), tuple(b))
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10,
                                   atol=1e-12 * np.abs(np.linalg.solve(A, b)).max())
    # elementwise on arrays
    A = rng.normal(size=(3, 3, 20)) + 2.0 * np.eye(3)[:, :, None]
    b = rng.normal(size=(3, 20))
    x = np.array(coil.solve3(tuple(tuple(A[i, j] for j in range(3)) for i in range(3)),
                             tuple(b)))
    ref = np.linalg.solve(np.moveaxis(A, -1, 0), np.moveaxis(b, -1, 0)[..., None])[..., 0]
    np.testing.assert_allclose(x.T, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_stiffness_and_sensitivity_against_finite_differences(name, kw):
    p = _p(name, **kw)
    for T, F in ((298.15, 0.05), (350.0, 0.2)):
        s = coil.coil_equilibrium(p, T, F)
        dF = 1e-4
        Lp = coil.coil_equilibrium(p, T, F + dF).length
        Lm = coil.coil_equilibrium(p, T, F - dF).length
        k_fd = 2 * dF / (Lp - Lm)
        assert s.stiffness == pytest.approx(k_fd, rel=1e-6)
        assert s.stiffness > 0
        dT = 1e-2
        LTp = coil.coil_equilibrium(p, T + dT, F).length
        LTm = coil.coil_equilibrium(p, T - dT, F).length
        dLdT, dLdF = coil.coil_sensitivity(p, s)
        assert dLdT == pytest.approx((LTp - LTm) / (2 * dT), rel=1e-6)
        assert dLdF == pytest.approx((Lp - Lm) / (2 * dF), rel=1e-6)
        assert dLdF == pytest.approx(1.0 / s.stiffness, rel=1e-12)


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_unloaded_at_reference_temperature_is_fabricated_geometry(name, kw):
    p = _p(name, **kw)
    s = coil.coil_equilibrium(p, p.T_ref, 0.0)
    assert abs(s.contraction) <= 1e-14
    assert abs(s.actuation_strain) <= 1e-14
    assert abs(s.rope_strain) <= 1e-14
    assert s.coil_angle == pytest.approx(p.coil_angle, abs=1e-14)
    assert s.coil_radius == pytest.approx(p.coil_radius, rel=1e-13)
    assert s.length == pytest.approx(p.coil_length, rel=1e-13)
    assert abs(s.recovery_torque) < 1e-15 and abs(s.bending_moment) < 1e-15


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_homochiral_contracts_heterochiral_extends_on_heating(name, kw):
    temps = [298.15, 310.0, 325.0, 340.0, 360.0]
    for F in (0.0, 0.1):
        hom = [coil.coil_equilibrium(_p(name, **kw), T, F).contraction for T in temps]
        het = [coil.coil_equilibrium(_p(name, coil_chirality=-1, **kw), T, F).contraction
               for T in temps]
        assert np.all(np.diff(hom) > 0), hom
        assert np.all(np.diff(het) < 0), het
        assert hom[-1] > 0.01 and het[-1] < -0.01


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_isometric_round_trip(name):
    p = _p(name)
    for T, F in ((298.15, 0.05), (340.0, 0.1), (360.0, 0.2)):
        s = coil.coil_equilibrium(p, T, F)
        si = coil.coil_isometric(p, T, s.length)
        assert si.load == pytest.approx(F, rel=1e-8, abs=1e-12)
        assert si.coil_angle == pytest.approx(s.coil_angle, rel=1e-10)
        assert si.coil_radius == pytest.approx(s.coil_radius, rel=1e-10)
        assert si.length == s.length
        # warm-started isometric agrees too
        si2 = coil.coil_isometric(p, T, s.length, guess=s)
        assert si2.load == pytest.approx(F, rel=1e-8, abs=1e-12)


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_batch_equals_scalar_elementwise(name, kw):
    p = _p(name, **kw)
    T = np.array(TEMPS)[:, None]
    F = np.array(LOADS)[None, :]
    b = coil.coil_equilibrium_batch(p, T, F)
    assert b.length.shape == (len(TEMPS), len(LOADS))
    for i, t in enumerate(TEMPS):
        for j, f in enumerate(LOADS):
            s = coil.coil_equilibrium(p, t, f)
            assert b.length[i, j] == pytest.approx(s.length, rel=1e-11)
            assert b.contraction[i, j] == pytest.approx(s.contraction, abs=1e-11)
            assert b.coil_angle[i, j] == pytest.approx(s.coil_angle, rel=1e-11)
            assert b.coil_radius[i, j] == pytest.approx(s.coil_radius, rel=1e-11)
            assert b.rope_strain[i, j] == pytest.approx(s.rope_strain, abs=1e-12)
            assert b.residual[i, j] <= 1e-10
    assert np.all(np.isfinite(b.length))


@pytest.mark.parametrize("name,kw", CASES, ids=CASE_IDS)
def test_warm_start_equals_cold_start(name, kw):
    p = _p(name, **kw)
    prev = coil.coil_equilibrium(p, 300.0, 0.05)
    for T, F in ((320.0, 0.05), (340.0, 0.2), (305.0, 0.0)):
        cold = coil.coil_equilibrium(p, T, F)
        for guess in (prev, prev.x):
            warm = coil.coil_equilibrium(p, T, F, guess=guess)
            assert warm.length == pytest.approx(cold.length, rel=1e-11)
            assert warm.coil_angle == pytest.approx(cold.coil_angle, rel=1e-11)
            assert warm.coil_radius == pytest.approx(cold.coil_radius, rel=1e-11)
        prev = cold


# ------------------------------------------------------------------------------------------
# Errors
# ------------------------------------------------------------------------------------------


def _check_err(err: TCPModelError, T: float, F: float) -> None:
    assert err.temperature == T and err.load == F
    assert isinstance(err.residual, float) and not math.isnan(err.residual)
    msg = str(err)
    assert f"{T:.6g}" in msg and f"{F:.6g}" in msg


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_overload_error_for_huge_load(name):
    p = _p(name)
    with pytest.raises(OverloadError) as exc:
        coil.coil_equilibrium(p, 330.0, 1e4)
    _check_err(exc.value, 330.0, 1e4)
    with pytest.raises(OverloadError):
        coil.coil_equilibrium_batch(p, np.array([300.0, 330.0]), np.array([0.1, 1e4]))


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_contact_error_when_heated_coil_closes(name):
    """Coil angle 2 % above the contact angle atan(a/(pi R_c0)): heating the homochiral coil
    contracts it into contact; the state is not returned."""
    p = _p(name)
    a = rope_envelope_radius(p)
    th_c = math.atan(a / (math.pi * p.coil_radius))
    q = p.replace(coil_angle=1.02 * th_c)
    assert coil.coil_equilibrium(q, q.T_ref, 0.0).coil_angle == pytest.approx(1.02 * th_c)
    with pytest.raises(CoilContactError) as exc:
        coil.coil_equilibrium(q, 330.0, 0.0)
    _check_err(exc.value, 330.0, 0.0)
    assert exc.value.residual <= 1e-10       # a converged state, rejected physically
    with pytest.raises(CoilContactError):
        coil.coil_equilibrium_batch(q, np.array([q.T_ref, 330.0]), 0.0)


@pytest.mark.parametrize("bad", [-1.0, -1e-12, float("nan"), float("inf"), "0.1", None])
def test_bad_load_raises_value_error(bad):
    p = presets.paper_3x3()
    with pytest.raises(ValueError) as exc:
        coil.coil_equilibrium(p, 330.0, bad)
    assert "load" in str(exc.value) and repr(bad) in str(exc.value)


@pytest.mark.parametrize("bad", [100.0, 233.0, 453.2, 600.0, float("nan"), float("-inf")])
def test_bad_temperature_raises_value_error(bad):
    p = presets.paper_3x3()
    with pytest.raises(ValueError) as exc:
        coil.coil_equilibrium(p, bad, 0.1)
    assert "temperature" in str(exc.value) and repr(bad) in str(exc.value)
    with pytest.raises(ValueError):
        coil.coil_equilibrium_batch(p, np.array([300.0, bad]), 0.1)
    with pytest.raises(ValueError):
        coil.coil_isometric(p, bad, 0.09)


def test_batch_bad_load_raises_value_error():
    p = presets.paper_3x3()
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="load"):
            coil.coil_equilibrium_batch(p, 300.0, np.array([0.1, bad]))


def test_temperature_range_ends_accepted():
    p = presets.paper_3x3(coil_chirality=-1)
    for T in (coil.T_MIN, coil.T_MAX):
        s = coil.coil_equilibrium(p, T, 0.05)
        assert math.isfinite(s.length)
