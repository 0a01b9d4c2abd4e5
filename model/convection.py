"""Natural convection from a cylinder in still air: air properties and Nusselt correlations.

Every function is plain arithmetic, square roots, exponentials and logarithms of positive
quantities, so it evaluates on floats, complex numbers (the complex-step derivative),
elementwise on NumPy arrays and on CasADi SX/MX symbols alike (no branches). The code evaluates
each formula in a form that is short in time, because CasADi compiles it into the native FMU's
C, where the heat loss sits on the critical path of every model call:

* the Sutherland t^1.5 cancels from Pr and Gr, which are rational functions of the film
  temperature;
* with Gr = Ra / Pr, Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27) = Gr^(1/6) Phi, where the Prandtl
  factor Phi = Pr^(1/6) [1 + (c/Pr)^(9/16)]^(-8/27) depends on the film temperature alone:
  one exponential of ln(Gr)/6, whose ln Gr the thin-cylinder xi^C = const exp(-(C/4) ln Gr)
  shares;
* the Sutherland Pr is S / (1 - z), z = (S_k - S_mu) / (T_f + S_k), so Phi is a smooth
  function of z with 0 < z <= 83/194 for every T_f >= 0 (its only singularity, a branch point,
  at z = 1); it is evaluated by its [6/6] Pade approximant in z (:func:`prandtl_factor`): two
  polynomials and one division instead of four square roots, a logarithm and an exponential,
  within 1.4e-15 relative of the formula for T_f >= 150 K and 1e-11 for every T_f >= 0.
* the coil's blend (1 - w) h_rope + w h_coil weighs the rope's Langmuir film by its conduction
  resistance 2/Nu_D, w = 1 / (1 + (rho_s Nu_D / 2)^4) (:func:`film_resistance_weight`): it is
  (Q + Nu_D^4 P) / (1 + c Nu_D^4) (:func:`blended_natural_convection`), two squarings and one
  division after the rope's Nusselt number, no exponential after the correlation's own.

The docstrings give the formulas as published; the tests check the forms against them.

Air at atmospheric pressure, properties at the film temperature T_f = (T_s + T_amb) / 2:

* dynamic viscosity and thermal conductivity by Sutherland's law with White's constants
  (F. M. White, *Viscous Fluid Flow*, 3rd ed., McGraw-Hill 2006, Tables 1-2 and 1-3:
  mu_0 = 1.716e-5 Pa s, S = 111 K; k_0 = 0.0241 W/(m K), S = 194 K; T_0 = 273 K; within 2 %
  of tabulated air over 170-1900 K (mu) and 160-2000 K (k));
* density of an ideal gas rho = p / (R_air T) at p = 101325 Pa; c_p = 1007 J/(kg K) constant
  (tabulated 1006-1014 J/(kg K) over 250-450 K); beta = 1 / T_f (ideal gas).

Correlations (Ra and Gr built on the characteristic length named in each function):

* horizontal cylinder: Churchill & Chu (1975), *Correlating equations for laminar and
  turbulent free convection from a horizontal cylinder*, Int. J. Heat Mass Transfer 18,
  1049-1053, Eq. for the whole range Ra_D <= 1e12;
* vertical plate: Churchill & Chu (1975), *Correlating equations for laminar and turbulent free
  convection from a vertical plate*, Int. J. Heat Mass Transfer 18, 1323-1329, whole-range Eq.;
* thin vertical cylinder: the plate value times the curvature correction
  Nu / Nu_plate = 1 + B (32^0.5 Gr_L^-0.25 L / D)^C of Popiel, Wojtkowiak & Bober (2007),
  *Laminar free convective heat transfer from isothermal vertical slender cylinder*,
  Exp. Thermal Fluid Sci. 32, 607-613 (reviewed in Popiel 2008, Heat Transfer Eng. 29,
  521-536), a fit to Cebeci's (1974) boundary-layer solutions, with B and C evaluated at the
  Prandtl number of air.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.polynomial import polynomial as npoly
from scipy.interpolate import pade
from scipy.special import binom

from .values import Value

#: standard gravity [m/s^2]
GRAVITY = 9.80665
#: atmospheric pressure [Pa]
PRESSURE = 101325.0
#: specific gas constant of dry air [J/(kg K)]
R_AIR = 287.05
#: specific heat of air at constant pressure [J/(kg K)]
CP_AIR = 1007.0
#: Sutherland reference temperature [K] and constants of White (2006)
SUTHERLAND_T0 = 273.0
MU_0, S_MU = 1.716e-5, 111.0
K_0, S_K = 0.0241, 194.0
#: Prandtl number of air at which the thin-cylinder coefficients B, C are evaluated
#: (air: 0.707 at 300 K, 0.700 at 400 K; B and C change by < 0.5 % over that range)
PR_AIR = 0.71
#: Pr = mu c_p / k of the Sutherland laws is PRANDTL_SCALE (T + S_k) / (T + S_mu) [1]:
#: the factors (T/T_0)^1.5 of mu and k cancel
PRANDTL_SCALE = CP_AIR * MU_0 * (SUTHERLAND_T0 + S_MU) / (K_0 * (SUTHERLAND_T0 + S_K))
#: Gr = g dT L^3 / (T_f nu^2) with nu = mu R T_f / p is
#: GRASHOF_SCALE dT L^3 (T_f + S_mu)^2 / T_f^6 [1/(K m^3) times K^6 / K^2 = K^3 / (K m^3)]:
#: (T_f/T_0)^3 from mu^2 and T_f^3 from beta and rho^-2 combine to T_f^6
GRASHOF_SCALE = GRAVITY * (PRESSURE * SUTHERLAND_T0**1.5
                           / (R_AIR * MU_0 * (SUTHERLAND_T0 + S_MU)))**2
#: Churchill & Chu (1975) constants c of the Prandtl term (c/Pr)^(9/16) and the offsets a of
#: Nu^(1/2) = a + 0.387 Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27)
PLATE_C, PLATE_A = 0.492, 0.825
CYLINDER_C, CYLINDER_A = 0.559, 0.60


def exact_prandtl_factor(prandtl: Value, c: float) -> Value:
    """Phi = Pr^(1/6) [1 + (c/Pr)^(9/16)]^(-8/27) [1] of the Churchill-Chu correlations, as
    printed (powers)."""
    return prandtl**(1.0 / 6.0) * (1.0 + (c / prandtl)**(9.0 / 16.0))**(-8.0 / 27.0)


def prandtl_factor_series(c: float, order: int) -> np.ndarray:
    """Taylor coefficients (z^0 .. z^order) of Phi(z) = :func:`exact_prandtl_factor` at
    Pr = S / (1 - z) (module docstring): S^(1/6) (1 - z)^(-1/6) [1 + k (1 - z)^(9/16)]^(-8/27),
    k = (c/S)^(9/16), from the binomial series, [.] composed as
    (1 + k)^(-8/27) sum_j binom(-8/27, j) w^j with w = k ((1 - z)^(9/16) - 1) / (1 + k)
    (no constant term, so ``order`` terms are exact)."""
    n = np.arange(order + 1)
    k = (c / PRANDTL_SCALE)**(9.0 / 16.0)
    w = k * binom(9.0 / 16.0, n) * (-1.0)**n / (1.0 + k)
    w[0] = 0.0
    composed = np.zeros(order + 1)
    for j in range(order + 1):
        term = npoly.polypow(w, j)[:order + 1]
        composed[:term.size] += binom(-8.0 / 27.0, j) * term
    outer = binom(-1.0 / 6.0, n) * (-1.0)**n
    return (PRANDTL_SCALE**(1.0 / 6.0) * (1.0 + k)**(-8.0 / 27.0)
            * npoly.polymul(composed, outer)[:order + 1])


def _prandtl_factor_coefficients(c: float) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
    """(Phi_0, numerator, denominator) of the [6/6] Pade approximant of Phi in z
    (:func:`scipy.interpolate.pade` of :func:`prandtl_factor_series`), as
    Phi_0 N(d) / D(d) with N, D monic sextics in d = T_f + S_k (d^6 p(dS/d), dS = S_k - S_mu).
    """
    n = 6   # :func:`_monic_sextic` evaluates them
    p, q = pade(prandtl_factor_series(c, 2 * n), n)
    pz, qz = p.coeffs[::-1], q.coeffs[::-1]        # z^0 .. z^n
    dS = S_K - S_MU
    num = tuple(float(pz[i] / pz[0] * dS**i) for i in range(n + 1))
    den = tuple(float(qz[i] / qz[0] * dS**i) for i in range(n + 1))
    return float(pz[0] / qz[0]), num, den


#: the Pade coefficients of the Prandtl factor for each Churchill-Chu constant c
_PRANDTL_PADE = {c: _prandtl_factor_coefficients(c) for c in (PLATE_C, CYLINDER_C)}


def _exp(x: Value) -> Value:
    """exp(x) of a float, complex number, NumPy array or CasADi symbol."""
    if isinstance(x, float):
        return math.exp(x)
    return x.exp() if hasattr(x, "exp") else np.exp(x)


def _log(x: Value) -> Value:
    """ln(x) of x > 0 (a float, complex number, NumPy array or CasADi symbol)."""
    if isinstance(x, float):
        return math.log(x)
    return x.log() if hasattr(x, "log") else np.log(x)


class AirProperties(NamedTuple):
    """Air at one temperature (each field a :data:`Value`)."""

    conductivity: Value  #: k [W/(m K)]
    kinematic_viscosity: Value  #: nu [m^2/s]
    prandtl: Value  #: Pr [1]


def air_properties(temperature: Value) -> AirProperties:
    """Properties of air at ``temperature`` [K] and atmospheric pressure (module docstring):
    k and mu by Sutherland's laws, nu = mu / rho, Pr = mu c_p / k (evaluated as the equal
    :data:`PRANDTL_SCALE` (T + S_k) / (T + S_mu))."""
    t = temperature / SUTHERLAND_T0
    t_15 = t * t**0.5   # t^1.5 with a square root (cheaper than a general power in C)
    mu = MU_0 * t_15 * (SUTHERLAND_T0 + S_MU) / (temperature + S_MU)
    k = K_0 * t_15 * (SUTHERLAND_T0 + S_K) / (temperature + S_K)
    rho = PRESSURE / (R_AIR * temperature)
    return AirProperties(k, mu / rho, prandtl_number(temperature))


def prandtl_number(temperature: Value) -> Value:
    """Pr = mu c_p / k [1] of air at ``temperature`` [K]: with both Sutherland laws the
    (T/T_0)^1.5 cancels, Pr = :data:`PRANDTL_SCALE` (T + S_k) / (T + S_mu)."""
    return PRANDTL_SCALE * (temperature + S_K) / (temperature + S_MU)


def _monic_sextic(c: tuple[float, ...], x: Value) -> Value:
    """x^6 + c_1 x^5 + ... + c_6 for ``c`` = (1, c_1, ..., c_6), by Estrin's scheme
    (c_6 + c_5 x) + x^2 (c_4 + c_3 x) + x^4 (c_2 + c_1 x + x^2): three levels deep where
    Horner's rule is six."""
    x2 = x * x
    return (c[6] + c[5] * x) + x2 * (c[4] + c[3] * x) + (x2 * x2) * (c[2] + c[1] * x + x2)


