"""Geometry of a helix and of a two-level helix (paper Sec. 3.1-3.3.1, Eqs. 1-8, 15-18)."""

from __future__ import annotations

import numpy as np


def helix_point(R: float, pitch: float, alpha: np.ndarray) -> np.ndarray:
    """Position on a helix of radius ``R`` [m] and ``pitch`` [m] at phase ``alpha`` (Eq. 2).

    Returns an array of shape ``alpha.shape + (3,)`` [m].
    """
    alpha = np.asarray(alpha, dtype=float)
    return np.stack([R * np.cos(alpha), R * np.sin(alpha), pitch * alpha / (2 * np.pi)], axis=-1)


def helix_metric(R: float, pitch: float) -> float:
    """zeta = |dR/d alpha| = sqrt(4 pi^2 R^2 + p^2) / (2 pi) [m] (after Eq. 3)."""
    return float(np.sqrt(4 * np.pi**2 * R**2 + pitch**2) / (2 * np.pi))


def helix_curvature_torsion(R: float, pitch: float) -> tuple[float, float]:
    """Curvature and torsion of a helix, Eq. (4): kappa = R/zeta^2, tau = p/(2 pi zeta^2) [1/m]."""
    z2 = helix_metric(R, pitch) ** 2
    return R / z2, pitch / (2 * np.pi * z2)


def helix_frame(R: float, pitch: float, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frenet frame (T, N, B) of a helix at phase ``alpha`` (Eqs. 3a-3c)."""
    z = helix_metric(R, pitch)
    h = pitch / (2 * np.pi)
    T = np.array([-R * np.sin(alpha), R * np.cos(alpha), h]) / z
    N = np.array([-np.cos(alpha), -np.sin(alpha), 0.0])
    B = np.array([h * np.sin(alpha), -h * np.cos(alpha), R]) / z
    return T, N, B


def secondary_helix_point(R: float, pitch: float, r: float, beta0: float, dbeta_dalpha: float,
                          alpha: np.ndarray) -> np.ndarray:
    """Centreline of a secondary helix wound on a primary helix, Eq. (6).

    ``r`` [m] is the secondary radius; the phase is beta = beta0 + dbeta_dalpha * alpha.
    """
    alpha = np.atleast_1d(np.asarray(alpha, dtype=float))
    out = np.empty(alpha.shape + (3,))
    for i, a in enumerate(alpha.ravel()):
        T, N, B = helix_frame(R, pitch, a)
        beta = beta0 + dbeta_dalpha * a
        out.reshape(-1, 3)[i] = (helix_point(R, pitch, a) + r * np.cos(beta) * N
                                 + r * np.sin(beta) * B)
    return out


def hierarchical_jacobian(R: float, pitch: float, r: float, beta: float,
                          dbeta_ds: float) -> float:
    """d s_tilde / d s of the secondary helix, Eq. (8).

    ``dbeta_ds`` is the phase rate per unit primary arc length [rad/m]. Differentiating Eq. (6)
    with the Frenet-Serret formulas gives ``[(1 - kappa r cos b)^2 + r^2 (tau + db/ds)^2]^(1/2)``.
    Eq. (8) prints the second term as ``(tau r + (db/ds) zeta)``: the factor on the phase rate
    must be the secondary radius ``r``, not the metric ``zeta`` (docs/model.md, typo T1); the
    tests check this form against the parametric curve.
    """
    kappa, tau = helix_curvature_torsion(R, pitch)
    return float(np.sqrt((1 - kappa * r * np.cos(beta)) ** 2 + (r * (tau + dbeta_ds)) ** 2))


def contact_vector_dot_normal(R: float, m: int, alpha: float, i: int = 0) -> float:
    """v_{i-1,i+1} . N(s, i) of Eqs. (15)-(18) with the symmetric offset d alpha = 2 pi / m.

    The chord joining the contact points of the two neighbours of filament ``i`` is
    orthogonal to its principal normal (Eq. 18), so the contact force is purely normal.
    """
    da = 2 * np.pi / m
    a_i = alpha + 2 * np.pi * i / m
    vx = R * (np.cos(alpha + da + 2 * np.pi * (i - 1) / m)
              - np.cos(alpha - da + 2 * np.pi * (i + 1) / m))   # Eq. 16
    vy = R * (np.sin(alpha + da + 2 * np.pi * (i - 1) / m)
              - np.sin(alpha - da + 2 * np.pi * (i + 1) / m))   # Eq. 17
    N = np.array([-np.cos(a_i), -np.sin(a_i)])
    return float(vx * N[0] + vy * N[1])
