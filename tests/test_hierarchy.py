"""Filament -> bundle -> rope (paper Eqs. 10-48, Appendix A) against independent facts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import hierarchy as h
from tcp_muscle.model import presets
from tcp_muscle.model.parameters import bundle_reference_radius, rope_reference_radius

DEG = math.pi / 180.0

# ------------------------------------------------------------------------------------------
# Appendix A: Psi (Eq. A5) against the curve of a filament on a bent bundle (Eqs. 32-33)
# ------------------------------------------------------------------------------------------


def _bent_filament(rho: float, r: float, cot: float, b0: float):
    """Eq. 32-33 with N_arc = -(cos a, sin a, 0), B_arc = e3 and beta = b0 + rho cot/r a."""
    def curve(a):
        b = b0 + (rho * cot / r) * a
        return np.array([(rho - r * math.cos(b)) * math.cos(a),
                         (rho - r * math.cos(b)) * math.sin(a), r * math.sin(b)])
    return curve


def _d12(f, a: float, hstep: float):
    fm2, fm1, f0, fp1, fp2 = (f(a + k * hstep) for k in (-2, -1, 0, 1, 2))
    d1 = (-fp2 + 8 * fp1 - 8 * fm1 + fm2) / (12 * hstep)
    d2 = (-fp2 + 16 * fp1 - 30 * f0 + 16 * fm1 - fm2) / (12 * hstep * hstep)
    return d1, d2


PSI_CASES = [  # rho, r, cot(theta)
    (5.0, 0.8, 0.6), (5.0, 0.8, 0.0), (20.0, 1.0, 0.27), (3.0, 1.0, 1.5), (50.0, 0.5, 0.1),
]


@pytest.mark.parametrize("rho,r,cot", PSI_CASES)
def test_psi_matches_curvature_projection_of_bent_filament(rho, r, cot):
    """Psi = (r' x r'').e3 (derivatives in alpha_b) and kappa_f b.e3 = Psi / |r'|^3."""
    b0 = 0.3
    curve = _bent_filament(rho, r, cot, b0)
    hstep = 1e-3 * min(1.0, r / (rho * max(cot, 1e-3)))
    for a in np.linspace(0.0, 2.0, 7):
        d1, d2 = _d12(curve, a, hstep)
        b = b0 + (rho * cot / r) * a
        psi_num = float(np.cross(d1, d2)[2])
        scale = rho * rho * (1.0 + 2.0 * cot * cot)
        assert h.psi_projection(b, cot, rho, r) == pytest.approx(psi_num, abs=1e-7 * scale)
        kb_num = psi_num / np.linalg.norm(d1) ** 3
        assert h.binormal_curvature(b, cot, rho, r) == pytest.approx(kb_num, rel=1e-6)
        # Lambda^-1 of Eq. A2 is |dr/d alpha_b|
        lam_inv = math.sqrt((rho - r * math.cos(b)) ** 2 + (rho * cot) ** 2)
        assert np.linalg.norm(d1) == pytest.approx(lam_inv, rel=1e-9)


def test_printed_psi_a5_fails_the_curvature_projection():
    """Eq. A5 as printed (-rho (r + ...) cos beta) disagrees with the curve's projection."""
    rho, r, cot, b0 = 5.0, 0.8, 0.6, 0.3
    curve = _bent_filament(rho, r, cot, b0)
    worst = 0.0
    for a in np.linspace(0.0, 1.0, 5):
        d1, d2 = _d12(curve, a, 1e-4)
        b = b0 + (rho * cot / r) * a
        psi_num = float(np.cross(d1, d2)[2])
        worst = max(worst, abs(h.psi_projection_printed(b, cot, rho, r) - psi_num) / psi_num)
    assert worst > 1e-2
    # the straight-filament limit: Psi = (rho - r cos b)^2 at cot = 0
    b = 0.7
    assert h.psi_projection(b, 0.0, rho, r) == pytest.approx((rho - r * math.cos(b)) ** 2,
                                                            rel=1e-14)
    assert abs(h.psi_projection_printed(b, 0.0, rho, r) - (rho - r * math.cos(b)) ** 2) > 1.0


@pytest.mark.parametrize("rho,r", [(5.0, 0.8), (2.0, 1.5), (100.0, 1.0)])
def test_straight_filament_limit_of_bending_stiffness(rho, r):
    """At cot(theta) = 0: <kappa_f b.e3>_beta = 1/sqrt(rho^2 - r^2) (closed-form integral
    of 1/(rho - r cos b)), so (EI)^eff = m EI rho / sqrt(rho^2 - r^2)."""
    beta = np.linspace(0.0, 2 * np.pi, 512, endpoint=False)
    mean = float(np.mean(h.binormal_curvature(beta, 0.0, rho, r)))
    exact = 1.0 / math.sqrt(rho * rho - r * r)
    assert mean == pytest.approx(exact, rel=1e-12)
    m, EI = 3, 2.5e-6
    got = h.helical_bending_stiffness(m, EI, math.pi / 2, rho, r, nodes=512)
    assert got == pytest.approx(m * EI * rho * exact, rel=1e-12)


def test_bending_stiffness_quadrature_converged():
    """The trapezoid rule on the periodic integrand is converged at the default nodes."""
    a = h.helical_bending_stiffness(3, 1.0, 75 * DEG, 4e-3, 3e-4)
    b = h.helical_bending_stiffness(3, 1.0, 75 * DEG, 4e-3, 3e-4, nodes=2048)
    assert a == pytest.approx(b, rel=1e-12)


# ------------------------------------------------------------------------------------------
# Eqs. 25-29: closed-form helix angle satisfies the compatibility equations
# ------------------------------------------------------------------------------------------

GEOMS = [  # r0, theta0, w
    (1.7e-4, 75 * DEG, 0.374 * 1.5e-4 / math.sin(math.pi / 3)),
    (3.2e-4, 70 * DEG, 0.374 * 1.7e-4 / math.sin(math.pi / 4)),
    (1.0, 85 * DEG, 0.2),
    (1.0, 40 * DEG, 0.05),
]


@pytest.mark.parametrize("r0,th0,w", GEOMS)
def test_helix_angle_satisfies_compatibility(r0, th0, w):
    eps, gam = np.meshgrid(np.linspace(-0.05, 0.05, 11), np.linspace(-0.1, 0.1, 9))
    th, eps_f, r = h.helix_angle(eps, gam, r0, th0, w)
    assert np.all(np.isfinite(th))
    # Eq. 25
    np.testing.assert_allclose(eps_f, (1 + eps) * math.sin(th0) / np.sin(th) - 1, atol=1e-12)
    # Eq. 12
    np.testing.assert_allclose(r, r0 - w * eps_f, rtol=1e-12)
    # closure of Eq. 26
    lhs = (r0 / r) / np.tan(th)
    rhs = (1 / math.tan(th0) + gam) / (1 + eps)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)
    # Eq. 27 (the linear trigonometric form)
    u = r0 * (1 + eps) / (gam + 1 / math.tan(th0))
    res = (r0 + w) * np.sin(th) - u * np.cos(th) - w * (1 + eps) * math.sin(th0)
    np.testing.assert_allclose(res, 0.0, atol=1e-12 * (r0 + w))