def prandtl_factor(film_temperature: Value, c: float) -> Value:
    """Phi = Pr^(1/6) [1 + (c/Pr)^(9/16)]^(-8/27) [1] at ``film_temperature`` [K] for the
    Churchill-Chu constant ``c`` (:data:`PLATE_C` or :data:`CYLINDER_C`), Pr of
    :func:`prandtl_number`: by its [6/6] Pade approximant in z = (S_k - S_mu) / (T_f + S_k)
    (module docstring), evaluated as Phi_0 N(d) / D(d), d = T_f + S_k (two monic sextics, one
    division). Relative error below 1.4e-15 for T_f >= 150 K and 1e-11 for every T_f >= 0."""
    if c not in _PRANDTL_PADE:
        raise ValueError(f"c = {c!r} has no Pade approximant here; allowed: {PLATE_C} (vertical "
                         f"plate), {CYLINDER_C} (horizontal cylinder)")
    phi0, num, den = _PRANDTL_PADE[c]
    d = film_temperature + S_K
    return phi0 * (_monic_sextic(num, d) / _monic_sextic(den, d))


def grashof(temperature_difference: Value, film_temperature: Value, length: Value) -> Value:
    """Gr = g beta |dT| L^3 / nu^2 [1], beta = 1/T_f; ``temperature_difference`` must be > 0
    (pass a magnitude). Evaluated as the equal :data:`GRASHOF_SCALE` |dT| L^3
    (T_f + S_mu)^2 / T_f^6 (Sutherland's mu, ideal-gas rho: no root, one division), as
    (...) |dT| (1 / T_f^3)^2: the division runs while the caller's smoothed |dT| (a square
    root) is still being computed, and only a multiplication waits for it."""
    s = film_temperature + S_MU
    t3 = film_temperature * film_temperature * film_temperature
    inv_t3 = 1.0 / t3
    return (GRASHOF_SCALE * (length * length * length) * (s * s) * temperature_difference
            * (inv_t3 * inv_t3))


