"""Regression tests of the model bugs the property tests found (KB1-KB5 and KB8-KB12, as
numbered in tests/test_properties.py). Each test is the minimal case and pins the one outcome
the contract asks for, derived without the code under test where a number decides it; all
were fixed in model/ (validation, thermal-strain check, Newton guards).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import (
    ConvergenceError,
    OverloadError,
    Params,
    actuation_metrics,
    coil_equilibrium,
    coil_equilibrium_batch,
    presets,
)
from tcp_muscle.model.coil import RESIDUAL_GUARANTEE, THERMAL_STRAIN_LIMIT


@pytest.mark.parametrize("F", [5e-324, 1e-300, 1e-17])
def test_kb1_actuation_metrics_tiny_load(F):
    """Got: ZeroDivisionError (Eq. 62 divides by the elongation, which rounds to 0).
    Expected: ValueError naming the load, because the elongation F / k is below one unit in
    the last place of the length, so the two lengths Eq. 62 subtracts are the same float."""
    p = presets.paper_3x3()
    cold = coil_equilibrium(p, 350.0, 0.0)
    assert F / cold.stiffness < math.ulp(cold.length)
    with pytest.raises(ValueError, match=f"load = {F!r} N is too small"):
        actuation_metrics(p, 350.0, F)
    # a load that stretches the coil by many ulps gives finite metrics
    assert math.isfinite(actuation_metrics(p, 350.0, 1e-3).stiffness_eq62)


@pytest.mark.parametrize("F", [None, "0.1"])
def test_kb2_actuation_metrics_non_number_load(F):
    """Got: TypeError from math.isfinite. Expected: ValueError naming the load (as
    coil_equilibrium does)."""
    with pytest.raises(ValueError, match="load"):
        actuation_metrics(presets.paper_3x3(), 350.0, F)


def test_kb3_torque_free_runaway_zero_division():
    """A torque-free coil heated without load: the damped Newton runs R_c to ~1e300 and
    theta_c -> 90 deg, the Jacobian determinant becomes exactly 0 and solve3 divides by it.
    Got: ZeroDivisionError. Expected: ConvergenceError (no load, so not an overload) carrying
    the temperature, the zero load and the finite residual it stopped at."""
    p = presets.monofilament(coil_angle=0.782172780204989, bias_angle=1.0285635822762091,
                             end_condition="torque_free", coil_length=0.5909434300700838,
                             coil_radius=0.001411341121755081)
    T = 431.00714285714287
    with pytest.raises(ConvergenceError, match="did not converge") as exc:
        coil_equilibrium(p, T, 0.0)
    e = exc.value
    assert not isinstance(e, OverloadError)
    assert (e.temperature, e.load) == (T, 0.0)
    assert math.isfinite(e.residual) and e.residual > RESIDUAL_GUARANTEE


def test_kb4_large_shear_modulus_negative_stiffness():
    """G12/E1 = 100 passes the field ranges; the hierarchical rope's axial stiffness K11 < 0.
    Got: a CoilState with stiffness -0.0278 N/m. Expected: ValueError at construction naming
    G12 and K11."""
    d = dict(structure="hierarchical", n_bundles=2, m_filaments=2, filament_radius=0.01,
             filament_angle=1.0, bundle_angle=1.0, coil_radius=0.1, coil_angle=1.0,
             bias_angle=1.0, coil_length=1.0, E1=1e3, E2=1e3, G12=1e5, G23=1e3, nu12=0.0,
             nu23=0.0, alpha1_0=0.0, alpha1_slope=0.0, alpha2=0.0, T_ref=200.0,
             thermal_torsion_efficiency=0.0, strain_limit=0.5)
    with pytest.raises(ValueError, match=r"G12 = 100000\.0.*K11 = -"):
        Params(**d)
    Params(**dict(d, G12=1e3))     # the same set with G12 = E1 is accepted


@pytest.mark.parametrize("angle", [1e-160, 5e-324])
@pytest.mark.parametrize("field", ["filament_angle", "bundle_angle"])
def test_kb5_tiny_helix_angle(field, angle):
    """Angles inside (0, 90 deg) but below ~1e-150 rad. Got: OverflowError (1e-160) or NaN
    section constants and a CoilState with stiffness NaN (5e-324). Expected: ValueError at
    construction naming the angle and saying the section is degenerate."""
    with pytest.raises(ValueError, match=f"{field} = {angle!r}.*degenerate rope section"):
        presets.paper_3x3(**{field: angle})


def test_kb8_huge_thermal_strain_negative_length():
    """alpha1_slope = 1e-3 /K^2 (range [-1e-3, 1e-3]) with T_ref = 400 K, cooled to 233.15 K.
    Got: CoilState length = -0.390 m, rope_strain = -5.02. Expected: ValueError naming the
    temperature, since the free fibril strain (closure 11, integrated by hand here) is far
    beyond the small-strain model's THERMAL_STRAIN_LIMIT."""
    p = presets.paper_3x3(alpha1_slope=1e-3, T_ref=400.0, end_condition="torque_free",
                          thermal_torsion_efficiency=0.0, strain_limit=0.5)
    T = 233.15
    e1 = p.alpha1_0 * (T - p.T_ref) + 0.5 * p.alpha1_slope * ((T - 273.15) ** 2
                                                              - (p.T_ref - 273.15) ** 2)
    assert abs(e1) > 10 * THERMAL_STRAIN_LIMIT
    with pytest.raises(ValueError, match="temperature = 233.15 K is out of range for these"):
        coil_equilibrium(p, T, 0.0)


