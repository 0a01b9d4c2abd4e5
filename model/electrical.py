"""Electrical side of Joule heating: the muscle's resistance and the drive conversions.

R(T, c) = R_ref (1 + alpha_R (T - T_ref)) (1 + R_contraction c)

with T the (core) temperature [K], c the contraction (positive when shorter) and the
``Params`` fields ``R_ref`` [Ohm], ``alpha_R`` [1/K], ``R_contraction`` [1]. The linear
temperature law is that of a metallic heater (wire or coating) over a modest range; the
contraction term is the first-order effect of coil turns that touch and short part of a
conductive coating (docs/model.md, section "Electrical drive", for sources and ranges).

All heating is resistive: P = V^2 / R = I^2 R. The formulas are plain arithmetic and work on
floats, NumPy arrays and CasADi symbols; float and array inputs whose resistance is not
positive raise ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .parameters import Params
from .values import Value

#: drive modes of the muscle: the input is the heating power, the voltage or the current
DRIVES = ("power", "voltage", "current")


def _numeric(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating, np.ndarray))


def _check_positive(R: Value, temperature: Value, contraction: Value) -> Value:
    if _numeric(R) and not np.all(np.asarray(R) > 0.0):
        raise ValueError(f"resistance R = {R!r} Ohm at T = {temperature!r} K, contraction = "
                         f"{contraction!r}; allowed: R > 0 (1 + alpha_R (T - T_ref) > 0 and "
                         "1 + R_contraction c > 0)")
    return R


def resistance(p: Params, temperature: Value, contraction: Value = 0.0) -> Value:
    """R(T, c) [Ohm] (module docstring)."""
    R = p.R_ref * (1.0 + p.alpha_R * (temperature - p.T_ref)) * (
        1.0 + p.R_contraction * contraction)
    return _check_positive(R, temperature, contraction)


def resistance_slope(p: Params, contraction: Value = 0.0) -> Value:
    """dR/dT [Ohm/K] at contraction ``contraction`` (independent of T)."""
    return p.R_ref * p.alpha_R * (1.0 + p.R_contraction * contraction)


def power_from_voltage(p: Params, voltage: Value, temperature: Value,
                       contraction: Value = 0.0) -> Value:
    """Joule heating P = V^2 / R(T, c) [W] for terminal voltage ``voltage`` [V]."""
    return voltage * voltage / resistance(p, temperature, contraction)


def power_from_current(p: Params, current: Value, temperature: Value,
                       contraction: Value = 0.0) -> Value:
    """Joule heating P = I^2 R(T, c) [W] for current ``current`` [A]."""
    return current * current * resistance(p, temperature, contraction)


def current_from_voltage(p: Params, voltage: Value, temperature: Value,
                         contraction: Value = 0.0) -> Value:
    """I = V / R(T, c) [A]."""
    return voltage / resistance(p, temperature, contraction)


def voltage_from_current(p: Params, current: Value, temperature: Value,
                         contraction: Value = 0.0) -> Value:
    """V = I R(T, c) [V]."""
    return current * resistance(p, temperature, contraction)


def voltage_for_power(p: Params, power: Value, temperature: Value,
                      contraction: Value = 0.0) -> Value:
    """The voltage V = (P R)^(1/2) [V] that heats with ``power`` [W] (>= 0) at (T, c)."""
    if _numeric(power) and np.any(np.asarray(power) < 0.0):
        raise ValueError(f"power = {power!r} W; allowed: >= 0 (a resistor only heats)")
    return (power * resistance(p, temperature, contraction))**0.5


def current_for_power(p: Params, power: Value, temperature: Value,
                      contraction: Value = 0.0) -> Value:
    """The current I = (P / R)^(1/2) [A] that heats with ``power`` [W] (>= 0) at (T, c)."""
    if _numeric(power) and np.any(np.asarray(power) < 0.0):
        raise ValueError(f"power = {power!r} W; allowed: >= 0 (a resistor only heats)")
    return (power / resistance(p, temperature, contraction))**0.5


def heating_power(p: Params, drive: str, value: Value, temperature: Value,
                  contraction: Value = 0.0) -> Value:
    """P_heat [W] for a drive (``"power"``: ``value`` is P [W]; ``"voltage"``: V [V];
    ``"current"``: I [A])."""
    if drive == "power":
        return value
    if drive == "voltage":
        return power_from_voltage(p, value, temperature, contraction)
    if drive == "current":
        return power_from_current(p, value, temperature, contraction)
    raise ValueError(f"drive = {drive!r} is unknown; allowed: {', '.join(DRIVES)}")


def temperature_from_resistance(p: Params, resistance_value: Value,
                                contraction: Value = 0.0) -> Value:
    """The temperature [K] at which the muscle has resistance ``resistance_value`` [Ohm] at
    contraction ``contraction``: the inverse of :func:`resistance`. Needs alpha_R != 0."""
    if p.alpha_R == 0.0:
        raise ValueError("parameter 'alpha_R' = 0.0 makes the resistance independent of "
                         "temperature; allowed for temperature_from_resistance: alpha_R != 0")
    R0 = p.R_ref * (1.0 + p.R_contraction * contraction)
    return p.T_ref + (resistance_value / R0 - 1.0) / p.alpha_R


# ---------------------------------------------------------------------------------------------
# current drive: the steady state and its limits
# ---------------------------------------------------------------------------------------------


def critical_current(p: Params, ambient: float | None = None, contraction: float = 0.0) -> float:
    """The current [A] above which a current drive has no steady state (thermal runaway).

    With the ``linear`` heat loss (conductance G = :func:`thermal.conductance`) the steady
    state I^2 R_0 (1 + alpha_R (T - T_ref)) = G (T - T_amb), R_0 = R_ref (1 + R_contraction c),
    exists for I^2 R_0 alpha_R < G only: I_crit = (G / (R_0 alpha_R))^(1/2); ``inf`` for
    alpha_R <= 0 (the heating falls as the muscle warms). With the ``natural`` heat loss the
    loss grows faster than the resistance (radiation as T^4): ``inf``, the limit is
    :func:`safe_current`. ``ambient`` is unused by the linear law (kept for symmetry).
    """
    from . import thermal

    del ambient
    if p.heat_loss_model != "linear" or p.alpha_R <= 0.0:
        return float("inf")
    R0 = p.R_ref * (1.0 + p.R_contraction * contraction)
    return float((float(thermal.conductance(p)) / (R0 * p.alpha_R))**0.5)


def steady_current(p: Params, temperature: float, ambient: float | None = None,
                   contraction: float = 0.0) -> float:
    """The constant current [A] whose steady state has the (core) temperature
    ``temperature`` [K] over ``ambient`` [K] (default ``T_ref``):
    (P_steady(T) / R(T, c))^(1/2), P_steady of :func:`thermal.power_for_temperature`."""
    from . import thermal

    Ta = p.T_ref if ambient is None else float(ambient)
    if temperature <= Ta:
        return 0.0
    P = float(thermal.power_for_temperature(p, float(temperature), Ta))
    return float((P / float(resistance(p, float(temperature), contraction)))**0.5)


def safe_current(p: Params, ambient: float | None = None, temperature_limit: float | None = None,
                 contraction: float = 0.0) -> float:
    """The largest constant current [A] whose steady state stays at or below
    ``temperature_limit`` [K] (default the material law's upper limit, 453.15 K): the current
    of :func:`steady_current` there, the steady temperature rising with the current up to it
    (with the linear heat loss it stays below :func:`critical_current`, which it approaches
    as the limit grows)."""
    from .parameters import MATERIAL_T_RANGE

    T_lim = MATERIAL_T_RANGE[1] if temperature_limit is None else float(temperature_limit)
    Ta = p.T_ref if ambient is None else float(ambient)
    if not T_lim > Ta:
        raise ValueError(f"temperature_limit = {T_lim!r} K; allowed: above the ambient "
                         f"{Ta!r} K")
    return steady_current(p, T_lim, Ta, contraction)
