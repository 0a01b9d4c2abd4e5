"""Regression tests of the model bugs found by
the property tests of issue 8 (KB1-KB11). Each test is the minimal case and states the
contract; all were fixed in model/ (validation, thermal-strain check, Newton guards).

"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import (
    CoilContactError,
    ConvergenceError,
    OverloadError,
    Params,
    actuation_metrics,
    coil_equilibrium,
    coil_equilibrium_batch,
    presets,
)

DOCUMENTED = (ValueError, OverloadError, CoilContactError, ConvergenceError)


def _ordered_or_documented(fn, *args):
    try:
        s = fn(*args)
    except DOCUMENTED:
        return
    assert math.isfinite(s.length) and s.length > 0.0, s
    assert math.isfinite(s.stiffness) and s.stiffness > 0.0, s


@pytest.mark.parametrize("F", [5e-324, 1e-300, 1e-17])
def test_kb1_actuation_metrics_tiny_load(F):
    """Got: ZeroDivisionError (Eq. 62 divides by the elongation, which rounds to 0).
    Expected: ValueError naming the load, or finite metrics."""
    try:
        m = actuation_metrics(presets.paper_3x3(), 350.0, F)
    except ValueError as e:
        assert "load" in str(e)
        return
    assert math.isfinite(m.stiffness_eq62)


@pytest.mark.parametrize("F", [None, "0.1"])
def test_kb2_actuation_metrics_non_number_load(F):
    """Got: TypeError from math.isfinite. Expected: ValueError naming the load (as
    coil_equilibrium does)."""
    with pytest.raises(ValueError, match="load"):
        actuation_metrics(presets.paper_3x3(), 350.0, F)


def test_kb3_torque_free_runaway_zero_division():
    """A torque-free coil heated without load: the damped Newton runs R_c to ~1e300 and
    theta_c -> 90 deg, the Jacobian determinant becomes exactly 0 and solve3 divides by it.
    Got: ZeroDivisionError. Expected: OverloadError/ConvergenceError."""
    p = presets.monofilament(coil_angle=0.782172780204989, bias_angle=1.0285635822762091,
                             end_condition="torque_free", coil_length=0.5909434300700838,
                             coil_radius=0.001411341121755081)
    _ordered_or_documented(coil_equilibrium, p, 431.00714285714287, 0.0)


def test_kb4_large_shear_modulus_negative_stiffness():
    """G12/E1 = 100 passes validation; the hierarchical rope's axial stiffness K11 < 0.
    Got: a CoilState with stiffness -0.0278 N/m. Expected: ValueError at construction (or a
    positive stiffness)."""
    d = dict(structure="hierarchical", n_bundles=2, m_filaments=2, filament_radius=0.01,
             filament_angle=1.0, bundle_angle=1.0, coil_radius=0.1, coil_angle=1.0,
             bias_angle=1.0, coil_length=1.0, E1=1e3, E2=1e3, G12=1e5, G23=1e3, nu12=0.0,
             nu23=0.0, alpha1_0=0.0, alpha1_slope=0.0, alpha2=0.0, T_ref=200.0,
             thermal_torsion_efficiency=0.0, strain_limit=0.5)
    try:
        p = Params(**d)
    except ValueError:
        return
    _ordered_or_documented(coil_equilibrium, p, 300.0, 0.001)


@pytest.mark.parametrize("angle", [1e-160, 5e-324])
@pytest.mark.parametrize("field", ["filament_angle", "bundle_angle"])
def test_kb5_tiny_helix_angle(field, angle):
    """Angles inside (0, 90 deg) but below ~1e-150 rad. Got: OverflowError (1e-160) or NaN
    section constants and a CoilState with stiffness NaN (5e-324). Expected: ValueError or a
    documented error."""
    try:
        p = presets.paper_3x3(**{field: angle})
    except ValueError:
        return
    _ordered_or_documented(coil_equilibrium, p, 300.0, 0.01)


def test_kb8_huge_thermal_strain_negative_length():
    """alpha1_slope = 1e-3 /K^2 (range [-1e-3, 1e-3]) with T_ref = 400 K, cooled to 233.15 K:
    free axial thermal strain ~ -7. Got: CoilState length = -0.390 m, rope_strain = -5.02.
    Expected: a documented error (the linearised model is out of its validity)."""
    p = presets.paper_3x3(alpha1_slope=1e-3, T_ref=400.0, end_condition="torque_free",
                          thermal_torsion_efficiency=0.0, strain_limit=0.5)
    _ordered_or_documented(coil_equilibrium, p, 233.15, 0.0)


def test_kb9_nu23_at_bound_singular_compliance():
    """nu23 = 0.9999999999999998 (< 1, valid) with E2 = 10 E1. Got: numpy LinAlgError
    'Singular matrix' from anisotropy.rod_stiffness_axial_shear. Expected: ValueError at
    construction or a result."""
    d = dict(structure="monofilament", n_bundles=1, m_filaments=1, filament_radius=0.01,
             coil_radius=0.1, coil_angle=1.0, bias_angle=1.0, coil_length=1.0, E1=1e3,
             E2=1e4, G12=1e3, G23=1e3, nu12=0.0, nu23=0.9999999999999998, alpha1_0=0.0,
             alpha1_slope=0.0, alpha2=0.0, T_ref=200.0, strain_limit=0.5,
             thermal_torsion_efficiency=0.0)
    try:
        p = Params(**d)
    except ValueError:
        return
    try:
        coil_equilibrium(p, 234.0, 0.0)
    except ValueError as e:   # numpy's LinAlgError is a ValueError, but names no parameter
        assert not isinstance(e, np.linalg.LinAlgError) and "parameter" in str(e), repr(e)


def test_kb10_validation_zero_division():
    """nu12 = 0.25, E2 = 4 E1, nu23 = 0.5: om = 0 in anisotropy.stiffness_local. Got:
    ZeroDivisionError from Params(). Expected: the positive-definiteness ValueError."""
    with pytest.raises(ValueError, match="nu23"):
        presets.paper_3x3(E1=1e9, E2=4e9, nu12=0.25, nu23=0.5)


def test_kb11_batch_and_scalar_agree_when_only_the_reference_is_overloaded():
    """Heterochiral monofilament, 333 K, 2 N: the state itself is within the strain limit, the
    reference state (T_ref, 2 N) of the actuation strain is not. Was: the batch returned the
    state while coil_equilibrium raised OverloadError at 298.15 K. Now the reference is only a
    normalisation (no strain-limit check), so both return the same state."""
    p = presets.monofilament(coil_chirality=-1)
    s = coil_equilibrium(p, 333.0, 2.0)
    b = coil_equilibrium_batch(p, [333.0], [2.0])
    assert b.length[0] == pytest.approx(s.length, rel=1e-10)
    with pytest.raises(OverloadError):      # the reference state itself is still rejected
        coil_equilibrium(p, p.T_ref, 2.0)