def _churchill_chu(log_grashof: Value, prandtl_factor_: Value, offset: float) -> Value:
    """{a + 0.387 Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27)}^2 from ``log_grashof`` = ln(Ra/Pr)
    and ``prandtl_factor_`` = Phi = Pr^(1/6) [1 + (c/Pr)^(9/16)]^(-8/27), ``offset`` = a:
    {a + Phi exp(ln(Gr)/6 + ln 0.387)}^2 (finite for every Ra > 0)."""
    root = offset + prandtl_factor_ * _exp(log_grashof * (1.0 / 6.0) + math.log(0.387))
    return root * root


def nusselt_horizontal_cylinder(rayleigh: Value, prandtl: Value) -> Value:
    """Churchill & Chu (1975) for a long horizontal cylinder, on the diameter:
    Nu_D = {0.60 + 0.387 Ra_D^(1/6) / [1 + (0.559/Pr)^(9/16)]^(8/27)}^2, Ra_D <= 1e12."""
    return _churchill_chu(_log(rayleigh / prandtl), exact_prandtl_factor(prandtl, CYLINDER_C),
                          CYLINDER_A)


def nusselt_vertical_plate(rayleigh: Value, prandtl: Value) -> Value:
    """Churchill & Chu (1975) for a vertical plate, on the height (laminar and turbulent):
    Nu_L = {0.825 + 0.387 Ra_L^(1/6) / [1 + (0.492/Pr)^(9/16)]^(8/27)}^2."""
    return _churchill_chu(_log(rayleigh / prandtl), exact_prandtl_factor(prandtl, PLATE_C),
                          PLATE_A)


