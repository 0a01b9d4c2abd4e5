"""Transversely isotropic nylon and its rotation by the bias angle (Appendix C, Eqs. A12-A14).

Voigt order used here, in any frame with axes (1, 2, 3): (11, 22, 33, 23, 13, 12), with
engineering shear strains. The local material frame is {1' fibril, 2' transverse in the
cylindrical surface, 3' radial}; the global rope frame is {1 radial r_k, 2 hoop alpha_r,
3 axial s}. The paper's index 6 in Eq. A14 is the shear in the hoop-axial plane, which is
index 4 (23) in this order.
"""

from __future__ import annotations

import numpy as np


def compliance_local(E1: float, E2: float, G12: float, G23: float, nu12: float,
                     nu23: float) -> np.ndarray:
    """6x6 compliance S of the transversely isotropic filament in its own frame [1/Pa]."""
    S = np.zeros((6, 6))
    S[0, 0] = 1.0 / E1
    S[1, 1] = S[2, 2] = 1.0 / E2
    S[0, 1] = S[1, 0] = S[0, 2] = S[2, 0] = -nu12 / E1
    S[1, 2] = S[2, 1] = -nu23 / E2
    S[3, 3] = 1.0 / G23
    S[4, 4] = S[5, 5] = 1.0 / G12
    return S


def stiffness_local(E1: float, E2: float, G12: float, G23: float, nu12: float,
                    nu23: float) -> np.ndarray:
    """6x6 stiffness Q in the material frame from the closed form of Eq. (A13) [Pa].

    Eq. (A13) lists Q11, Q22, Q12, Q23, Q44, Q55, Q66; transverse isotropy supplies
    Q33 = Q22 and Q13 = Q12, which the paper uses in Eq. (A14) without listing.
    """
    nu21 = nu12 * E2 / E1
    om = 1.0 - 2.0 * nu12 * nu21 - nu23**2 - 2.0 * nu12 * nu21 * nu23
    Q = np.zeros((6, 6))
    Q[0, 0] = E1 * (1.0 - nu23**2) / om
    Q[1, 1] = Q[2, 2] = E2 * (1.0 - nu12 * nu21) / om
    Q[0, 1] = Q[1, 0] = Q[0, 2] = Q[2, 0] = E2 * (nu12 + nu23 * nu12) / om
    Q[1, 2] = Q[2, 1] = E2 * (nu23 + nu12 * nu21) / om
    Q[3, 3] = G23
    Q[4, 4] = Q[5, 5] = G12
    return Q


def _voigt_to_tensor(C: np.ndarray) -> np.ndarray:
    idx = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    T = np.zeros((3, 3, 3, 3))
    for a, (i, j) in enumerate(idx):
        for b, (k, m) in enumerate(idx):
            for (p, q) in {(i, j), (j, i)}:
                for (r, s) in {(k, m), (m, k)}:
                    T[p, q, r, s] = C[a, b]
    return T


def _tensor_to_voigt(T: np.ndarray) -> np.ndarray:
    idx = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    C = np.zeros((6, 6))
    for a, (i, j) in enumerate(idx):
        for b, (k, m) in enumerate(idx):
            C[a, b] = T[i, j, k, m]
    return C


def rotation_local_to_global(phi: float) -> np.ndarray:
    """Direction cosines a[i, j] = e_i(global) . e_j'(local) for bias angle ``phi`` [rad].

    The fibril 1' lies in the hoop-axial plane at ``phi`` from the axial direction s (global 3)
    towards the hoop direction (global 2); 2' is the transverse in-surface direction; 3' is the
    radial direction (global 1).
    """
    c, s = np.cos(phi), np.sin(phi)
    e1p = np.array([0.0, s, c])      # fibril
    e2p = np.array([0.0, c, -s])     # transverse, in the cylindrical surface
    e3p = np.array([1.0, 0.0, 0.0])  # radial
    return np.column_stack([e1p, e2p, e3p])


def stiffness_rotated(Q: np.ndarray, phi: float) -> np.ndarray:
    """Global 6x6 stiffness by direct rotation of the fourth-order tensor."""
    a = rotation_local_to_global(phi)
    T = _voigt_to_tensor(Q)
    Tg = np.einsum("ip,jq,kr,ls,pqrs->ijkl", a, a, a, a, T)
    return _tensor_to_voigt(Tg)


def stiffness_rotated_eq_a14(Q: np.ndarray, phi: float) -> dict[str, float]:
    """The components of Eq. (A14) as printed, keyed by the paper's labels.

    ``Q`` is in the material frame order (1', 2', 3'); ``Q13`` and ``Q33`` come from
    transverse isotropy. Label 6 is the hoop-axial shear (index 4 in this module's order).
    """
    c, s = np.cos(phi), np.sin(phi)
    Q11, Q22, Q33 = Q[0, 0], Q[1, 1], Q[2, 2]
    Q12, Q13, Q23, Q66 = Q[0, 1], Q[0, 2], Q[1, 2], Q[5, 5]
    return {
        "C11": Q33,
        "C22": Q11 * s**4 + 2 * (Q12 + 2 * Q66) * s**2 * c**2 + Q22 * c**4,
        "C33": Q11 * c**4 + 2 * (Q12 + 2 * Q66) * s**2 * c**2 + Q22 * s**4,
        "C12": Q13 * s**2 + Q23 * c**2,
        "C13": Q13 * c**2 + Q23 * s**2,
        "C23": (Q11 + Q22 - 4 * Q66) * s**2 * c**2 + Q12 * (s**4 + c**4),
        "C16": (Q13 - Q23) * s * c,
        "C26": (Q11 - Q12 - 2 * Q66) * s**3 * c - (Q22 - Q12 - 2 * Q66) * s * c**3,
        "C36": (Q11 - Q12 - 2 * Q66) * s * c**3 - (Q22 - Q12 - 2 * Q66) * s**3 * c,
        "C66": (Q11 + Q22 - 2 * Q12 - 2 * Q66) * s**2 * c**2 + Q66 * (s**4 + c**4),
    }


def rod_stiffness_axial_shear(Q: np.ndarray, phi: float) -> np.ndarray:
    """2x2 rod stiffness relating (eps_ss, gamma_alpha_s) to (sigma_ss, tau_alpha_s) [Pa].

    The other four stresses are taken as zero (slender-rod assumption): the 2x2 block of the
    rotated compliance is inverted.
    """
    S = np.linalg.inv(stiffness_rotated(Q, phi))
    block = S[np.ix_([2, 3], [2, 3])]
    return np.linalg.inv(block)
