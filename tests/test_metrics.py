"""Actuation metrics (Eqs. 58-62): literal and consistent forms from independent solves."""

from __future__ import annotations

import math

import pytest

from tcp_muscle.model import actuation_metrics, coil_equilibrium, presets, section_constants
from tcp_muscle.model.coil import surface_strain

T_HOT = 373.15
LOAD = 0.5


@pytest.fixture(params=["paper_3x3", "fem_single_fiber", "monofilament"])
def params(request):
    return presets.get(request.param)


def test_literal_metrics_follow_eqs_58_to_62(params):
    p = params
    m = actuation_metrics(p, T_HOT, LOAD)
    cold = coil_equilibrium(p, p.T_ref, LOAD)
    hot = coil_equilibrium(p, T_HOT, LOAD)
    L0 = p.coil_length
    a = section_constants(p).a
    d0, d1 = cold.length - L0, hot.length - L0                          # Eq. 58
    eps = (d1 - d0) / (L0 * math.sin(p.coil_angle))                     # Eq. 61
    E = LOAD * L0 * math.sin(p.coil_angle) ** 2 / (math.pi * a * a * d0)  # Eq. 62
    assert m.strain_eq61 == pytest.approx(eps, rel=1e-12)
    assert m.stiffness_eq62 == pytest.approx(E, rel=1e-12)
    assert m.stress_eq60 == pytest.approx(E * eps, rel=1e-12)            # Eq. 60
    assert m.energy_eq59 == pytest.approx(E * eps * eps, rel=1e-12)      # Eq. 59
    assert m.strain_eq61 < 0.0      # contraction is negative as printed


def test_consistent_metrics(params):
    p = params
    m = actuation_metrics(p, T_HOT, LOAD)
    c = section_constants(p)
    cold = coil_equilibrium(p, p.T_ref, LOAD)
    hot = coil_equilibrium(p, T_HOT, LOAD)
    assert m.stroke == pytest.approx(cold.length - hot.length, rel=1e-12)
    assert m.actuation_strain == pytest.approx(hot.actuation_strain, rel=1e-10)
    assert m.energy_density == pytest.approx(LOAD * m.stroke / (c.area * c.length_rope))
    # the blocked force holds the cold length at the hot temperature: the isotonic solve at
    # that force returns the cold length (independent path)
    back = coil_equilibrium(p.replace(strain_limit=0.99), T_HOT, m.blocked_force)
    assert back.length == pytest.approx(cold.length, rel=1e-9)
    assert m.actuation_stress == pytest.approx((m.blocked_force - LOAD) / c.area)
    assert m.actuation_stress > 0.0
    # tangent modulus: finite difference of length over load at the cold temperature
    h = 1e-4
    k_fd = 2 * h / (coil_equilibrium(p, p.T_ref, LOAD + h).length
                    - coil_equilibrium(p, p.T_ref, LOAD - h).length)
    assert m.effective_stiffness == pytest.approx(k_fd * cold.length / c.area, rel=1e-6)


def test_blocked_force_beyond_strain_limit_is_reported_not_raised():
    # regression: the reference-length solve used to re-check the strain limit at the
    # blocked force and raise OverloadError although check_strain=False was asked for
    p = presets.paper_3x3(bending="wire_rope")
    m = actuation_metrics(p, 393.15, 0.981)
    assert not m.blocked_within_strain_limit
    assert m.blocked_force > 0.981 and math.isfinite(m.actuation_stress)


def test_within_limit_flag_follows_the_strain_limit():
    """The flag says whether the blocked state (the cold length held at T_hot) stays within
    ``strain_limit``. With a limit of 99 % it does. With the limit just above the surface
    strain of the hot isotonic state it does not: the blocked state is at the same temperature
    and carries many times the load (checked), so its rope is strained further."""
    p = presets.fem_single_fiber()
    m = actuation_metrics(p.replace(strain_limit=0.99), T_HOT, LOAD)
    assert m.blocked_within_strain_limit
    hot = coil_equilibrium(p, T_HOT, LOAD)
    tight = p.replace(strain_limit=1.001 * surface_strain(p, hot))
    m = actuation_metrics(tight, T_HOT, LOAD)
    assert m.blocked_force > 5 * LOAD
    assert not m.blocked_within_strain_limit


@pytest.mark.parametrize("load", [0.0, -1.0, float("nan")])
def test_metrics_need_a_positive_load(load):
    with pytest.raises(ValueError, match="load"):
        actuation_metrics(presets.paper_3x3(), T_HOT, load)
