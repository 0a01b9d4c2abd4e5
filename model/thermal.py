"""Lumped thermal capacitance of the muscle (not in the paper).

C dT/dt = P_heat - h A_s (T - T_amb), with C = rho c_p V from the filament volume and A_s the
rope envelope surface times ``surface_factor``. Joule heating power is the input.
"""

from __future__ import annotations

import math

import numpy as np

from .parameters import Params, rope_envelope_radius
from .values import Value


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
    """Heat capacity C = rho c_p V [J/K]."""
    return p.density * p.specific_heat * material_volume(p)


def surface_area(p: Params) -> float:
    """Convective surface A_s = surface_factor * 2 pi a * rope length [m^2]."""
    rope_length = p.coil_length / math.sin(p.coil_angle)
    return p.surface_factor * 2.0 * math.pi * rope_envelope_radius(p) * rope_length


def conductance(p: Params) -> float:
    """Heat-loss conductance h A_s [W/K]."""
    return p.h_conv * surface_area(p)


def time_constant(p: Params) -> float:
    """Thermal time constant C / (h A_s) [s]."""
    return heat_capacity(p) / conductance(p)


def heat_loss(p: Params, temperature: Value, ambient: Value) -> Value:
    """Convective heat loss h A_s (T - T_amb) [W]."""
    return conductance(p) * (np.asarray(temperature) - ambient) if isinstance(
        temperature, np.ndarray) else conductance(p) * (temperature - ambient)


def thermal_rhs(p: Params, temperature: Value, power: Value, ambient: Value) -> Value:
    """dT/dt [K/s] of the lumped capacitance for heating ``power`` [W] and ``ambient`` [K].

    Works on floats, arrays and CasADi symbols.
    """
    return (power - conductance(p) * (temperature - ambient)) / heat_capacity(p)


def steady_temperature(p: Params, power: Value, ambient: Value) -> Value:
    """Steady-state temperature T_amb + P / (h A_s) [K]."""
    return ambient + power / conductance(p)


def power_for_temperature(p: Params, temperature: Value, ambient: Value) -> Value:
    """Heating power holding ``temperature`` in steady state [W]."""
    return conductance(p) * (temperature - ambient)
