"""Thermal model of the muscle (not in the paper): heat capacity, heat loss and the thermal ODE.

Options (``Params`` fields, docs/model.md section "Thermal model"):

* ``thermal_nodes = "one"``: one lumped capacitance C dT/dt = P_heat - Q(T, T_amb);
  ``"two"``: a core node (heated, carries the mechanics) and a surface node (loses heat),
  C_c dT_c/dt = P_heat - G_i (T_c - T_s),  C_s dT_s/dt = G_i (T_c - T_s) - Q(T_s, T_amb),
  C_c = core_fraction C, C_s = (1 - core_fraction) C, G_i = ``internal_conductance``.
  The state vector is x = [T] or [T_core, T_surface] [K].
* ``heat_loss_model = "linear"``: Q = h A_s (T_s - T_amb), h = ``h_conv``;
  ``"natural"``: Q = f_c h_nat(T_s, T_amb) A_s (T_s - T_amb) + eps sigma A_s (T_s^4 - T_amb^4),
  h_nat from a natural-convection correlation for a cylinder in air (:mod:`.convection`),
  f_c = ``convection_factor``, eps = ``emissivity``.

C = rho c_p V from the filament volume; A_s is the rope envelope surface times
``surface_factor``. Joule heating power P_heat [W] is the input. The ODE right-hand sides and the
heat loss are plain arithmetic: they evaluate on floats, NumPy arrays and CasADi symbols. The
steady-state inverses of the ``natural`` option are root solves (floats and arrays only).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import brentq

from .convection import (
    blended_natural_convection,
    film_resistance_weight,
    natural_convection_coefficient,
    nusselt_horizontal,
)
from .helix import coil_self_view_factor
from .parameters import Params, rope_envelope_radius
from .values import Value

#: Stefan-Boltzmann constant [W/(m^2 K^4)] (CODATA 2018, exact)
STEFAN_BOLTZMANN = 5.670374419e-8
#: temperature scale [K] of the smooth magnitude sqrt(dT^2 + DT_SMOOTH^2) that enters the
#: correlation's Rayleigh number: |dT|^(1/6..1/4) has an infinite slope at dT = 0, the smooth
#: magnitude a finite one; it changes h by < 1e-6 relative for |dT| > 100 DT_SMOOTH
DT_SMOOTH = 0.1
#: temperature rise [K] over ``T_ref`` of the default operating point at which the temperature-
#: dependent options report one conductance and time constant (120 degC over 25 degC)
OPERATING_RISE = 95.0


def material_volume(p: Params) -> float:
    """Volume of nylon in the muscle [m^3].

    Filaments are longer than the rope by 1/(sin theta_f0 sin theta_b0); the rope is longer
    than the coil by 1/sin theta_c0.
    """
    rope_length = p.coil_length / math.sin(p.coil_angle)
    area = math.pi * p.filament_radius**2
    if p.structure == "hierarchical":
        area *= p.n_bundles * p.m_filaments / (math.sin(p.filament_angle)
                                               * math.sin(p.bundle_angle))
    return area * rope_length


def heat_capacity(p: Params) -> float:
    """Total heat capacity C = rho c_p V [J/K] (the sum of :func:`node_capacities`)."""
    return p.density * p.specific_heat * material_volume(p)


def n_states(p: Params) -> int:
    """Number of thermal states: 1 (``thermal_nodes = "one"``) or 2 (core, surface)."""
    return 2 if p.thermal_nodes == "two" else 1


def node_capacities(p: Params) -> tuple[Any, ...]:
    """Heat capacities of the nodes [J/K]: (C,) or (core_fraction C, (1 - core_fraction) C)."""
    C = heat_capacity(p)
    if n_states(p) == 1:
        return (C,)
    return (p.core_fraction * C, (1.0 - p.core_fraction) * C)


def initial_state(p: Params, temperature: Value) -> list[Value]:
    """The state with every node at ``temperature`` [K]."""
    return [temperature] * n_states(p)


def surface_area(p: Params) -> float:
    """Convective surface A_s = surface_factor * 2 pi a * rope length [m^2]."""
    rope_length = p.coil_length / math.sin(p.coil_angle)
    return p.surface_factor * 2.0 * math.pi * rope_envelope_radius(p) * rope_length


def surface_conductance(p: Params) -> Value:
    """Surface-to-ambient conductance h_conv A_s [W/K] of the ``linear`` heat loss."""
    return p.h_conv * surface_area(p)


# ---------------------------------------------------------------------------------------------
# heat loss
# ---------------------------------------------------------------------------------------------


def coil_outer_diameter(p: Params) -> float:
    """Outer diameter D_o = 2 (R_c0 + a) [m] of the coil's envelope cylinder (fabricated)."""
    return 2.0 * (p.coil_radius + rope_envelope_radius(p))


