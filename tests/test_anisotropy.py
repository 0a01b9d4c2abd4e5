"""Appendix C: transversely isotropic nylon rotated by the bias angle (Eqs. A12-A14).

Voigt order (11, 22, 33, 23, 13, 12), global axes {1 radial, 2 hoop, 3 axial}; the paper's
label 6 (hoop-axial shear) is index 3 (0-based) here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import anisotropy as an

MATERIALS = [
    dict(E1=2.351e9, E2=1.893e9, G12=0.653e9, G23=0.760e9, nu12=0.374, nu23=0.45),  # Table 1
    dict(E1=10e9, E2=1e9, G12=0.5e9, G23=0.35e9, nu12=0.3, nu23=0.4),
    dict(E1=1e9, E2=3e9, G12=1.2e9, G23=1.0e9, nu12=0.1, nu23=0.2),
]
PHIS = [0.0, 0.2, 30 * math.pi / 180, math.pi / 4, 1.1, math.pi / 2]

# paper label -> (row, col) in the module's Voigt order
LABELS = {"C11": (0, 0), "C22": (1, 1), "C33": (2, 2), "C12": (0, 1), "C13": (0, 2),
          "C23": (1, 2), "C16": (0, 3), "C26": (1, 3), "C36": (2, 3), "C66": (3, 3)}
COUPLING = ("C16", "C26", "C36")
_IDX = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]


def _Q(mat):
    return an.stiffness_local(**mat)


def _frame(phi: float, sense: int = 1) -> np.ndarray:
    """Columns: fibril 1', transverse 2', radial 3' in global {radial, hoop, axial}; the fibril
    is at phi from the axis, turned towards +hoop (sense=+1) or -hoop (sense=-1)."""
    c, s = math.cos(phi), sense * math.sin(phi)
    return np.column_stack([[0.0, s, c], [0.0, c, -s], [1.0, 0.0, 0.0]])


def _strain_voigt(e):
    return np.array([e[0, 0], e[1, 1], e[2, 2], 2 * e[1, 2], 2 * e[0, 2], 2 * e[0, 1]])


def _stress_tensor(v):
    s = np.zeros((3, 3))
    for k, (i, j) in enumerate(_IDX):
        s[i, j] = s[j, i] = v[k]
    return s


def _rotate_by_stress_map(Q, a):
    """Global stiffness column by column: sigma_g = a (Q eps') a^T with eps' = a^T eps_g a."""
    C = np.zeros((6, 6))
    for k, (i, j) in enumerate(_IDX):
        e = np.zeros((3, 3))
        if i == j:
            e[i, i] = 1.0
        else:
            e[i, j] = e[j, i] = 0.5          # unit engineering shear strain
        sig_local = _stress_tensor(Q @ _strain_voigt(a.T @ e @ a))
        sg = a @ sig_local @ a.T
        C[:, k] = [sg[p, q] for p, q in _IDX]
    return C


def _mandel(C):
    w = np.array([1, 1, 1, math.sqrt(2), math.sqrt(2), math.sqrt(2)])
    return C * np.outer(w, w)


@pytest.mark.parametrize("mat", MATERIALS)
def test_stiffness_local_is_inverse_of_compliance(mat):
    Q = an.stiffness_local(**mat)
    S = an.compliance_local(**mat)
    np.testing.assert_allclose(Q @ S, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(Q, np.linalg.inv(S), rtol=1e-12, atol=1e-12 * np.abs(Q).max())
    np.testing.assert_allclose(Q, Q.T, rtol=0, atol=0)


@pytest.mark.parametrize("mat", MATERIALS)
def test_compliance_reproduces_engineering_constants(mat):
    """Uniaxial stress along 1' gives strain 1/E1 and lateral -nu12/E1 (definition)."""
    S = an.compliance_local(**mat)
    e = S @ np.array([1.0, 0, 0, 0, 0, 0])
    assert e[0] == pytest.approx(1 / mat["E1"])
    assert -e[1] / e[0] == pytest.approx(mat["nu12"])
    e = S @ np.array([0, 1.0, 0, 0, 0, 0])
    assert -e[2] / e[1] == pytest.approx(mat["nu23"])


@pytest.mark.parametrize("mat", MATERIALS)
@pytest.mark.parametrize("phi", PHIS)
def test_rotated_stiffness_equals_independent_rotation(mat, phi):
    Q = _Q(mat)
    C = an.stiffness_rotated(Q, phi)
    np.testing.assert_allclose(C, _rotate_by_stress_map(Q, _frame(phi)), rtol=1e-12,
                               atol=1e-12 * np.abs(Q).max())


@pytest.mark.parametrize("mat", MATERIALS)
@pytest.mark.parametrize("phi", PHIS)
def test_eq_a14_equals_direct_rotation_component_by_component(mat, phi):
    Q = _Q(mat)
    C = an.stiffness_rotated(Q, phi)
    d = an.stiffness_rotated_eq_a14(Q, phi)
    tol = 1e-12 * np.abs(Q).max()
    for lab, (i, j) in LABELS.items():
        assert d[lab] == pytest.approx(C[i, j], abs=tol), lab
        assert C[j, i] == pytest.approx(C[i, j], abs=tol)
    # the entries A14 does not list vanish (monoclinic symmetry about the radial axis)
    listed = {(i, j) for i, j in LABELS.values()} | {(j, i) for i, j in LABELS.values()}
    listed |= {(4, 4), (5, 5), (4, 5), (5, 4)}
    for i in range(6):
        for j in range(6):
            if (i, j) not in listed:
                assert abs(C[i, j]) <= tol, (i, j)


@pytest.mark.parametrize("mat", MATERIALS)
def test_eq_a14_coupling_signs_correspond_to_fibril_turned_towards_plus_hoop(mat):
    """A14's C16, C26, C36 are the fibril at +phi from the axis towards +hoop (alpha_r); the
    opposite sense flips exactly those three terms (and nothing else)."""
    Q = _Q(mat)
    phi = 0.6
    d = an.stiffness_rotated_eq_a14(Q, phi)
    plus = _rotate_by_stress_map(Q, _frame(phi, +1))
    minus = _rotate_by_stress_map(Q, _frame(phi, -1))
    tol = 1e-12 * np.abs(Q).max()
    for lab, (i, j) in LABELS.items():
        assert d[lab] == pytest.approx(plus[i, j], abs=tol), lab
        if lab in COUPLING:
            assert abs(d[lab]) > 1e-4 * np.abs(Q).max()
            assert d[lab] == pytest.approx(-minus[i, j], abs=tol), lab
        else:
            assert d[lab] == pytest.approx(minus[i, j], abs=tol), lab


@pytest.mark.parametrize("mat", MATERIALS)
def test_zero_bias_is_q_permuted_into_global_axes(mat):
    """phi = 0: global (radial, hoop, axial) = local (3', 2', 1')."""
    Q = _Q(mat)
    perm = [2, 1, 0, 5, 4, 3]
    expect = Q[np.ix_(perm, perm)]
    np.testing.assert_allclose(an.stiffness_rotated(Q, 0.0), expect, rtol=1e-14,
                               atol=1e-14 * np.abs(Q).max())
    d = an.stiffness_rotated_eq_a14(Q, 0.0)
    for lab, (i, j) in LABELS.items():
        assert d[lab] == pytest.approx(expect[i, j], rel=1e-14, abs=1e-6), lab


@pytest.mark.parametrize("mat", MATERIALS)
@pytest.mark.parametrize("phi", PHIS[1:])
def test_rotation_invariants_preserved(mat, phi):
    Q = _Q(mat)
    C = an.stiffness_rotated(Q, phi)
    np.testing.assert_allclose(np.linalg.eigvalsh(_mandel(C)), np.linalg.eigvalsh(_mandel(Q)),
                               rtol=1e-12)
    # C_iijj and C_ijij
    assert C[:3, :3].sum() == pytest.approx(Q[:3, :3].sum(), rel=1e-13)
    inv2 = np.trace(C[:3, :3]) + 2 * np.trace(C[3:, 3:])
    assert inv2 == pytest.approx(np.trace(Q[:3, :3]) + 2 * np.trace(Q[3:, 3:]), rel=1e-13)


@pytest.mark.parametrize("mat", MATERIALS)
def test_rod_stiffness_limits(mat):
    """Rod (other stresses free): at phi = 0 the axial modulus is E1 and the shear G12; at
    phi = 90 deg the axial modulus is E2 (fibril in the hoop direction)."""
    Q = _Q(mat)
    K0 = an.rod_stiffness_axial_shear(Q, 0.0)
    np.testing.assert_allclose(K0, [[mat["E1"], 0], [0, mat["G12"]]], rtol=1e-12,
                               atol=1e-3)
    K90 = an.rod_stiffness_axial_shear(Q, math.pi / 2)
    assert K90[0, 0] == pytest.approx(mat["E2"], rel=1e-12)
    assert K90[1, 1] == pytest.approx(mat["G12"], rel=1e-12)
    # off-axis modulus of the classical transformation, 1/E(phi)
    phi = 0.5
    c, s = math.cos(phi), math.sin(phi)
    inv_E = (c**4 / mat["E1"] + s**4 / mat["E2"]
             + (1 / mat["G12"] - 2 * mat["nu12"] / mat["E1"]) * s * s * c * c)
    K = an.rod_stiffness_axial_shear(Q, phi)
    assert 1.0 / np.linalg.inv(K)[0, 0] == pytest.approx(1.0 / inv_E, rel=1e-12)
