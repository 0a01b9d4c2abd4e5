"""Lumped thermal capacitance (model/thermal.py) against closed forms and an ODE solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.model import presets, thermal
from tcp_muscle.model.parameters import rope_envelope_radius

PRESETS = [presets.paper_3x3, presets.fem_single_fiber, presets.monofilament]


def _hand_volume(p):
    """Nylon volume by hand: each filament's length is the coil length divided by
    sin(theta_c0) (rope), sin(theta_b0) (bundle in rope) and sin(theta_f0) (filament)."""
    rope = p.coil_length / math.sin(p.coil_angle)
    if p.structure == "monofilament":
        return math.pi * p.filament_radius**2 * rope
    fil = rope / (math.sin(p.bundle_angle) * math.sin(p.filament_angle))
    return p.n_bundles * p.m_filaments * math.pi * p.filament_radius**2 * fil


@pytest.mark.parametrize("make", PRESETS)
def test_heat_capacity_by_hand(make):
    p = make(density=1200.0, specific_heat=1500.0)
    assert thermal.material_volume(p) == pytest.approx(_hand_volume(p), rel=1e-14)
    assert thermal.heat_capacity(p) == pytest.approx(1200.0 * 1500.0 * _hand_volume(p),
                                                     rel=1e-14)


def test_heat_capacity_numbers_paper_3x3():
    """3x3 of r = 0.15 mm at 75/75 deg, coil 20 deg, 100 mm: hand arithmetic."""
    p = presets.paper_3x3()
    s75, s20 = math.sin(75 * math.pi / 180), math.sin(20 * math.pi / 180)
    V = 9 * math.pi * (0.15e-3) ** 2 * 0.1 / (s20 * s75 * s75)
    assert V == pytest.approx(1.9936e-7, rel=1e-4)
    assert thermal.heat_capacity(p) == pytest.approx(1140 * 1700 * V, rel=1e-12)


@pytest.mark.parametrize("make", PRESETS)
def test_conductance_by_hand(make):
    p = make(h_conv=40.0, surface_factor=1.7)
    area = 1.7 * 2 * math.pi * rope_envelope_radius(p) * p.coil_length / math.sin(p.coil_angle)
    assert thermal.surface_area(p) == pytest.approx(area, rel=1e-14)
    assert thermal.conductance(p) == pytest.approx(40.0 * area, rel=1e-14)
    assert thermal.time_constant(p) == pytest.approx(thermal.heat_capacity(p) / (40.0 * area),
                                                     rel=1e-14)


@pytest.mark.parametrize("make", PRESETS)
@pytest.mark.parametrize("power", [0.05, 0.3])
def test_step_response_matches_first_order_solution(make, power):
    """solve_ivp on thermal_rhs (rtol 1e-10) vs T_amb + P/G (1 - exp(-t/tau)), tau = C/G."""
    p = make()
    T_amb = 293.15
    C = p.density * p.specific_heat * _hand_volume(p)
    G = p.h_conv * p.surface_factor * 2 * math.pi * rope_envelope_radius(p) * (
        p.coil_length / math.sin(p.coil_angle))
    tau = C / G
    t_eval = np.linspace(0.0, 5 * tau, 41)
    sol = solve_ivp(lambda t, y: [thermal.thermal_rhs(p, y[0], power, T_amb)], (0, 5 * tau),
                    [T_amb], t_eval=t_eval, rtol=1e-10, atol=1e-10, method="DOP853")
    assert sol.success
    exact = T_amb + power / G * (1 - np.exp(-t_eval / tau))
    np.testing.assert_allclose(sol.y[0], exact, rtol=0, atol=1e-7 * (power / G))
    # steady state and its inverse
    assert thermal.steady_temperature(p, power, T_amb) == pytest.approx(T_amb + power / G,
                                                                        rel=1e-14)
    assert thermal.power_for_temperature(p, T_amb + power / G, T_amb) == pytest.approx(
        power, rel=1e-12)


def test_rhs_zero_at_steady_state_and_heat_loss_sign():
    p = presets.paper_3x3()
    Ts = thermal.steady_temperature(p, 0.2, 300.0)
    assert abs(thermal.thermal_rhs(p, Ts, 0.2, 300.0)) < 1e-12
    assert thermal.heat_loss(p, 310.0, 300.0) > 0
    arr = thermal.heat_loss(p, np.array([290.0, 300.0, 310.0]), 300.0)
    np.testing.assert_allclose(arr, thermal.conductance(p) * np.array([-10.0, 0.0, 10.0]),
                               rtol=1e-14)