def coil_envelope_area(p: Params) -> float:
    """Lateral surface of the coil's envelope cylinder, surface_factor * pi D_o L_c0 [m^2]
    (the ends left out: L_c0 >> D_o)."""
    return p.surface_factor * math.pi * coil_outer_diameter(p) * p.coil_length


def turn_gap(p: Params) -> float:
    """Clear gap s = pitch - 2a [m] between adjacent turns along the coil axis, at
    fabrication (pitch 2 pi R_c0 tan theta_c0); 0 for touching turns."""
    pitch = 2.0 * math.pi * p.coil_radius * math.tan(p.coil_angle)
    return max(pitch - 2.0 * rope_envelope_radius(p), 0.0)


def coil_weight(p: Params, surface_temperature: Value, ambient: Value) -> Value:
    """Weight w [1] of the coil envelope in the ``blended`` natural convection:
    :func:`.convection.film_resistance_weight`, w = rho^4 / (rho^4 + rho_s^4) with
    rho = 2 / Nu_D the conduction resistance of the rope's Langmuir film (the
    horizontal-cylinder Nusselt number on D = 2a: each turn's own boundary layer) and
    rho_s = ln(1 + s / a) that of a film filling the gap s = :func:`turn_gap`. w -> 0 for
    turns far apart (each turn loses heat as a rope), w -> 1 where the films of adjacent turns
    merge (the coil loses heat as a cylinder of its outer diameter, Langmuir's coiled-filament
    effect); w = 1/2 where the film's thickness equals the gap, w = 1 for touching turns.
    Smooth in the temperatures."""
    dT = surface_temperature - ambient
    magnitude = (dT * dT + DT_SMOOTH**2)**0.5
    film = 0.5 * (surface_temperature + ambient)
    d = 2.0 * rope_envelope_radius(p)
    return film_resistance_weight(nusselt_horizontal(magnitude, film, d), d, turn_gap(p))


def convection_coefficient(p: Params, surface_temperature: Value, ambient: Value) -> Value:
    """Convection coefficient [W/(m^2 K)] on the rope surface A_s: ``h_conv`` (linear), or
    ``convection_factor`` times the natural convection of ``convection_geometry`` referred to
    A_s, h_eff = Q_conv / (A_s (T_s - T_amb)) (natural; :func:`_natural_convection_loss`)."""
    if p.heat_loss_model == "linear":
        return p.h_conv
    return _convective_conductance(p, surface_temperature, ambient,
                                   p.convection_factor / surface_area(p))


def _natural_convection(p: Params, surface_temperature: Value, ambient: Value,
                        factor: Value, body: str = "rope") -> Value:
    """The correlation's h at (T_s, T_amb) for ``body`` ``"rope"`` (diameter 2a) or
    ``"coil"`` (diameter D_o), length L_c0 (vertical), times ``factor`` (multiplied in before
    the correlation's last factor: :func:`.convection.natural_convection_coefficient`)."""
    dT = surface_temperature - ambient
    magnitude = (dT * dT + DT_SMOOTH**2)**0.5
    film = 0.5 * (surface_temperature + ambient)
    d = 2.0 * rope_envelope_radius(p) if body == "rope" else coil_outer_diameter(p)
    return natural_convection_coefficient(magnitude, film, d, p.coil_length, p.orientation,
                                          factor)


