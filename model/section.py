"""Per-parameter-set constants of the coiled rope's cross-section (Sec. 3.6, Eqs. 49-55).

Everything here is computed once per parameter set (cached on the ``Params`` object) so that
the per-time-step coil solve in :mod:`tcp_muscle.model.coil` is a handful of scalar
operations: the section resultants of Eq. (55) are linear in the rope strain, the curvature
change and the twist change once these integrals are known.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .anisotropy import rod_stiffness_axial_shear, stiffness_local
from .geometry import bundle_reference_radius, rope_envelope_radius, rope_reference_radius
from .hierarchy import (
    bundle_bending_stiffness,
    helical_bending_stiffness,
    rope_tangent_stiffness,
)
from .values import Value

if TYPE_CHECKING:
    from .parameters import Params


@dataclass(frozen=True)
class SectionConstants:
    """Precomputed constants of the coiled rope (SI units). See docs/model.md."""

    a: float          # rope envelope radius [m]
    area: float       # envelope area pi a^2 [m^2]
    length_rope: float  # rope centreline length l = L_c0 / sin(theta_c0) [m]
    L0: float         # fabricated coil length [m]
    kap0: float       # initial curvature cos^2(theta_c0)/R_c0 [1/m] (Eq. 49)
    tau0: float       # initial torsion sin cos / R_c0 [1/m] (Eq. 49)
    k0: float         # turns per rope length, cos(theta_c0)/R_c0 [1/m]
    K11: float        # rope axial stiffness [N]
    K12: float        # dF/dphi [N m]
    K21: float        # dM/deps [N m]
    K22: float        # rope torsional stiffness [N m^2]
    B: float          # rope bending stiffness [N m^2]
    c1: float         # int y/g dS / A [m]        (curved-beam metric, Eq. 52)
    c2: float         # int y^2/g dS / I [1]
    c3: float         # int r^2/g dS / J [1]     (Eq. 53)
    nu: float         # Poisson ratio for the radial displacement (closure 10)
    cos2_mean: float  # section mean of cos^2(phi) [1]  (rotated thermal strain, closure 9)
    g_th: float       # free thermal twist per (e1 - e2) [1/m] (closure 9, signed)
    alpha1_0: float
    alpha1_slope: float
    alpha2: float
    T_ref: float
    strain_limit: float
    torque_free: bool
    E_eff: float      # K11 / A [Pa]
    G_eff: float      # K22 / J [Pa]
    EI_bundle: float  # bundle bending stiffness (Eq. 38) [N m^2], 0 for a monofilament


@functools.lru_cache(maxsize=8)
def _legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (computed once per ``n``: read-only)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = w.flags.writeable = False
    return x, w


def _gauss_r(a: float, n: int = 48) -> tuple[np.ndarray, np.ndarray]:
    x, w = _legendre(n)
    return 0.5 * a * (x + 1.0), 0.5 * a * w


def curvature_section_integrals(a: float, kap0: float, nr: int = 48,
                                na: int = 96) -> tuple[float, float, float]:
    """(int y/g dS, int y^2/g dS, int r^2/g dS) over the disk of radius ``a``, g = 1 + kap0 y.

    y = r cos(alpha) is the distance from the centreline away from the coil axis (Eq. 50's
    metric factor). Gauss-Legendre in r, trapezoid (spectral) in alpha.
    """
    r, wr = _gauss_r(a, nr)
    al = np.linspace(0.0, 2 * np.pi, na, endpoint=False)
    wa = 2 * np.pi / na
    R, AL = np.meshgrid(r, al, indexing="ij")
    y = R * np.cos(AL)
    g = 1.0 + kap0 * y
    dS = (wr[:, None] * R) * wa
    return (float(np.sum(y / g * dS)), float(np.sum(y * y / g * dS)),
            float(np.sum(R * R / g * dS)))


def bias_profile(a: float, bias_surface: float, nr: int = 48
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radial nodes, weights (with 2 pi r) and tan(phi(r)) = (r/a) tan(phi_s) (closure 12)."""
    r, wr = _gauss_r(a, nr)
    return r, 2 * np.pi * r * wr, (r / a) * math.tan(bias_surface)


def section_constants(p: Params) -> SectionConstants:
    """Compute (or fetch from the cache on ``p``) the section constants of ``p``."""
    cached = p.__dict__.get("_section_constants")
    if cached is not None:
        return cached
    c = compute_section_constants(p)
    object.__setattr__(p, "_section_constants", c)
    return c