@pytest.mark.parametrize("r0,th0,w", GEOMS)
def test_helix_angle_reduces_to_reference_at_zero_strain(r0, th0, w):
    th, eps_f, r = h.helix_angle(0.0, 0.0, r0, th0, w)
    assert th == pytest.approx(th0, abs=1e-14)
    assert abs(eps_f) < 1e-14
    assert r == pytest.approx(r0, rel=1e-14)


def test_helix_angle_tightening_lowers_the_angle():
    """Positive torsional strain tightens the helix: theta decreases (gamma adds turns)."""
    r0, th0, w = GEOMS[0]
    th_p = h.helix_angle(0.0, 0.05, r0, th0, w)[0]
    th_m = h.helix_angle(0.0, -0.05, r0, th0, w)[0]
    assert th_p < th0 < th_m


# ------------------------------------------------------------------------------------------
# Straight-filament limit (Eq. 47a, 48a -> m EA, n m EA)
# ------------------------------------------------------------------------------------------


def _EA(p):
    return h.filament_section(p.filament_radius, p.E1, p.G12)[0]


def test_filament_section_closed_forms():
    r, E, G = 1.5e-4, 2.0e9, 0.7e9
    EA, EI, GJ = h.filament_section(r, E, G)
    assert EA == pytest.approx(E * math.pi * r**2, rel=1e-15)
    assert EI == pytest.approx(E * math.pi * r**4 / 4, rel=1e-15)
    assert GJ == pytest.approx(G * math.pi * r**4 / 2, rel=1e-15)