def _convective_conductance(p: Params, surface_temperature: Value, ambient: Value,
                            factor: Value) -> Value:
    """``factor`` times the convective conductance [W/K] of ``convection_geometry``:
    h_rope A_s (``rope``), h_coil A_coil (``coil``) or (1 - w) h_rope A_s + w h_coil A_coil
    (``blended``, w = :func:`coil_weight`)."""
    geometry = p.convection_geometry
    if geometry == "rope":
        return _natural_convection(p, surface_temperature, ambient, surface_area(p) * factor)
    if geometry == "coil":
        return _natural_convection(p, surface_temperature, ambient,
                                   coil_envelope_area(p) * factor, "coil")
    dT = surface_temperature - ambient
    magnitude = (dT * dT + DT_SMOOTH**2)**0.5
    film = 0.5 * (surface_temperature + ambient)
    return blended_natural_convection(magnitude, film, 2.0 * rope_envelope_radius(p),
                                      coil_outer_diameter(p), p.coil_length, p.orientation,
                                      turn_gap(p), surface_area(p) * factor,
                                      coil_envelope_area(p) * factor)


def _natural_convection_loss(p: Params, surface_temperature: Value, ambient: Value,
                             scale: Value = 1.0) -> Value:
    """Convective part f_c G_conv (T_s - T_amb) [W] of the natural heat loss, times ``scale``
    (G_conv of :func:`_convective_conductance`)."""
    return _convective_conductance(p, surface_temperature, ambient, p.convection_factor * (
        (surface_temperature - ambient) * scale))


def self_view_factor(p: Params) -> float:
    """Self view factor F_ss [1] of the rope surface: 0 for ``radiation_view = "none"``, else
    that of the fabricated helix (:func:`.helix.coil_self_view_factor` at spring index
    R_c0 / a and pitch / a = 2 pi R_c0 tan theta_c0 / a)."""
    if p.radiation_view == "none":
        return 0.0
    a = rope_envelope_radius(p)
    return coil_self_view_factor(p.coil_radius / a,
                                 2.0 * math.pi * p.coil_radius * math.tan(p.coil_angle) / a)


def effective_emissivity(p: Params) -> Value:
    """eps_eff = 1 / ((1 - eps)/eps + 1/(1 - F_ss)) = eps (1 - F_ss) / (1 - F_ss + eps F_ss)
    [1]: the grey, diffuse, isothermal rope surface (emissivity eps, self view factor F_ss
    of :func:`self_view_factor`) exchanging with black surroundings (the two-surface enclosure:
    surface resistance (1 - eps)/(eps A) in series with the space resistance 1/(A (1 - F_ss)))."""
    F = self_view_factor(p)
    if F == 0.0:
        return p.emissivity
    return p.emissivity * (1.0 - F) / (1.0 - F + p.emissivity * F)


def radiation_loss(p: Params, surface_temperature: Value, ambient: Value) -> Value:
    """Radiation to surroundings at ``ambient``: eps_eff sigma A_s (T_s^4 - T_amb^4) [W]
    (:func:`effective_emissivity`: eps itself for ``radiation_view = "none"``).

    The difference of fourth powers is evaluated factored, (T_s - T_a)(T_s + T_a)(T_s^2 +
    T_a^2): zero exactly at T_s = T_a and of the sign of T_s - T_a whatever the evaluation of
    the powers (NumPy's x**4 on arrays and Python's on floats differ by an ulp)."""
    Ts, Ta = surface_temperature, ambient
    return effective_emissivity(p) * STEFAN_BOLTZMANN * surface_area(p) * (
        (Ts - Ta) * (Ts + Ta) * (Ts * Ts + Ta * Ta))


def heat_loss(p: Params, temperature: Value, ambient: Value) -> Value:
    """Heat loss Q [W] from the surface at ``temperature`` [K] (the surface node for two
    nodes) to ``ambient`` [K]: h A_s (T - T_amb) (linear) or convection plus radiation
    (natural)."""
    if p.heat_loss_model == "linear":
        return surface_conductance(p) * (np.asarray(temperature) - ambient) if isinstance(
            temperature, np.ndarray) else surface_conductance(p) * (temperature - ambient)
    if isinstance(temperature, (list, tuple)):
        temperature = np.asarray(temperature, dtype=float)
    return (_natural_convection_loss(p, temperature, ambient)
            + radiation_loss(p, temperature, ambient))