def compute_section_constants(p: Params) -> SectionConstants:
    """The section constants of ``p``, computed afresh (no cache)."""
    a = rope_envelope_radius(p)
    A = math.pi * a * a
    I = math.pi * a**4 / 4.0  # noqa: E741 (second moment of area)
    J = math.pi * a**4 / 2.0
    R0, th0 = p.coil_radius, p.coil_angle
    kap0 = math.cos(th0) ** 2 / R0
    tau0 = math.sin(th0) * math.cos(th0) / R0
    r, w2pi, tphi = bias_profile(a, p.bias_angle)
    cos2 = 1.0 / (1.0 + tphi**2)
    sin2phi = 2.0 * tphi / (1.0 + tphi**2)

    if p.structure == "hierarchical":
        EIb = bundle_bending_stiffness(p)
        K = rope_tangent_stiffness(p, EIb)
        if p.symmetrize_rope:
            off = 0.5 * (K[0, 1] + K[1, 0])
            K = np.array([[K[0, 0], off], [off, K[1, 1]]])
        E_eff, G_eff = K[0, 0] / A, K[1, 1] / J
        if p.bending == "solid":
            B = E_eff * I                                              # Eq. 55, closure 8
        else:
            B = helical_bending_stiffness(p.n_bundles, EIb, p.bundle_angle, 1.0 / kap0,
                                          rope_reference_radius(p))    # Eq. 38 one level up
        G_th = G_eff
    else:
        EIb = 0.0
        Q = stiffness_local(p.E1, p.E2, p.G12, p.G23, p.nu12, p.nu23)
        rod = np.array([rod_stiffness_axial_shear(Q, math.atan(t)) for t in tphi])
        K11 = float(np.sum(rod[:, 0, 0] * w2pi))
        K12 = float(np.sum(rod[:, 0, 1] * r * w2pi))
        K22 = float(np.sum(rod[:, 1, 1] * r * r * w2pi))
        K = np.array([[K11, K12], [K12, K22]])
        B = float(np.sum(rod[:, 0, 0] * r * r * w2pi)) / 2.0          # int E y^2 dS
        E_eff, G_eff = K11 / A, K22 / J
        G_th = None
    if not p.rope_coupling:
        K = np.array([[K[0, 0], 0.0], [0.0, K[1, 1]]])

    I1, I2, J1 = curvature_section_integrals(a, kap0)
    # thermal shear gamma_th(r) = (e1 - e2) sin(2 phi(r)); torque int G gamma_th r dS (closure 9)
    if G_th is None:
        rod_g = np.array([rod_stiffness_axial_shear(
            stiffness_local(p.E1, p.E2, p.G12, p.G23, p.nu12, p.nu23), math.atan(t))[1, 1]
            for t in tphi])
        torque_per_de = float(np.sum(rod_g * sin2phi * r * w2pi))
    else:
        torque_per_de = G_th * float(np.sum(sin2phi * r * w2pi))
    g_th = p.coil_chirality * p.thermal_torsion_efficiency * torque_per_de / K[1, 1]
    return SectionConstants(
        a=a, area=A, length_rope=p.coil_length / math.sin(th0), L0=p.coil_length,
        kap0=kap0, tau0=tau0, k0=math.cos(th0) / R0,
        K11=float(K[0, 0]), K12=float(K[0, 1]), K21=float(K[1, 0]), K22=float(K[1, 1]),
        B=float(B), c1=I1 / A, c2=I2 / I, c3=J1 / J, nu=p.nu12,
        cos2_mean=float(np.sum(cos2 * w2pi) / A), g_th=float(g_th),
        alpha1_0=p.alpha1_0, alpha1_slope=p.alpha1_slope, alpha2=p.alpha2, T_ref=p.T_ref,
        strain_limit=p.strain_limit, torque_free=p.end_condition == "torque_free",
        E_eff=float(E_eff), G_eff=float(G_eff), EI_bundle=float(EIb))


def fibril_thermal_strains(c: SectionConstants, T: Value) -> tuple[Value, Value]:
    """Free fibril strains (e1 along, e2 across) from T_ref to T (closure 11) [1].

    alpha_1(T) = alpha1_0 + alpha1_slope (T - 273.15) is the tangent CTE of Table 1 (T in
    degC in the paper's fit), integrated from the reference temperature.
    """
    tc, tc0 = T - 273.15, c.T_ref - 273.15
    e1 = c.alpha1_0 * (T - c.T_ref) + 0.5 * c.alpha1_slope * (tc * tc - tc0 * tc0)
    e2 = c.alpha2 * (T - c.T_ref)
    return e1, e2


def rope_thermal_strains(c: SectionConstants, T: Value) -> tuple[Value, Value, Value]:
    """(mean axial thermal strain, free thermal twist [1/m], radial thermal strain) at T.

    eps_th = e1 <cos^2 phi> + e2 <sin^2 phi> (Eq. 54 rotated); tau_th = g_th (e1 - e2).
    """
    e1, e2 = fibril_thermal_strains(c, T)
    eth = e1 * c.cos2_mean + e2 * (1.0 - c.cos2_mean)
    return eth, c.g_th * (e1 - e2), e2


def rope_thermal_rates(c: SectionConstants, T: Value) -> tuple[Value, Value, Value]:
    """Temperature derivatives of :func:`rope_thermal_strains` [1/K, 1/(m K), 1/K]."""
    de1 = c.alpha1_0 + c.alpha1_slope * (T - 273.15)
    de2 = c.alpha2
    return de1 * c.cos2_mean + de2 * (1.0 - c.cos2_mean), c.g_th * (de1 - de2), de2


def bundle_radius_info(p: Params) -> dict[str, float]:
    """Reference radii r_b0, r_r0 and envelope a [m] (closure 2)."""
    return dict(r_b0=bundle_reference_radius(p), r_r0=rope_reference_radius(p),
                a=rope_envelope_radius(p))