@pytest.mark.parametrize("m", [2, 3, 5])
def test_bundle_axial_stiffness_straight_limit(m):
    """theta_f0 = 89.9999 deg: dF/deps = m E A to 1e-8 (deviation ~ cos^2 theta ~ 3e-12)."""
    p = presets.paper_3x3(m_filaments=m, filament_angle=89.9999 * DEG)
    e = 1e-6
    k = (h.bundle_resultants(p, e, 0.0).force - h.bundle_resultants(p, -e, 0.0).force) / (2 * e)
    assert k == pytest.approx(m * _EA(p), rel=1e-8)


@pytest.mark.parametrize("n,m", [(2, 2), (3, 3), (4, 3)])
def test_rope_axial_stiffness_straight_limit(n, m):
    p = presets.paper_3x3(n_bundles=n, m_filaments=m, filament_angle=89.9999 * DEG,
                          bundle_angle=89.9999 * DEG)
    e = 1e-6
    k = (h.rope_resultants(p, e, 0.0).force - h.rope_resultants(p, -e, 0.0).force) / (2 * e)
    assert k == pytest.approx(n * m * _EA(p), rel=1e-8)
    assert h.rope_tangent_stiffness(p)[0, 0] == pytest.approx(n * m * _EA(p), rel=1e-8)


def test_unstrained_rope_and_bundle_are_stress_free():
    for p in (presets.paper_3x3(), presets.paper_3x3(eta_f=-1, n_bundles=4, m_filaments=2)):
        b = h.bundle_resultants(p, 0.0, 0.0)
        r = h.rope_resultants(p, 0.0, 0.0)
        assert abs(b.force) < 1e-12 and abs(b.torque) < 1e-16
        assert abs(r.force) < 1e-12 and abs(r.torque) < 1e-16
        assert r.radius == pytest.approx(rope_reference_radius(p), rel=1e-14)
        assert b.radius == pytest.approx(bundle_reference_radius(p), rel=1e-14)


# ------------------------------------------------------------------------------------------
# Handedness
# ------------------------------------------------------------------------------------------

EPS = [-0.01, 0.0, 0.005, 0.02]
GAM = [-0.05, 0.0, 0.03]


@pytest.mark.parametrize("eta", [(1, 1), (1, -1)])
def test_flipping_both_handednesses_flips_rope_torque_keeps_force(eta):
    p = presets.paper_3x3(eta_f=eta[0], eta_b=eta[1])
    q = p.replace(eta_f=-p.eta_f, eta_b=-p.eta_b)
    e, g = np.meshgrid(EPS, GAM)
    a, b = h.rope_response(p, e, g), h.rope_response(q, e, g)
    assert np.max(np.abs(a.torque)) > 0
    np.testing.assert_allclose(b.force, a.force, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(b.torque, -a.torque, rtol=1e-13, atol=1e-16)


def test_flipping_filament_handedness_flips_bundle_torque_keeps_force():
    p = presets.paper_3x3()
    q = p.replace(eta_f=-1)
    e, g = np.meshgrid(EPS, GAM)
    a, b = h.bundle_resultants(p, e, g), h.bundle_resultants(q, e, g)
    assert np.max(np.abs(a.torque)) > 0
    np.testing.assert_allclose(b.force, a.force, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(b.torque, -a.torque, rtol=1e-13, atol=1e-16)


# ------------------------------------------------------------------------------------------
# Tangent stiffness and the qualitative claims of Figs. 13-14
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kw", [{}, dict(eta_b=-1), dict(eta_f=-1, n_bundles=4),
                                dict(filament_angle=70 * DEG, bundle_angle=80 * DEG,
                                     m_filaments=2)])