# ---------------------------------------------------------------------------------------------
# internal conductance of a porous rope
# ---------------------------------------------------------------------------------------------

#: thermal conductivity of nylon 6,6 [W/(m K)] (0.24-0.26 in polymer handbooks)
NYLON_CONDUCTIVITY = 0.25
#: first nonzero root of J_1: the slowest radial mode of a cylinder with an insulated
#: surface decays as exp(-J1_ROOT^2 alpha t / a^2)
J1_ROOT = 3.8317059702075125


def fill_fraction(p: Params) -> float:
    """Share phi [1] of the rope envelope pi a^2 l filled by nylon: the filament volume
    (:func:`material_volume`) over the envelope volume; 1 for a monofilament, about 0.45 for
    ``paper_3x3``."""
    rope_length = p.coil_length / math.sin(p.coil_angle)
    return material_volume(p) / (math.pi * rope_envelope_radius(p)**2 * rope_length)


def porous_conductivity(p: Params, fibre_conductivity: float = NYLON_CONDUCTIVITY,
                        temperature: float | None = None) -> float:
    """Effective transverse conductivity [W/(m K)] of the rope: parallel fibres of
    ``fibre_conductivity`` filling :func:`fill_fraction` of the envelope, air between them (at
    ``temperature`` [K], default ``T_ref``), by Rayleigh's formula for a square array of
    cylinders to its first order (equal to Maxwell's and to the Hashin-Shtrikman lower bound
    for fibres in a continuous air phase):
    k = k_a [(1 + phi) k_f + (1 - phi) k_a] / [(1 - phi) k_f + (1 + phi) k_a]
    (Lord Rayleigh, Phil. Mag. 34 (1892) 481-502; reviewed by Progelhof, Throne & Ruetsch,
    Polym. Eng. Sci. 16 (1976) 615-625)."""
    from .convection import air_properties

    phi = fill_fraction(p)
    k_a = float(air_properties(p.T_ref if temperature is None else temperature).conductivity)
    k_f = fibre_conductivity
    return k_a * ((1 + phi) * k_f + (1 - phi) * k_a) / ((1 - phi) * k_f + (1 + phi) * k_a)


def porous_internal_conductance(p: Params, fibre_conductivity: float = NYLON_CONDUCTIVITY,
                                match: str = "mode") -> float:
    """Core-surface conductance G_i [W/K] of a porous rope of length l (conductivity
    :func:`porous_conductivity`, heat capacity :func:`heat_capacity`), for
    ``internal_conductance``.

    ``match = "mode"`` (default): the two-node fast eigenvalue equals the slowest radial mode
    of the distributed cylinder, G_i = f (1 - f) pi j_1^2 k l (f = ``core_fraction``, j_1 =
    :data:`J1_ROOT`: the fast mode (G_i / (f (1 - f) C)) equals j_1^2 k / (rho c phi a^2));
    ``"steady"``: the mean-to-surface conductance of a uniformly heated cylinder,
    G_i = 8 pi k l.
    """
    k = porous_conductivity(p, fibre_conductivity)
    rope_length = p.coil_length / math.sin(p.coil_angle)
    if match == "steady":
        return 8.0 * math.pi * k * rope_length
    if match == "mode":
        f = p.core_fraction
        return f * (1.0 - f) * math.pi * J1_ROOT**2 * k * rope_length
    raise ValueError(f"match = {match!r} is unknown; allowed: 'mode', 'steady'")


# ---------------------------------------------------------------------------------------------
# the ODE
# ---------------------------------------------------------------------------------------------


def thermal_rhs(p: Params, temperature: Value, power: Value, ambient: Value) -> Value:
    """dT/dt [K/s] of the one-node model for heating ``power`` [W] and ``ambient`` [K].

    Works on floats, arrays and CasADi symbols. Two-node parameters raise ``ValueError``
    (use :func:`state_rhs`).
    """
    if n_states(p) != 1:
        raise ValueError("thermal_rhs is the one-node ODE; parameter 'thermal_nodes' = "
                         f"{p.thermal_nodes!r}: use thermal.state_rhs")
    if p.heat_loss_model == "linear":
        return (power - conductance(p) * (temperature - ambient)) / heat_capacity(p)
    return _natural_loss_rate(p, power, temperature, ambient, heat_capacity(p))


