"""Helix geometry (paper Eqs. 2-8, 15-18) checked against the parametric curves themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import helix as hx

# (R, pitch): right-handed, left-handed (negative pitch), steep and flat helices
HELICES = [(1.0, 2.0), (0.3, 5.0), (2.0, 0.5), (1.0, -2.0), (1.28e-3, 4.6e-3)]
ALPHAS = [0.0, 0.7, 2.3, -1.9]


def _derivs(f, a: float, h: float):
    """First three derivatives of f at a by 5/7-point central stencils (O(h^4))."""
    fm3, fm2, fm1, f0, fp1, fp2, fp3 = (f(a + k * h) for k in range(-3, 4))
    d1 = (-fp2 + 8 * fp1 - 8 * fm1 + fm2) / (12 * h)
    d2 = (-fp2 + 16 * fp1 - 30 * f0 + 16 * fm1 - fm2) / (12 * h * h)
    d3 = (-fp3 + 8 * fp2 - 13 * fp1 + 13 * fm1 - 8 * fm2 + fm3) / (8 * h**3)
    return d1, d2, d3


@pytest.mark.parametrize("R,pitch", HELICES)
@pytest.mark.parametrize("alpha", ALPHAS)
def test_curvature_torsion_match_finite_differences_of_curve(R, pitch, alpha):
    """Eq. 4 vs kappa = |r' x r''|/|r'|^3, tau = (r' x r'').r'''/|r' x r''|^2 of Eq. 2."""
    d1, d2, d3 = _derivs(lambda a: hx.helix_point(R, pitch, a), alpha, 1e-2)
    c = np.cross(d1, d2)
    kappa_fd = np.linalg.norm(c) / np.linalg.norm(d1) ** 3
    tau_fd = float(np.dot(c, d3)) / float(np.dot(c, c))
    kappa, tau = hx.helix_curvature_torsion(R, pitch)
    assert kappa == pytest.approx(kappa_fd, rel=1e-6)
    assert tau == pytest.approx(tau_fd, rel=1e-5)
    # closed-form sanity: zeta is |dR/d alpha|
    assert hx.helix_metric(R, pitch) == pytest.approx(np.linalg.norm(d1), rel=1e-8)


@pytest.mark.parametrize("R,pitch", HELICES)
@pytest.mark.parametrize("alpha", ALPHAS)
def test_frenet_frame_orthonormal_and_equal_to_numerical_derivatives(R, pitch, alpha):
    """Eq. 3: T = r'/|r'|, N = T'/|T'|, B = T x N, an orthonormal right-handed triad."""
    T, N, B = hx.helix_frame(R, pitch, alpha)
    F = np.array([T, N, B])
    np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.cross(T, N), B, atol=1e-14)

    def tangent(a):
        d = _derivs(lambda x: hx.helix_point(R, pitch, x), a, 1e-3)[0]
        return d / np.linalg.norm(d)

    h = 1e-3
    T_num = tangent(alpha)
    dT = (-tangent(alpha + 2 * h) + 8 * tangent(alpha + h) - 8 * tangent(alpha - h)
          + tangent(alpha - 2 * h)) / (12 * h)
    N_num = dT / np.linalg.norm(dT)
    np.testing.assert_allclose(T, T_num, atol=1e-9)
    np.testing.assert_allclose(N, N_num, atol=1e-7)
    np.testing.assert_allclose(B, np.cross(T_num, N_num), atol=1e-7)


# ------------------------------------------------------------------------------------------
# Eq. 8: the Jacobian of the secondary helix
# ------------------------------------------------------------------------------------------

JAC_CASES = [
    # R, pitch, r, beta0, dbeta_ds
    (1.0, 2.0, 0.3, 0.4, 1.7),
    (1.0, 2.0, 0.3, 2.0, -3.0),
    (0.5, 4.0, 0.1, 0.0, 10.0),
    (2.0, 1.0, 0.5, 1.0, 0.0),
    (1.0, -2.0, 0.2, 0.3, 2.5),
]


def _jacobian_fd(R, pitch, r, beta0, dbeta_ds, alpha):
    zeta = hx.helix_metric(R, pitch)
    dbda = dbeta_ds * zeta          # d beta / d alpha, since ds = zeta d alpha

    def pt(a):
        return hx.secondary_helix_point(R, pitch, r, beta0, dbda, np.array([a]))[0]

    d1 = _derivs(pt, alpha, 1e-3)[0]
    return float(np.linalg.norm(d1)) / zeta, beta0 + dbda * alpha


