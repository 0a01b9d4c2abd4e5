"""Actuation metrics of Sec. 5.4 (Eqs. 58-62), paper-literal and consistently normalised.

Paper-literal values take ``L_c0`` as the fabricated coil length (the only definition, Eq. 58)
and ``r_r`` as the rope envelope radius (closure 6). The consistent values normalise every
quantity by the loaded length at the cold temperature and the rope section area; see
docs/model.md, "Metrics".
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from .coil import coil_equilibrium, coil_isometric, surface_strain
from .parameters import Params
from .section import section_constants


@dataclass(frozen=True)
class ActuationMetrics:
    """Actuation from ``T_cold`` to ``T_hot`` under a hanging ``load`` (SI units).

    Consistent: ``stroke`` [m] = L(T_cold) - L(T_hot); ``actuation_strain`` [1] = stroke /
    L(T_cold); ``effective_stiffness`` [Pa] = (dF/dL) L(T_cold) / A_r; ``actuation_stress``
    [Pa] = isometric (blocked) force rise at L(T_cold) when heated to T_hot, over A_r;
    ``energy_density`` [J/m^3] = load * stroke / (A_r l), the isotonic work per rope volume.

    Paper-literal (signed as printed; contraction is negative): ``strain_eq61`` =
    (delta(T1) - delta(T0)) / (L_c0 sin th0); ``stiffness_eq62`` = F L_c0 sin^2 th0 /
    (pi r_r^2 delta(T0)); ``stress_eq60`` = E_c eps_c; ``energy_eq59`` = sigma_c eps_c.
    """

    T_cold: float
    T_hot: float
    load: float
    stroke: float
    actuation_strain: float
    effective_stiffness: float
    actuation_stress: float
    energy_density: float
    blocked_force: float
    blocked_within_strain_limit: bool
    strain_eq61: float
    stiffness_eq62: float
    stress_eq60: float
    energy_eq59: float


def actuation_metrics(p: Params, T_hot: float, load: float, T_cold: float | None = None
                      ) -> ActuationMetrics:
    """Metrics of heating from ``T_cold`` (default ``p.T_ref``) to ``T_hot`` [K] at ``load`` [N].

    ``load`` must be > 0: Eq. (62) divides by the elongation the load causes at T_cold.
    """
    if not (isinstance(load, numbers.Real) and not isinstance(load, bool)
            and math.isfinite(load) and load > 0.0):
        raise ValueError(f"load = {load!r} N is out of range; allowed: (0, inf) N "
                         "(Eq. 62 divides by the elongation under load)")
    T0 = p.T_ref if T_cold is None else T_cold
    c = section_constants(p)
    cold = coil_equilibrium(p, T0, load)
    hot = coil_equilibrium(p, T_hot, load, guess=cold)
    blocked = coil_isometric(p, T_hot, cold.length, guess=cold, check_strain=False)
    within = surface_strain(p, blocked) <= p.strain_limit
    stroke = cold.length - hot.length
    L0, s0 = c.L0, math.sin(p.coil_angle)
    d0, d1 = cold.length - L0, hot.length - L0                       # Eq. 58
    if d0 == 0.0:
        raise ValueError(f"load = {load!r} N is too small: the elongation it causes rounds to "
                         "zero and Eq. 62 divides by it; allowed: a load that stretches the coil")
    eps61 = (d1 - d0) / (L0 * s0)                                    # Eq. 61
    E62 = load * L0 * s0 * s0 / (math.pi * c.a**2 * d0)              # Eq. 62
    return ActuationMetrics(
        T_cold=T0, T_hot=T_hot, load=load, stroke=stroke,
        actuation_strain=stroke / cold.length,
        effective_stiffness=cold.stiffness * cold.length / c.area,
        actuation_stress=(blocked.load - load) / c.area,
        energy_density=load * stroke / (c.area * c.length_rope),
        blocked_force=blocked.load, blocked_within_strain_limit=bool(within),
        strain_eq61=eps61, stiffness_eq62=E62, stress_eq60=E62 * eps61,
        energy_eq59=E62 * eps61 * eps61)