def state_rhs(p: Params, x: Any, power: Value, ambient: Value) -> list[Value]:
    """dx/dt [K/s] for the state x = [T] or [T_core, T_surface] (module docstring).

    ``x`` is any indexable of :data:`Value` (list, array, CasADi vector); returns a list.
    """
    if n_states(p) == 1:
        return [thermal_rhs(p, x[0], power, ambient)]
    C_core, C_surface = node_capacities(p)
    q = p.internal_conductance * (x[0] - x[1])
    if p.heater_node == "surface":   # the heater on the surface: the core is heated through it
        if p.heat_loss_model == "linear":
            return [-q / C_core, (power + q - heat_loss(p, x[1], ambient)) / C_surface]
        return [-q / C_core, _natural_loss_rate(p, power + q, x[1], ambient, C_surface)]
    if p.heat_loss_model == "linear":
        return [(power - q) / C_core, (q - heat_loss(p, x[1], ambient)) / C_surface]
    return [(power - q) / C_core, _natural_loss_rate(p, q, x[1], ambient, C_surface)]


def _natural_loss_rate(p: Params, heat_in: Value, temperature: Value, ambient: Value,
                       capacity: Value) -> Value:
    """(heat_in - Q) / C [K/s] of the natural heat loss at the (surface) ``temperature``,
    evaluated as (heat_in - Q_rad) / C - Q_conv / C with the 1/C multiplied into the
    correlation's early factors (the correlation is the long path of the heat loss)."""
    return ((heat_in - radiation_loss(p, temperature, ambient)) / capacity
            - _natural_convection_loss(p, temperature, ambient, 1.0 / capacity))


# ---------------------------------------------------------------------------------------------
# steady state, conductances, time constants
# ---------------------------------------------------------------------------------------------


def _series(a: Value, b: Value) -> Value:
    return a * b / (a + b)


def _complex_step(f: Callable[[Any], Any], x: Any) -> Any:
    """df/dx by the complex step (exact to rounding for the analytic formulas here)."""
    h = 1e-30
    return np.imag(f(np.asarray(x, dtype=complex) + 1j * h)) / h


def _loss_slope(p: Params, surface_temperature: Any, ambient: Any) -> Any:
    """dQ/dT_s [W/K] at a surface temperature (numeric)."""
    if p.heat_loss_model == "linear":
        return surface_conductance(p)
    return _complex_step(lambda T: heat_loss(p, T, ambient), surface_temperature)


def _scalar_or_array(f: Callable[..., float], *args: Any) -> Any:
    arrs = [np.asarray(a, dtype=float) for a in args]
    if all(a.ndim == 0 for a in arrs):
        return f(*(float(a) for a in arrs))
    return np.vectorize(f, otypes=[float])(*arrs)


def _surface_for_loss(p: Params, power: float, ambient: float) -> float:
    """T_s with Q(T_s, T_amb) = power (Q increases strictly with T_s)."""
    if power == 0.0:
        return ambient
    step = 1.0 if power > 0 else -1.0
    other = ambient
    for _ in range(200):
        other = ambient + step
        if other <= 1.0:
            other = 1.0
        if (heat_loss(p, other, ambient) - power) * step >= 0.0 or other == 1.0:
            break
        step *= 2.0
    lo, hi = sorted((ambient, other))
    if (heat_loss(p, lo, ambient) - power) * (heat_loss(p, hi, ambient) - power) > 0.0:
        raise ValueError(f"no steady surface temperature for P_heat = {power!r} W at T_amb = "
                         f"{ambient!r} K; allowed: a heat loss reachable above 1 K")
    return brentq(lambda T: heat_loss(p, T, ambient) - power, lo, hi, xtol=1e-12,
                  rtol=4 * np.finfo(float).eps)


def _surface_for_core(p: Params, core: float, ambient: float) -> float:
    """T_s with G_i (T_c - T_s) = Q(T_s, T_amb) (two nodes, steady)."""
    if core == ambient:
        return ambient
    lo, hi = sorted((ambient, core))
    return brentq(lambda T: p.internal_conductance * (core - T) - heat_loss(p, T, ambient),
                  lo, hi, xtol=1e-12, rtol=4 * np.finfo(float).eps)