def thin_cylinder_coefficients(prandtl: float = PR_AIR) -> tuple[float, float]:
    """(B, C) of the thin-cylinder correction at ``prandtl`` (Popiel, Wojtkowiak & Bober 2007):
    B = 0.0571322 + 0.20305 Pr^-0.43, C = 0.9165 - 0.0043 Pr^0.5 + 0.01333 ln Pr
    + 0.0004809 / Pr."""
    B = 0.0571322 + 0.20305 * prandtl**-0.43
    C = 0.9165 - 0.0043 * prandtl**0.5 + 0.01333 * math.log(prandtl) + 0.0004809 / prandtl
    return B, C


def thin_cylinder_factor(grashof_length: Value, length_over_diameter: Value,
                         prandtl: float = PR_AIR) -> Value:
    """Curvature correction Nu_cylinder / Nu_plate of a vertical slender cylinder
    (Popiel, Wojtkowiak & Bober 2007): 1 + B xi^C, xi = 32^0.5 Gr_L^-0.25 L/D, with B and C
    of :func:`thin_cylinder_coefficients` (``prandtl`` a float)."""
    return _thin_cylinder_factor(_log(grashof_length), length_over_diameter, prandtl)


def _thin_cylinder_factor(log_grashof: Value, length_over_diameter: Value,
                          prandtl: float = PR_AIR) -> Value:
    """:func:`thin_cylinder_factor` from ln Gr_L, evaluated as the equal
    1 + B (32^0.5 L/D)^C exp(-(C/4) ln Gr_L) (the first power a number for a float L/D)."""
    B, C = thin_cylinder_coefficients(prandtl)
    return 1.0 + B * (32.0**0.5 * length_over_diameter)**C * _exp(log_grashof * (-0.25 * C))


