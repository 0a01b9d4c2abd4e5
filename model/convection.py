"""Natural convection from a cylinder in still air: air properties and Nusselt correlations.

Every function is plain arithmetic, square roots, exponentials and logarithms of positive
quantities, so it evaluates on floats, complex numbers (the complex-step derivative),
elementwise on NumPy arrays and on CasADi SX/MX symbols alike (no branches). The code evaluates
each formula in an exactly equal form that is short in time, because CasADi compiles it into
the native FMU's C, where the heat loss sits on the critical path of every model call: the
Sutherland t^1.5 cancels from Pr and Gr, which are rational functions of the film temperature;
the Churchill-Chu Prandtl term (c/Pr)^(9/16) is four square roots (one machine instruction
each); Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27) is one exponential of ln(Ra)/6 - (8/27) ln[.]
(the two logarithms independent, so the processor overlaps them), and the thin-cylinder
xi^C is a constant times exp(-(C/4) ln Gr). The docstrings give the formulas as published;
the tests check the forms against them.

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


def _sixth(x: Value) -> Value:
    """x^6 by three multiplications (CasADi would write an integer power as a library call)."""
    x3 = x * x * x
    return x3 * x3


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


def _prandtl_ratio(temperature: Value, c: float) -> Value:
    """c / Pr [1] at ``temperature`` [K], as one rational function (no Pr in between)."""
    return (c / PRANDTL_SCALE) * (temperature + S_MU) / (temperature + S_K)


def grashof(temperature_difference: Value, film_temperature: Value, length: Value) -> Value:
    """Gr = g beta |dT| L^3 / nu^2 [1], beta = 1/T_f; ``temperature_difference`` must be > 0
    (pass a magnitude). Evaluated as the equal :data:`GRASHOF_SCALE` |dT| L^3
    (T_f + S_mu)^2 / T_f^6 (Sutherland's mu, ideal-gas rho: no root, one division)."""
    s = film_temperature + S_MU
    return (GRASHOF_SCALE * temperature_difference * (length * length * length) * (s * s)
            / _sixth(film_temperature))


def _power_9_16(x: Value) -> Value:
    """x^(9/16) = x^(1/2) x^(1/16) [1] of x > 0, by square roots only (exact algebra; a square
    root is one machine instruction where a general power is a library call)."""
    root = x**0.5
    return root * ((root**0.5)**0.5)**0.5


def _rayleigh_term(rayleigh: Value, prandtl_ratio: Value) -> Value:
    """0.387 Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27) [1] of the Churchill-Chu correlations for
    ``prandtl_ratio`` = c/Pr, evaluated as the equal exp(-(8/27) ln[1 + (c/Pr)^(9/16)]
    + ln(Ra) / 6 + ln 0.387): the Prandtl chain (four square roots, a logarithm) and ln Ra are
    independent and meet in one exponential (finite for every Ra > 0)."""
    prandtl_term = 1.0 + _power_9_16(prandtl_ratio)
    return _exp(_log(prandtl_term) * (-8.0 / 27.0)
                + (_log(rayleigh) * (1.0 / 6.0) + math.log(0.387)))


def _churchill_chu(rayleigh: Value, prandtl_ratio: Value, offset: float) -> Value:
    """{a + 0.387 Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27)}^2 for ``prandtl_ratio`` = c/Pr and
    ``offset`` = a."""
    root = offset + _rayleigh_term(rayleigh, prandtl_ratio)
    return root * root


def nusselt_horizontal_cylinder(rayleigh: Value, prandtl: Value) -> Value:
    """Churchill & Chu (1975) for a long horizontal cylinder, on the diameter:
    Nu_D = {0.60 + 0.387 Ra_D^(1/6) / [1 + (0.559/Pr)^(9/16)]^(8/27)}^2, Ra_D <= 1e12."""
    return _churchill_chu(rayleigh, CYLINDER_C / prandtl, CYLINDER_A)


def nusselt_vertical_plate(rayleigh: Value, prandtl: Value) -> Value:
    """Churchill & Chu (1975) for a vertical plate, on the height (laminar and turbulent):
    Nu_L = {0.825 + 0.387 Ra_L^(1/6) / [1 + (0.492/Pr)^(9/16)]^(8/27)}^2."""
    return _churchill_chu(rayleigh, PLATE_C / prandtl, PLATE_A)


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
    of :func:`thin_cylinder_coefficients` (``prandtl`` a float). Evaluated as the equal
    1 + B (32^0.5 L/D)^C exp(-(C/4) ln Gr_L) (the first power a number for a float L/D)."""
    B, C = thin_cylinder_coefficients(prandtl)
    return 1.0 + B * (32.0**0.5 * length_over_diameter)**C * _exp(
        _log(grashof_length) * (-0.25 * C))


def natural_convection_coefficient(temperature_difference: Value, film_temperature: Value,
                                   diameter: float, length: float, orientation: str) -> Value:
    """Mean natural-convection coefficient h [W/(m^2 K)] of an isothermal cylinder in air.

    h = Nu k / l on the length l of the correlation, Ra = Gr Pr, Pr and Gr at the film
    temperature; c/Pr of the Churchill-Chu Prandtl term is evaluated directly as a rational
    function of T_f (:func:`prandtl_number`).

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
    """
    if orientation not in ("horizontal", "vertical"):
        raise ValueError(f"orientation = {orientation!r} is unknown; allowed: 'vertical', "
                         "'horizontal'")
    air = air_properties(film_temperature)
    if orientation == "horizontal":
        Gr = grashof(temperature_difference, film_temperature, diameter)
        Nu = _churchill_chu(Gr * air.prandtl, _prandtl_ratio(film_temperature, CYLINDER_C),
                            CYLINDER_A)
        return Nu * (air.conductivity * (1.0 / diameter))
    Gr = grashof(temperature_difference, film_temperature, length)
    plate = _churchill_chu(Gr * air.prandtl, _prandtl_ratio(film_temperature, PLATE_C),
                           PLATE_A)
    # the plate Nusselt number last: the factors that do not wait for it are multiplied first
    return plate * (thin_cylinder_factor(Gr, length / diameter)
                    * (air.conductivity * (1.0 / length)))