def steady_state(p: Params, power: Value, ambient: Value) -> tuple[Value, ...]:
    """Steady node temperatures [K] for constant ``power`` [W] and ``ambient`` [K]:
    (T,) or (T_core, T_surface). Closed form for linear (any Value), a root solve for
    natural (floats and arrays)."""
    if p.heat_loss_model == "linear":
        T_s = ambient + power / surface_conductance(p)
    else:
        T_s = _scalar_or_array(lambda P, Ta: _surface_for_loss(p, P, Ta), power, ambient)
    if n_states(p) == 1:
        return (T_s,)
    if p.heater_node == "surface":   # no heat flows through the core in steady state
        return (T_s, T_s)
    return (T_s + power / p.internal_conductance, T_s)


def steady_temperature(p: Params, power: Value, ambient: Value) -> Value:
    """Steady-state (core) temperature [K]; linear one node: T_amb + P / (h A_s)."""
    if n_states(p) == 1 and p.heat_loss_model == "linear":
        return ambient + power / conductance(p)
    return steady_state(p, power, ambient)[0]


def power_for_temperature(p: Params, temperature: Value, ambient: Value) -> Value:
    """Heating power [W] holding the core at ``temperature`` [K] in steady state."""
    if n_states(p) == 1:
        if p.heat_loss_model == "linear":
            return conductance(p) * (temperature - ambient)
        return heat_loss(p, temperature, ambient)
    if p.heat_loss_model == "linear":
        return conductance(p) * (temperature - ambient)
    if p.heater_node == "surface":
        return heat_loss(p, temperature, ambient)
    T_s = _scalar_or_array(lambda T, Ta: _surface_for_core(p, T, Ta), temperature, ambient)
    return heat_loss(p, T_s, ambient)


def _operating_point(p: Params, temperature: Any, ambient: Any) -> tuple[Any, Any]:
    Ta = p.T_ref if ambient is None else ambient
    T = Ta + OPERATING_RISE if temperature is None else temperature
    return T, Ta


def conductance(p: Params, temperature: Value | None = None,
                ambient: Value | None = None) -> Value:
    """Core-to-ambient steady conductance P / (T_core - T_amb) [W/K].

    Linear one node (or two nodes heated at the surface): h A_s; linear two nodes heated in
    the core: h A_s G_i / (h A_s + G_i) (series); both
    independent of the operating point (any Value). Natural: the secant at core temperature
    ``temperature`` over ``ambient`` (default ``T_ref + OPERATING_RISE`` over ``T_ref``;
    numeric). The tangent is :func:`conductance_at`.
    """
    if p.heat_loss_model == "linear":
        if n_states(p) == 1 or p.heater_node == "surface":
            return p.h_conv * surface_area(p)
        return _series(surface_conductance(p), p.internal_conductance)
    T, Ta = _operating_point(p, temperature, ambient)
    if np.any(np.asarray(T) == np.asarray(Ta)):
        return conductance_at(p, T, Ta)
    return power_for_temperature(p, T, Ta) / (np.asarray(T) - Ta)


def conductance_at(p: Params, temperature: Value, ambient: Value) -> Value:
    """Tangent conductance d P_steady / d T_core [W/K] at core ``temperature`` [K] over
    ``ambient`` [K]: for one node dQ/dT, for two nodes dQ/dT_s in series with G_i at the
    steady surface temperature. Equal to :func:`conductance` for linear (numeric for
    natural)."""
    if p.heat_loss_model == "linear":
        return conductance(p)
    if n_states(p) == 1 or p.heater_node == "surface":
        return _loss_slope(p, temperature, ambient)
    T_s = _scalar_or_array(lambda T, Ta: _surface_for_core(p, T, Ta), temperature, ambient)
    return _series(_loss_slope(p, T_s, ambient), p.internal_conductance)