def test_kb9_nu23_at_bound_singular_compliance():
    """nu23 = 0.9999999999999998 (< 1, valid) with E2 = 10 E1: 1 - nu23 - 2 nu12^2 E2/E1 is
    one ulp above 0, the transverse compliance is singular to working precision. Got: numpy
    LinAlgError 'Singular matrix' from anisotropy.rod_stiffness_axial_shear. Expected:
    ValueError at construction naming nu23 and the positive-definiteness condition."""
    d = dict(structure="monofilament", n_bundles=1, m_filaments=1, filament_radius=0.01,
             coil_radius=0.1, coil_angle=1.0, bias_angle=1.0, coil_length=1.0, E1=1e3,
             E2=1e4, G12=1e3, G23=1e3, nu12=0.0, nu23=0.9999999999999998, alpha1_0=0.0,
             alpha1_slope=0.0, alpha2=0.0, T_ref=200.0, strain_limit=0.5,
             thermal_torsion_efficiency=0.0)
    assert 0 < 1 - d["nu23"] - 2 * d["nu12"] ** 2 * d["E2"] / d["E1"] < 1e-15
    with pytest.raises(ValueError, match="nu23.*positive definite") as exc:
        Params(**d)
    assert not isinstance(exc.value, np.linalg.LinAlgError)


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


def test_kb12_batch_rejects_a_thermal_strain_beyond_the_model_like_the_scalar_solve():
    """A hierarchical rope with thermal_torsion_efficiency = 3 at 370 K: the free thermal twist
    strains the rope surface by 0.202 > THERMAL_STRAIN_LIMIT. Got: the batch returned a state
    the scalar solve rejects. Expected: the batch raises the scalar path's ValueError."""
    p = Params(structure="hierarchical", n_bundles=3, m_filaments=3, filament_radius=0.00015,
               filament_angle=1.3089969389957472, bundle_angle=1.3089969389957472,
               coil_radius=0.0013928203230275508, coil_angle=0.8643137585415277,
               bias_angle=0.7853981633974483, coil_length=0.1, nu12=0.0, nu23=0.0,
               T_ref=274.0, thermal_torsion_efficiency=3.0, strain_limit=0.25)
    with pytest.raises(ValueError, match="temperature = 370.0 K is out of range") as scalar:
        coil_equilibrium(p, 370.0, 0.0)
    with pytest.raises(ValueError) as batch:
        coil_equilibrium_batch(p, [300.0, 370.0], [0.0, 0.0])
    assert str(batch.value) == str(scalar.value)
    # the same rope without the thermal twist stays inside the model at 370 K
    q = p.replace(thermal_torsion_efficiency=0.0)
    assert coil_equilibrium_batch(q, [370.0], [0.0]).length[0] == pytest.approx(
        coil_equilibrium(q, 370.0, 0.0).length, rel=1e-9)