def test_complex_step_tangent_equals_central_differences(kw):
    p = presets.paper_3x3(**kw)
    K = h.rope_tangent_stiffness(p)
    d = 1e-6
    dgam_dphi = p.eta_b * rope_reference_radius(p)

    def rr(e, g):
        r = h.rope_resultants(p, e, g)
        return np.array([r.force, r.torque])

    de = (rr(d, 0.0) - rr(-d, 0.0)) / (2 * d)
    dg = (rr(0.0, d) - rr(0.0, -d)) / (2 * d) * dgam_dphi
    np.testing.assert_allclose(K[:, 0], de, rtol=1e-7)
    np.testing.assert_allclose(K[:, 1], dg, rtol=1e-7)


def _k_axial(**kw):
    return h.rope_tangent_stiffness(presets.paper_3x3(**kw))[0, 0]


def _curves(**kw):
    p = presets.paper_3x3(**kw)
    r = h.rope_response(p, np.linspace(0.0, 0.02, 5), 0.0)
    return r.force, r.torque


def test_fig13b_14b_stiffness_rises_with_structure_size():
    """2x2 < 3x3 < 4x4 (n bundles x m filaments) in force and torque at every strain, and
    monotone in n and in m separately."""
    prev = None
    for k in (2, 3, 4):
        F, M = _curves(n_bundles=k, m_filaments=k)
        if prev is not None:
            assert np.all(F[1:] > prev[0][1:]) and np.all(M[1:] > prev[1][1:])
        prev = (F, M)
    for fixed in (2, 3, 4):
        kn = [_k_axial(n_bundles=n, m_filaments=fixed) for n in (2, 3, 4, 5)]
        km = [_k_axial(n_bundles=fixed, m_filaments=m) for m in (2, 3, 4, 5)]
        assert np.all(np.diff(kn) > 0) and np.all(np.diff(km) > 0)


def test_fig13c_14c_larger_filament_radius_is_stiffer():
    F1, M1 = _curves(filament_radius=0.085e-3)
    F2, M2 = _curves(filament_radius=0.15e-3)
    assert np.all(F2[1:] > 1.5 * F1[1:]) and np.all(M2[1:] > 1.5 * M1[1:])
    # and with Young's modulus E1 (Fig. 13c/14c's second parameter)
    F3, _ = _curves(E1=1.2 * 2.351e9)
    assert np.all(F3[1:] > F2[1:])


def test_fig14a_torque_slope_rises_as_helix_angle_falls():
    """Fig. 14a: the torque-strain slope increases as theta_f0 = theta_b0 goes 80 -> 70 deg."""
    dM = [h.rope_tangent_stiffness(presets.paper_3x3(filament_angle=a * DEG,
                                                     bundle_angle=a * DEG))[1, 0]
          for a in (80, 75, 70)]
    assert np.all(np.diff(dM) > 0)


def test_fig13d_14d_chirality_force_nearly_equal_torque_differs():
    """eta = +1 (eta_f = eta_b) vs eta = -1 (filament-in-bundle opposite to bundle-in-rope):
    forces agree within 10 % over 0 < eps <= 0.02, torque magnitudes differ by > 30 %."""
    F1, M1 = _curves(eta_f=1, eta_b=1)
    F2, M2 = _curves(eta_f=1, eta_b=-1)
    np.testing.assert_allclose(F2[1:], F1[1:], rtol=0.10)
    assert np.all(np.abs(np.abs(M2[1:]) - np.abs(M1[1:])) > 0.3 * np.abs(M1[1:]))