def time_constants(p: Params, temperature: Value | None = None,
                   ambient: Value | None = None) -> tuple[Value, ...]:
    """Time constants [s] of the thermal ODE linearised at a steady state, slowest first.

    One node: C / G; two nodes: -1/lambda of the eigenvalues of
    [[-G_i/C_c, G_i/C_c], [G_i/C_s, -(G_i + G_s)/C_s]], G_s the surface loss slope. Linear:
    independent of the operating point (any Value); natural: at core ``temperature`` over
    ``ambient`` (default ``T_ref + OPERATING_RISE`` over ``T_ref``; numeric).
    """
    if p.heat_loss_model == "linear":
        G_s = surface_conductance(p)
    else:
        T, Ta = _operating_point(p, temperature, ambient)
        if n_states(p) == 1:
            return (heat_capacity(p) / conductance_at(p, T, Ta),)
        T_s = T if p.heater_node == "surface" else _scalar_or_array(
            lambda T, Ta: _surface_for_core(p, T, Ta), T, Ta)
        G_s = _loss_slope(p, T_s, Ta)
    if n_states(p) == 1:
        return (heat_capacity(p) / conductance(p),)
    C_c, C_s = node_capacities(p)
    G_i = p.internal_conductance
    trace = -(G_i / C_c + (G_i + G_s) / C_s)
    det = G_i * G_s / (C_c * C_s)
    fast = 0.5 * (trace - (trace * trace - 4.0 * det)**0.5)   # the larger |lambda|
    # the slow eigenvalue is det / fast (no cancellation when G_i >> G_s)
    return (-fast / det, -1.0 / fast)


def time_constant(p: Params, temperature: Value | None = None,
                  ambient: Value | None = None) -> Value:
    """The slow (dominant) thermal time constant [s]; linear one node: C / (h A_s)."""
    if n_states(p) == 1 and p.heat_loss_model == "linear":
        return heat_capacity(p) / conductance(p)
    return time_constants(p, temperature, ambient)[0]


# ---------------------------------------------------------------------------------------------
# one-node partials and the held-input step (the FMU's Model Exchange and Co-Simulation side)
# ---------------------------------------------------------------------------------------------


def heat_loss_partials(p: Params, temperature: float, ambient: float) -> tuple[float, float]:
    """(dQ/dT_s, dQ/dT_amb) [W/K] of :func:`heat_loss` at a point (floats): linear
    (G, -G), natural by the complex step (exact to rounding)."""
    if p.heat_loss_model == "linear":
        G = conductance(p) if n_states(p) == 1 else surface_conductance(p)
        return G, -G
    return (float(_complex_step(lambda T: heat_loss(p, T, ambient), temperature)),
            float(_complex_step(lambda Ta: heat_loss(p, temperature, Ta), ambient)))


def rhs_partials(p: Params, temperature: float, power: float,
                 ambient: float) -> tuple[float, float, float]:
    """(d/dT, d/dP, d/dT_amb) of the one-node :func:`thermal_rhs` [1/s, K/J, 1/s] (floats)."""
    if n_states(p) != 1:
        raise ValueError("rhs_partials is the one-node ODE's; parameter 'thermal_nodes' = "
                         f"{p.thermal_nodes!r}")
    C = heat_capacity(p)
    dT, dTa = heat_loss_partials(p, temperature, ambient)
    return -dT / C, 1.0 / C, -dTa / C


def advance(p: Params, temperature: float, power: float, ambient: float, h: float) -> float:
    """The one-node temperature [K] after ``h`` [s] with power and ambient held: the exact
    exponential for linear, an adaptive integration (rtol 1e-12) for natural."""
    if n_states(p) != 1:
        raise ValueError("advance is the one-node ODE's; parameter 'thermal_nodes' = "
                         f"{p.thermal_nodes!r}")
    if p.heat_loss_model == "linear":
        T_inf = steady_temperature(p, power, ambient)
        return T_inf + (temperature - T_inf) * math.exp(-h / time_constant(p))
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda _t, y: [thermal_rhs(p, y[0], power, ambient)], (0.0, h),
                    [temperature], method="LSODA", rtol=1e-12, atol=1e-10)
    if not sol.success:
        raise ValueError(f"the thermal step of {h!r} s from T = {temperature!r} K did not "
                         f"converge: {sol.message}")
    return float(sol.y[0, -1])