def nusselt_horizontal(temperature_difference: Value, film_temperature: Value,
                       diameter: float) -> Value:
    """Nu_D [1] of a long horizontal cylinder of ``diameter`` [m] (Churchill & Chu 1975, as
    :func:`nusselt_horizontal_cylinder`) at |dT| ``temperature_difference`` [K] (> 0) and the
    film temperature [K], with the Prandtl factor of :func:`prandtl_factor`."""
    log_gr = _log(grashof(temperature_difference, film_temperature, diameter))
    return _churchill_chu(log_gr, prandtl_factor(film_temperature, CYLINDER_C), CYLINDER_A)


def conduction_film_thickness(nusselt: Value, diameter: float) -> Value:
    """Thickness delta [m] of Langmuir's conduction film around a cylinder of ``diameter``
    [m] with Nusselt number ``nusselt`` (on the diameter): the stagnant layer that conducts
    the convected heat, Nu_D = 2 / ln(1 + 2 delta / D), so delta = (D/2) (exp(2/Nu_D) - 1)
    (I. Langmuir, Convection and conduction of heat in gases, Phys. Rev. 34 (1912) 401-422)."""
    return 0.5 * diameter * (_exp(2.0 / nusselt) - 1.0)


def film_resistance_weight(nusselt: Value, diameter: float, gap: float) -> Value:
    """Weight w [1] of the coil envelope in the blended natural convection of a coil of a rope
    of ``diameter`` d [m] with the clear ``gap`` s [m] between turns, from the rope's
    horizontal-cylinder ``nusselt`` number Nu_D: w = rho^4 / (rho^4 + rho_s^4), the ratio of
    the conduction resistances of Langmuir's film (I. Langmuir, Phys. Rev. 34 (1912) 401-422:
    Nu_D = 2 / ln(1 + 2 delta / d)): rho = ln(1 + 2 delta / d) = 2 / Nu_D of the rope's own
    film of thickness delta (:func:`conduction_film_thickness`) and rho_s = ln(1 + 2 s / d) of
    a film that just fills the gap. Equal to 1 / (1 + (rho_s Nu_D / 2)^4); 1/2 where the film
    fills the gap (delta = s), -> 1 for touching turns (1 at s = 0), -> 0 far apart."""
    rho_s = math.log1p(2.0 * gap / diameter)
    m = 0.5 * rho_s * nusselt
    m2 = m * m
    return 1.0 / (1.0 + m2 * m2)


def natural_convection_coefficient(temperature_difference: Value, film_temperature: Value,
                                   diameter: float, length: float, orientation: str,
                                   factor: Value = 1.0) -> Value:
    """Mean natural-convection coefficient h [W/(m^2 K)] of an isothermal cylinder in air,
    times ``factor``.

    h = Nu k / l on the length l of the correlation, Ra = Gr Pr, Pr and Gr at the film
    temperature; the Churchill-Chu Prandtl factor by :func:`prandtl_factor`.

    Parameters
    ----------
    temperature_difference : Value
        |T_s - T_amb| [K], > 0 (callers pass a smooth, positive magnitude).
    film_temperature : Value
        (T_s + T_amb) / 2 [K].
    diameter, length : float
        Cylinder diameter D and length L [m].
    orientation : str
        ``"horizontal"`` (Churchill-Chu on D) or ``"vertical"`` (Churchill-Chu plate on L times
        the thin-cylinder correction).
    factor : Value
        Multiplied into the factors that do not wait for the correlation (a heat flow
        h A dT / C is ``factor`` = A dT / C): the Nusselt number's exponential is multiplied
        last. Default 1 (h itself).
    """
    if orientation not in ("horizontal", "vertical"):
        raise ValueError(f"orientation = {orientation!r} is unknown; allowed: 'vertical', "
                         "'horizontal'")
    air = air_properties(film_temperature)
    if orientation == "horizontal":
        log_gr = _log(grashof(temperature_difference, film_temperature, diameter))
        Nu = _churchill_chu(log_gr, prandtl_factor(film_temperature, CYLINDER_C), CYLINDER_A)
        return Nu * (air.conductivity * (factor / diameter))
    log_gr = _log(grashof(temperature_difference, film_temperature, length))
    plate = _churchill_chu(log_gr, prandtl_factor(film_temperature, PLATE_C), PLATE_A)
    # the plate Nusselt number last: the factors that do not wait for it are multiplied first
    return plate * (_thin_cylinder_factor(log_gr, length / diameter)
                    * (air.conductivity * (factor / length)))


