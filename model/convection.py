"""Natural convection from a cylinder in still air: air properties and Nusselt correlations.

Every function is plain arithmetic and powers of positive quantities, so it evaluates on
floats, elementwise on NumPy arrays and on CasADi SX/MX symbols alike (no branches, no
``numpy`` functions). The code evaluates each formula in an exactly equal form with few general
powers (square roots where the exponent allows, one power for the Churchill-Chu Rayleigh term),
because CasADi compiles it into the native FMU's C; the docstrings give the formulas as
published.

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


class AirProperties(NamedTuple):
    """Air at one temperature (each field a :data:`Value`)."""

    conductivity: Value  #: k [W/(m K)]
    kinematic_viscosity: Value  #: nu [m^2/s]
    prandtl: Value  #: Pr [1]


def air_properties(temperature: Value) -> AirProperties:
    """Properties of air at ``temperature`` [K] and atmospheric pressure (module docstring)."""
    t = temperature / SUTHERLAND_T0
    t_15 = t * t**0.5   # t^1.5 with a square root (cheaper than a general power in C)
    mu = MU_0 * t_15 * (SUTHERLAND_T0 + S_MU) / (temperature + S_MU)
    k = K_0 * t_15 * (SUTHERLAND_T0 + S_K) / (temperature + S_K)
    rho = PRESSURE / (R_AIR * temperature)
    return AirProperties(k, mu / rho, mu * CP_AIR / k)


def grashof(temperature_difference: Value, film_temperature: Value, length: Value) -> Value:
    """Gr = g beta |dT| L^3 / nu^2 [1], beta = 1/T_f; ``temperature_difference`` must be > 0
    (pass a magnitude)."""
    nu = air_properties(film_temperature).kinematic_viscosity
    return GRAVITY * temperature_difference * length**3 / (film_temperature * nu**2)


def _power_9_16(x: Value) -> Value:
    """x^(9/16) = x^(1/2) x^(1/16) [1] of x > 0, by square roots only (exact algebra; a square
    root is one machine instruction where a general power is a library call)."""
    root = x**0.5
    return root * ((root**0.5)**0.5)**0.5


def _ninth(x: Value) -> Value:
    """x^9 by multiplications."""
    x2 = x * x
    x4 = x2 * x2
    return x4 * x4 * x


def _rayleigh_term(rayleigh: Value, prandtl: Value, c: float) -> Value:
    """Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27) [1] of the Churchill-Chu correlations, evaluated
    as the exactly equal (Ra^9 / [1 + (c/Pr)^(9/16)]^16)^(1/54) (1/6 = 9/54, 8/27 = 16/54): one
    general power instead of two (finite in double precision for 1e-34 < Ra < 1e34)."""
    denominator = (1.0 + _power_9_16(c / prandtl))**2   # [.]^2, squared three more times
    denominator = denominator * denominator
    denominator = denominator * denominator
    return (_ninth(rayleigh) / (denominator * denominator))**(1.0 / 54.0)


def nusselt_horizontal_cylinder(rayleigh: Value, prandtl: Value) -> Value:
    """Churchill & Chu (1975) for a long horizontal cylinder, on the diameter:
    Nu_D = {0.60 + 0.387 Ra_D^(1/6) / [1 + (0.559/Pr)^(9/16)]^(8/27)}^2, Ra_D <= 1e12."""
    return (0.60 + 0.387 * _rayleigh_term(rayleigh, prandtl, 0.559))**2


def nusselt_vertical_plate(rayleigh: Value, prandtl: Value) -> Value:
    """Churchill & Chu (1975) for a vertical plate, on the height (laminar and turbulent):
    Nu_L = {0.825 + 0.387 Ra_L^(1/6) / [1 + (0.492/Pr)^(9/16)]^(8/27)}^2."""
    return (0.825 + 0.387 * _rayleigh_term(rayleigh, prandtl, 0.492))**2


def thin_cylinder_factor(grashof_length: Value, length_over_diameter: Value,
                         prandtl: float = PR_AIR) -> Value:
    """Curvature correction Nu_cylinder / Nu_plate of a vertical slender cylinder
    (Popiel, Wojtkowiak & Bober 2007): 1 + B xi^C, xi = 32^0.5 Gr_L^-0.25 L/D,
    B = 0.0571322 + 0.20305 Pr^-0.43, C = 0.9165 - 0.0043 Pr^0.5 + 0.01333 ln Pr
    + 0.0004809 / Pr (``prandtl`` a float)."""
    B = 0.0571322 + 0.20305 * prandtl**-0.43
    C = 0.9165 - 0.0043 * prandtl**0.5 + 0.01333 * math.log(prandtl) + 0.0004809 / prandtl
    # Gr^-0.25 as 1 / sqrt(sqrt(Gr)) (exact algebra, square roots only)
    xi = 32.0**0.5 * length_over_diameter / (grashof_length**0.5)**0.5
    return 1.0 + B * xi**C


def natural_convection_coefficient(temperature_difference: Value, film_temperature: Value,
                                   diameter: float, length: float, orientation: str) -> Value:
    """Mean natural-convection coefficient h [W/(m^2 K)] of an isothermal cylinder in air.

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
    air = air_properties(film_temperature)
    if orientation == "horizontal":
        Ra = grashof(temperature_difference, film_temperature, diameter) * air.prandtl
        return nusselt_horizontal_cylinder(Ra, air.prandtl) * air.conductivity / diameter
    if orientation == "vertical":
        Gr = grashof(temperature_difference, film_temperature, length)
        Nu = nusselt_vertical_plate(Gr * air.prandtl, air.prandtl) * thin_cylinder_factor(
            Gr, length / diameter)
        return Nu * air.conductivity / length
    raise ValueError(f"orientation = {orientation!r} is unknown; allowed: 'vertical', "
                     "'horizontal'")
