"""Filament -> bundle -> rope: closed-form resultants of straight helical assemblies.

Sec. 3.3-3.5 of the paper: the frictionless Costello-type model of m filaments wound into a
bundle (Eqs. 10-31, 47) and of n bundles wound into a rope (Eqs. 40-48), plus the bundle
bending stiffness (Eqs. 37-39, Appendix A). No iteration anywhere: the helix angle follows
from the closed form of Eqs. (27)-(29). All functions accept NumPy arrays (and complex
numbers, which the complex-step tangent stiffness uses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .geometry import bundle_reference_radius, rope_reference_radius

if TYPE_CHECKING:
    from .parameters import Params

# ---------------------------------------------------------------------------------------------
# Filament (Eq. 14)
# ---------------------------------------------------------------------------------------------


def filament_section(radius: float, E: float, G: float) -> tuple[float, float, float]:
    """Axial, bending and torsional stiffness (EA [N], EI [N m^2], GJ [N m^2]) of a solid
    circular filament (Eq. 14)."""
    A = math.pi * radius**2
    return E * A, E * A * radius**2 / 4.0, G * A * radius**2 / 2.0


# ---------------------------------------------------------------------------------------------
# Helix angle under axial and torsional strain (Eqs. 25-29; same form one level up, 40-43)
# ---------------------------------------------------------------------------------------------


def helix_angle(eps, gamma, r0: float, theta0: float, w: float):
    """Deformed helix angle of a wound element, Eqs. (27)-(29) (and (40)-(41) one level up).

    Parameters
    ----------
    eps : array_like
        Axial strain of the straight assembly [1].
    gamma : array_like
        Torsional strain of the assembly, ``eta r0 phi`` (Eq. 30) [1]; positive tightens.
    r0 : float
        Reference helix radius [m].
    theta0 : float
        Reference helix angle from the cross-sectional plane [rad].
    w : float
        Poisson radius factor ``r_el nu csc(pi/k)`` [m] (Eq. 26 / Eq. 42).

    Returns
    -------
    theta, eps_el, r : arrays
        Helix angle [rad], axial strain of the wound element (Eq. 25) [1] and helix radius
        (Eq. 12 / Eq. 43) [m].

    Notes
    -----
    Eq. (27) follows from the compatibility ``(r0/r) cot(theta) = (cot(theta0) + gamma)/(1+eps)``
    with ``r = r0 - w eps_el``; Eq. (26) as printed has ``r/r0`` and does not (closure 1).
    """
    u = r0 * (1.0 + eps) / (gamma + 1.0 / np.tan(theta0))          # Eq. 29 / 41
    A = r0 + w
    C = w * (1.0 + eps) * np.sin(theta0)
    theta = np.arcsin(C / np.sqrt(A * A + u * u)) + np.arctan(u / A)  # Eq. 28 / 40
    eps_el = (1.0 + eps) * np.sin(theta0) / np.sin(theta) - 1.0      # Eq. 25
    r = r0 - w * eps_el                                               # Eq. 12 / 43
    return theta, eps_el, r


# ---------------------------------------------------------------------------------------------
# Straight bundle of m filaments (Sec. 3.3, Eq. 47)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BundleResponse:
    """Resultants of a straight bundle and the state of its filaments (SI units)."""

    force: np.ndarray           # F_T^b, axial force of the bundle [N] (Eq. 47a)
    torque: np.ndarray          # M_T^b, axial torque of the bundle [N m] (Eq. 47b)
    helix_angle: np.ndarray     # theta_f [rad]
    radius: np.ndarray          # r_b [m] (Eq. 12)
    filament_radius: np.ndarray  # r_f [m] (Eq. 13)
    filament_strain: np.ndarray  # eps_f [1] (Eq. 25)
    filament_tension: np.ndarray  # F_T [N] (Eq. 14a)
    filament_shear: np.ndarray    # F_B [N] (Eq. 20)
    filament_bending: np.ndarray  # M_B [N m] (Eq. 14b)
    filament_twisting: np.ndarray  # M_T [N m] (Eq. 14c)
    contact_pressure: np.ndarray  # f_N, normal line load from the neighbours [N/m] (Eq. 19b)


def bundle_resultants(p: Params, axial_strain, torsional_strain) -> BundleResponse:
    """Straight bundle of ``m`` filaments under axial strain and torsional strain.

    Parameters
    ----------
    p : Params
        Parameter set (hierarchical structure).
    axial_strain : array_like
        Bundle axial strain eps_b [1].
    torsional_strain : array_like
        Bundle torsional strain gamma_b = eta_f r_b0 phi_b [1] (Eq. 30); positive tightens.
    """
    m, eta = p.m_filaments, p.eta_f
    rf0, th0 = p.filament_radius, p.filament_angle
    rb0 = bundle_reference_radius(p)
    w = rf0 * p.nu12 / math.sin(math.pi / m)                          # Eq. 26
    EA, EI, GJ = filament_section(rf0, p.E1, p.G12)
    th, eps_f, rb = helix_angle(axial_strain, torsional_strain, rb0, th0, w)
    s, c = np.sin(th), np.cos(th)
    kap = c * c / rb                                                  # Eq. 10
    tau = eta * s * c / rb
    kap0 = math.cos(th0) ** 2 / rb0                                   # Eq. 11
    tau0 = eta * math.sin(th0) * math.cos(th0) / rb0
    FT = EA * eps_f                                                   # Eq. 14a
    MB = EI * (kap - kap0)                                            # Eq. 14b
    MT = GJ * (tau - tau0)                                            # Eq. 14c
    FB = MT * kap - MB * tau                                          # Eq. 20
    fN = FT * kap - FB * tau                                          # Eq. 19b
    F = m * (FT * s + eta * FB * c)                                   # Eq. 47a
    M = m * (MT * s + eta * MB * c + eta * FT * rb * c - FB * rb * s)  # Eq. 47b
    return BundleResponse(F, M, th, rb, rf0 * (1.0 - p.nu12 * eps_f), eps_f, FT, FB, MB, MT, fN)


# ---------------------------------------------------------------------------------------------
# Bundle bending stiffness (Sec. 3.3.3, Eqs. 37-39, Appendix A)
# ---------------------------------------------------------------------------------------------


def psi_projection(beta, cot_theta: float, rho: float, r: float):
    """Psi = (r' x r'') . e3 of a filament wound on a bent bundle (Eq. A5, corrected).

    ``cot_theta`` is the cotangent of the helix angle from the cross-sectional plane (the
    ``tan(theta_f)`` of Appendix A, which measures the lay angle from the axis: closure 5).
    Differentiating Eq. (32) twice gives the cos(beta) coefficient ``-rho (2 r + rho^2 c^2 / r)``;
    Eq. (A5) prints ``-rho (r + rho^2 c^2 / r)`` (typo T2), which fails the straight-filament
    limit ``Psi = (rho - r cos beta)^2`` at c = 0.
    """
    c2 = cot_theta * cot_theta
    cb = np.cos(beta)
    return (r * r - rho * rho * c2) * cb * cb - rho * (2.0 * r + rho * rho * c2 / r) * cb \
        + rho * rho * (1.0 + 2.0 * c2)


def psi_projection_printed(beta, cot_theta: float, rho: float, r: float):
    """Psi exactly as printed in Eqs. (39)/(A5) (with tan -> cot, closure 5); for comparison."""
    c2 = cot_theta * cot_theta
    cb = np.cos(beta)
    return (r * r - rho * rho * c2) * cb * cb - rho * (r + rho * rho * c2 / r) * cb \
        + rho * rho * (1.0 + 2.0 * c2)


def binormal_curvature(beta, cot_theta: float, rho: float, r: float):
    """kappa_f b . e3 = Psi Lambda^3 (Eq. A4; Eq. A5's Lambda^3 read as Lambda^-3) [1/m]."""
    q = (rho - r * np.cos(beta)) ** 2 + (rho * cot_theta) ** 2        # Lambda^-2, Eq. A2
    return psi_projection(beta, cot_theta, rho, r) / q**1.5


def helical_bending_stiffness(count: int, EI_element: float, theta: float, rho: float, r: float,
                              nodes: int = 256) -> float:
    """(EI)^eff of ``count`` helical elements bent to curvature radius ``rho``, Eq. (38) [N m^2].

    The integrand is periodic in beta, so the trapezoid rule converges spectrally.
    """
    beta = np.linspace(0.0, 2 * np.pi, nodes, endpoint=False)
    mean = float(np.mean(binormal_curvature(beta, 1.0 / math.tan(theta), rho, r)))
    return count * EI_element * rho * mean                             # Eq. 37-38


def bundle_bending_stiffness(p: Params) -> float:
    """(EI)_b^eff of a bundle at its reference curvature in the rope (Eqs. 38, 47d) [N m^2]."""
    _, EI, _ = filament_section(p.filament_radius, p.E1, p.G12)
    rho_b = rope_reference_radius(p) / math.cos(p.bundle_angle) ** 2    # Eq. 47d
    return helical_bending_stiffness(p.m_filaments, EI, p.filament_angle, rho_b,
                                     bundle_reference_radius(p))


# ---------------------------------------------------------------------------------------------
# Straight rope of n bundles (Sec. 3.4-3.5, Eqs. 40-48)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RopeResponse:
    """Resultants of a straight rope and the state of its bundles (SI units)."""

    force: np.ndarray           # F_T^r [N] (Eq. 48a)
    torque: np.ndarray          # M_T^r [N m] (Eq. 48b)
    bundle_angle: np.ndarray    # theta_b [rad] (Eq. 40)
    radius: np.ndarray          # r_r [m] (Eq. 43)
    bundle_strain: np.ndarray   # eps_b [1]
    bundle_torsional_strain: np.ndarray  # gamma_b [1] (Eqs. 30, 46)
    bundle_shear: np.ndarray    # F_B^b [N] (Eq. 47e)
    bundle_bending: np.ndarray  # M_B^b [N m] (Eq. 47c, closure 4)
    bundle: BundleResponse      # filament-level state inside each bundle


def rope_resultants(p: Params, axial_strain, torsional_strain,
                    EI_bundle: float | None = None) -> RopeResponse:
    """Straight rope of ``n`` bundles under axial and torsional strain (Eqs. 40-48).

    Parameters
    ----------
    p : Params
        Hierarchical parameter set.
    axial_strain : array_like
        Rope axial strain eps_r [1].
    torsional_strain : array_like
        Rope torsional strain gamma_r = eta_b r_r0 phi_r [1]; positive tightens the ply.
    EI_bundle : float, optional
        Bundle bending stiffness; computed from Eq. (38) when omitted [N m^2].
    """
    if p.structure != "hierarchical":
        raise ValueError(f"parameter 'structure' = {p.structure!r}: rope resultants need "
                         "'hierarchical'")
    n, eta = p.n_bundles, p.eta_b
    rb0, rr0, th0 = bundle_reference_radius(p), rope_reference_radius(p), p.bundle_angle
    psi = rb0 * p.nu12 / math.sin(math.pi / n)                        # Eq. 42
    if EI_bundle is None:
        EI_bundle = bundle_bending_stiffness(p)
    th, eps_b, rr = helix_angle(axial_strain, torsional_strain, rr0, th0, psi)
    s, c = np.sin(th), np.cos(th)
    kap = c * c / rr                                                  # Eq. 44
    tau = eta * s * c / rr
    kap0 = math.cos(th0) ** 2 / rr0                                   # Eq. 45, closure 3
    tau0 = eta * math.sin(th0) * math.cos(th0) / rr0
    phi_b = tau - tau0                                                # Eq. 46, closure 3
    gamma_b = p.eta_f * rb0 * phi_b                                   # Eq. 30
    b = bundle_resultants(p, eps_b, gamma_b)
    MBb = EI_bundle * (kap - kap0)                                    # Eq. 47c, closure 4
    FBb = b.torque * kap - MBb * tau                                  # Eq. 47e
    F = n * (b.force * s + eta * FBb * c)                             # Eq. 48a
    M = n * (b.torque * s + eta * MBb * c + eta * b.force * rr * c - FBb * rr * s)  # Eq. 48b
    return RopeResponse(F, M, th, rr, eps_b, gamma_b, FBb, MBb, b)


def rope_response(p: Params, axial_strain, torsional_strain) -> RopeResponse:
    """Public entry point: straight-rope resultants ``force`` [N] and ``torque`` [N m].

    ``torsional_strain`` is gamma_r = eta_b r_r0 phi_r (dimensionless, positive tightens the
    ply). Raises ``ValueError`` for strains outside the closed form's domain.
    """
    eps = np.asarray(axial_strain, dtype=float)
    gam = np.asarray(torsional_strain, dtype=float)
    for name, v in (("axial_strain", eps), ("torsional_strain", gam)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} = {v!r} must be finite")
    if np.any(eps <= -1.0) or np.any(eps > 0.5):
        raise ValueError(f"axial_strain = {eps!r} is out of range; allowed: (-1, 0.5]")
    cot0 = 1.0 / math.tan(p.bundle_angle)
    if np.any(gam <= -cot0) or np.any(np.abs(gam) > 1.0):
        raise ValueError(f"torsional_strain = {gam!r} is out of range; allowed: "
                         f"(max(-cot(theta_b0), -1), 1] = ({max(-cot0, -1.0):.4g}, 1]")
    r = rope_resultants(p, eps, gam)
    if not (np.all(np.isfinite(r.force)) and np.all(np.isfinite(r.torque))):
        raise ValueError(f"axial_strain = {eps!r}, torsional_strain = {gam!r}: outside the "
                         "domain of the closed-form helix angle (Eq. 28 arcsin argument > 1)")
    return r


# ---------------------------------------------------------------------------------------------
# Homogenised rope stiffness (computed once per parameter set)
# ---------------------------------------------------------------------------------------------


def rope_tangent_stiffness(p: Params, EI_bundle: float | None = None) -> np.ndarray:
    """Tangent of (F_T^r [N], M_T^r [N m]) with respect to (eps_r, phi_r [1/m]) at rest.

    phi_r is the rope's twist rate in the sense of the coil (gamma_r = eta_b r_r0 phi_r).
    Computed by the complex step, exact to rounding. Returns ``[[dF/de, dF/dphi],
    [dM/de, dM/dphi]]`` in (N, N m; N m, N m^2). Not symmetric in general (closure 7).
    """
    if EI_bundle is None:
        EI_bundle = bundle_bending_stiffness(p)
    h = 1e-20
    dgam_dphi = p.eta_b * rope_reference_radius(p)
    re = rope_resultants(p, 1j * h, 0.0 + 0j, EI_bundle)
    rg = rope_resultants(p, 0.0 + 0j, 1j * h, EI_bundle)
    K = np.array([[np.imag(re.force) / h, np.imag(rg.force) / h * dgam_dphi],
                  [np.imag(re.torque) / h, np.imag(rg.torque) / h * dgam_dphi]], dtype=float)
    return K