def blended_natural_convection(temperature_difference: Value, film_temperature: Value,
                               rope_diameter: float, coil_diameter: float, length: float,
                               orientation: str, gap: float, rope_factor: Value,
                               coil_factor: Value) -> Value:
    """(1 - w) h_rope ``rope_factor`` + w h_coil ``coil_factor`` [W/(m^2 K) times the factors]
    of a coil in one pass: h_rope and h_coil the correlations of
    :func:`natural_convection_coefficient` on the rope (diameter ``rope_diameter``) and on the
    coil's envelope (``coil_diameter``), both of length ``length``; w the
    :func:`film_resistance_weight` of the rope's horizontal-cylinder Nusselt number, its
    diameter and s = ``gap`` [m].

    Evaluated in a form that is short in time (the same value within rounding; the tests
    compare it with the printed formula to 1e-12 relative):

    * one logarithm and one exponential of the Grashof number for all three correlations:
      Gr scales as the cube of its length, so Ra_D^(1/6) of another diameter is the same
      exponential times a constant (D'/D)^(1/2), and the thin-cylinder factors of the two
      diameters share exp(-(C/4) ln Gr_L);
    * with rho = 2/Nu_D and rho_s of :func:`film_resistance_weight`, w = 1 / (1 + m) and
      1 - w = m / (1 + m), m = (rho_s Nu_D / 2)^4 = c Nu_D^4 (c = (rho_s/2)^4 a number): the
      blend is (Q + Nu_D^4 P) / (1 + c Nu_D^4) with
      P = c h_rope ``rope_factor`` and Q = h_coil ``coil_factor``; after the Nusselt root
      only three squarings, a multiply-add each for the numerator and the denominator and one
      division remain (no exponential after the correlation's own);
    * the constants of the geometry (sigma^2, (D'/D)^(1/2), 1/L, 1/d, 1/D, the thin-cylinder
      powers) are numbers for float arguments, folded once (into the native FMU's C at its
      generation), and multiplied in where the symbols do not wait for them.
    """
    if orientation not in ("horizontal", "vertical"):
        raise ValueError(f"orientation = {orientation!r} is unknown; allowed: 'vertical', "
                         "'horizontal'")
    air = air_properties(film_temperature)
    d, D = rope_diameter, coil_diameter
    c = (0.5 * math.log1p(2.0 * gap / d))**4                  # (rho_s / 2)^4, a number
    ref = d if orientation == "horizontal" else length
    log_gr = _log(grashof(temperature_difference, film_temperature, ref))
    root = _exp(log_gr * (1.0 / 6.0) + math.log(0.387))        # 0.387 Gr_ref^(1/6)
    phi_c = prandtl_factor(film_temperature, CYLINDER_C)
    # the rope as a horizontal cylinder: its film resistance 2/Nu (the constant into phi_c)
    rope_root = CYLINDER_A + (phi_c if orientation == "horizontal"
                              else phi_c * (d / length)**0.5) * root
    nu_rope_h = rope_root * rope_root
    nu2 = nu_rope_h * nu_rope_h
    nu4 = nu2 * nu2
    if orientation == "horizontal":
        coil_root = CYLINDER_A + (phi_c * (D / d)**0.5) * root
        nu_coil = coil_root * coil_root
        k = air.conductivity
        P = nu_rope_h * (k * (rope_factor * (c / d)))
        Q = nu_coil * (k * (coil_factor * (1.0 / D)))
        return (Q + nu4 * P) / (1.0 + c * nu4)
    plate_root = PLATE_A + prandtl_factor(film_temperature, PLATE_C) * root
    B, C = thin_cylinder_coefficients(PR_AIR)
    xi_c = _exp(log_gr * (-0.25 * C))
    f_rope = 1.0 + B * (32.0**0.5 * length / d)**C * xi_c
    f_coil = 1.0 + B * (32.0**0.5 * length / D)**C * xi_c
    plate = (plate_root * plate_root) * (air.conductivity * (1.0 / length))
    P = plate * (f_rope * (rope_factor * c))
    Q = plate * (f_coil * coil_factor)
    return (Q + nu4 * P) / (1.0 + c * nu4)