@pytest.mark.parametrize("case", JAC_CASES)
@pytest.mark.parametrize("alpha", [0.0, 0.9, -2.1])
def test_hierarchical_jacobian_matches_curve(case, alpha):
    """Eq. 8 (as implemented) equals |dr/d alpha|/zeta of the Eq. 6 curve."""
    R, pitch, r, beta0, dbs = case
    num, beta = _jacobian_fd(R, pitch, r, beta0, dbs, alpha)
    assert hx.hierarchical_jacobian(R, pitch, r, beta, dbs) == pytest.approx(num, rel=1e-9)


def test_printed_eq8_disagrees_with_curve_while_implemented_agrees():
    """Eq. 8 as printed, (tau r + (db/ds) zeta), fails; the code's r (tau + db/ds) holds."""
    R, pitch, r, beta0, dbs = 1.0, 2.0, 0.3, 0.4, 1.7
    kappa, tau = hx.helix_curvature_torsion(R, pitch)
    zeta = hx.helix_metric(R, pitch)
    assert abs(zeta - r) > 0.5        # otherwise the two forms coincide
    for alpha in (0.0, 0.9, 2.5):
        num, beta = _jacobian_fd(R, pitch, r, beta0, dbs, alpha)
        printed = math.sqrt((1 - kappa * r * math.cos(beta)) ** 2 + (tau * r + dbs * zeta) ** 2)
        implemented = hx.hierarchical_jacobian(R, pitch, r, beta, dbs)
        assert implemented == pytest.approx(num, rel=1e-9)
        assert abs(printed - num) / num > 0.1


def test_secondary_helix_lies_at_distance_r_in_normal_plane():
    """Eq. 6: r(alpha) - R(alpha) has length r and is orthogonal to T."""
    R, pitch, r = 1.0, 2.0, 0.3
    alphas = np.linspace(-3, 3, 13)
    pts = hx.secondary_helix_point(R, pitch, r, 0.4, 2.2, alphas)
    base = hx.helix_point(R, pitch, alphas)
    d = pts - base
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), r, rtol=1e-13)
    for a, di in zip(alphas, d, strict=True):
        T, _, _ = hx.helix_frame(R, pitch, a)
        assert abs(np.dot(T, di)) < 1e-14


# ------------------------------------------------------------------------------------------
# Eq. 18: orthogonality of the contact chord and the principal normal
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("m", [2, 3, 4, 5, 7])
@pytest.mark.parametrize("alpha", [0.0, 0.4, 1.9, -2.7])
@pytest.mark.parametrize("i", [0, 1, 2])
def test_contact_vector_dot_normal_vanishes(m, alpha, i):
    assert abs(hx.contact_vector_dot_normal(1.3, m, alpha, i)) < 1e-12


@pytest.mark.parametrize("m", [3, 4, 6])
@pytest.mark.parametrize("dalpha", [0.0, 0.25, 1.1])
def test_contact_chord_orthogonal_to_normal_from_raw_geometry(m, dalpha):
    """Independent construction: filament centres on a helix of radius R with phase offsets
    2 pi k / m; the chord between neighbours i-1 (phase +d alpha) and i+1 (phase -d alpha)
    is orthogonal to filament i's principal normal (Eq. 18), for any symmetric offset."""
    R, pitch = 0.9, 3.7
    for alpha in (0.0, 0.8, -2.2):
        for i in range(m):
            ai = alpha + 2 * np.pi * i / m

            def centre(k, da, alpha=alpha):
                return hx.helix_point(R, pitch, alpha + da + 2 * np.pi * k / m)

            v = centre(i - 1, dalpha) - centre(i + 1, -dalpha)
            _, N, _ = hx.helix_frame(R, pitch, ai)
            # the check is not vacuous: the in-plane chord is non-zero
            assert np.linalg.norm(v[:2]) > 1e-3 * R
            assert abs(np.dot(v, N)) < 1e-13 * np.linalg.norm(v)
            # whereas a non-symmetric pair (i-1 and i+2) generally is not orthogonal
            if m >= 4:
                w = centre(i - 1, dalpha) - centre(i + 2, -dalpha)
                assert abs(np.dot(w, N)) > 1e-3 * np.linalg.norm(w)
