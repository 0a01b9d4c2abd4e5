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

from .convection import natural_convection_coefficient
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


def convection_coefficient(p: Params, surface_temperature: Value, ambient: Value) -> Value:
    """Convection coefficient [W/(m^2 K)]: ``h_conv`` (linear), or ``convection_factor`` times
    the natural-convection correlation at the film temperature (natural; the cylinder is the
    rope, diameter 2a, and for a vertical muscle its height is the coil length)."""
    if p.heat_loss_model == "linear":
        return p.h_conv
    return _natural_convection(p, surface_temperature, ambient, p.convection_factor)


def _natural_convection(p: Params, surface_temperature: Value, ambient: Value,
                        factor: Value) -> Value:
    """The correlation's h at (T_s, T_amb) times ``factor`` (multiplied in before the
    correlation's last factor: :func:`.convection.natural_convection_coefficient`)."""
    dT = surface_temperature - ambient
    magnitude = (dT * dT + DT_SMOOTH**2)**0.5
    film = 0.5 * (surface_temperature + ambient)
    return natural_convection_coefficient(magnitude, film, 2.0 * rope_envelope_radius(p),
                                          p.coil_length, p.orientation, factor)


def _natural_convection_loss(p: Params, surface_temperature: Value, ambient: Value,
                             scale: Value = 1.0) -> Value:
    """Convective part f_c h A_s (T_s - T_amb) [W] of the natural heat loss, times ``scale``."""
    return _natural_convection(p, surface_temperature, ambient, p.convection_factor * (
        surface_area(p) * (surface_temperature - ambient)) * scale)


def radiation_loss(p: Params, surface_temperature: Value, ambient: Value) -> Value:
    """Radiation to surroundings at ``ambient``: eps sigma A_s (T_s^4 - T_amb^4) [W] (a grey
    body small against its surroundings)."""
    return p.emissivity * STEFAN_BOLTZMANN * surface_area(p) * (
        surface_temperature**4 - ambient**4)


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
    T_s = _scalar_or_array(lambda T, Ta: _surface_for_core(p, T, Ta), temperature, ambient)
    return heat_loss(p, T_s, ambient)


def _operating_point(p: Params, temperature: Any, ambient: Any) -> tuple[Any, Any]:
    Ta = p.T_ref if ambient is None else ambient
    T = Ta + OPERATING_RISE if temperature is None else temperature
    return T, Ta


def conductance(p: Params, temperature: Value | None = None,
                ambient: Value | None = None) -> Value:
    """Core-to-ambient steady conductance P / (T_core - T_amb) [W/K].

    Linear one node: h A_s; linear two nodes: h A_s G_i / (h A_s + G_i) (series); both
    independent of the operating point (any Value). Natural: the secant at core temperature
    ``temperature`` over ``ambient`` (default ``T_ref + OPERATING_RISE`` over ``T_ref``;
    numeric). The tangent is :func:`conductance_at`.
    """
    if p.heat_loss_model == "linear":
        if n_states(p) == 1:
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
    if n_states(p) == 1:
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
        T_s = _scalar_or_array(lambda T, Ta: _surface_for_core(p, T, Ta), T, Ta)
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

