"""Shrunk cases of the property tests (tests/test_properties.py) as plain examples.

Each one made a property fail while the harness was developed and turned out to be a
documented or physically correct behaviour; the expectation is pinned here. Genuine model bugs
are in tests/pending_properties.py instead.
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
    coil_equilibrium,
    coil_isometric,
    presets,
    section_constants,
)

SMALL = dict(structure="hierarchical", n_bundles=3, m_filaments=3, filament_radius=0.00015,
             filament_angle=1.3089969389957472, bundle_angle=1.3089969389957472,
             coil_radius=0.0013928203230275508, coil_angle=0.8643137585415277,
             bias_angle=0.7853981633974483, coil_length=0.1, nu12=0.0, nu23=0.0, T_ref=274.0,
             strain_limit=0.25)


@pytest.mark.parametrize("kw", [dict(nu12=1.1125369292536007e-308),
                                dict(thermal_torsion_efficiency=2.2250738585e-313)])
def test_subnormal_fields_solve_like_zero(kw):
    """Subnormal nu12 / thermal_torsion_efficiency only underflow (harmless): same state as 0."""
    base = dict(SMALL, thermal_torsion_efficiency=0.0)
    with np.errstate(all="raise", under="ignore"):
        s = coil_equilibrium(Params(**dict(base, **kw)), 234.0, 0.0)
        s0 = coil_equilibrium(Params(**dict(base, **{k: 0.0 for k in kw})), 234.0, 0.0)
    assert s.length == pytest.approx(s0.length, rel=1e-12)
    assert math.isfinite(s.stiffness) and s.stiffness > 0


def test_reference_state_failure_names_the_reference_temperature():
    """coil_equilibrium(T, F) also solves (T_ref, F) for the actuation strain; when only that
    one fails the error carries temperature = T_ref (here 274 K for a 283 K request)."""
    p = Params(structure="monofilament", n_bundles=1, m_filaments=1,
               filament_radius=3.310101103626884e-05, coil_radius=0.00026480808829015075,
               coil_angle=0.9966606137227718, bias_angle=0.5235987755982988,
               coil_chirality=-1, end_condition="torque_free", E2=448901042.4817513,
               G12=1548507029.7970607, nu12=0.0, nu23=0.0, T_ref=274.0, rope_coupling=True,
               strain_limit=0.25)
    try:
        s = coil_equilibrium(p, 283.0, 1.0)
    except (OverloadError, ConvergenceError, CoilContactError) as e:
        assert e.temperature in (283.0, 274.0) and e.load == 1.0
        assert f"{e.temperature:.6g}" in str(e)
    else:
        assert s.length > 0 and s.stiffness > 0


def test_torque_free_isometric_falling_branch_is_finite():
    """Torque-free wire-rope coil held at half its rope length: an equilibrium with dF/dL < 0
    (falling branch of the force-length curve), finite and with positive force."""
    p = Params(**dict(SMALL, coil_radius=0.004178460969082653, coil_angle=0.242726256452807,
                      end_condition="torque_free", bending="wire_rope",
                      thermal_torsion_efficiency=0.0, T_ref=274.0))
    c = section_constants(p)
    s = coil_isometric(p, 308.0, 0.5 * c.length_rope, check_strain=False)
    assert math.isfinite(s.stiffness) and s.stiffness != 0.0
    assert s.load > 0.0 and 0 < s.coil_angle < math.pi / 2


def test_isometric_at_rope_length_is_overload_naming_the_length():
    p = Params(**dict(SMALL, thermal_torsion_efficiency=0.0, strain_limit=0.0625))
    Ls = section_constants(p).length_rope
    with pytest.raises(OverloadError, match="length") as exc:
        coil_isometric(p, 234.0, Ls)
    assert exc.value.length == Ls and exc.value.mode == "isometric"
    assert math.isnan(exc.value.load)        # refused before any force was solved
    assert "temperature = 234 K" in str(exc.value)


def test_isometric_strain_error_carries_the_force_and_the_length():
    """An isometric error carries the solved force in ``load`` [N] and the prescribed length in
    ``length`` [m]."""
    p = Params(**dict(SMALL, thermal_torsion_efficiency=0.0, strain_limit=0.0625))
    Ls = 0.5 * section_constants(p).length_rope
    with pytest.raises((OverloadError, CoilContactError)) as exc:
        coil_isometric(p, 234.0, Ls)
    assert exc.value.mode == "isometric" and math.isfinite(exc.value.load)
    # held below its free length, the coil is pushed: the force is negative (compression)
    assert coil_equilibrium(p, 234.0, 0.0).length > Ls
    assert exc.value.length == Ls and exc.value.load < 0.0


def test_homochiral_coil_with_heterochiral_bundles_extends():
    """eta_b = -1 under a homochiral coil is not "homochiral" (docs: eta_f = eta_b): it may
    extend on heating; the contraction claim is only made for eta_f = eta_b = +1."""
    q = presets.paper_3x3(eta_b=-1)
    assert coil_equilibrium(q, 375.65, 0.0).contraction < 0.0
    p = presets.paper_3x3()
    assert coil_equilibrium(p, 375.65, 0.0).contraction > 0.0


@pytest.mark.parametrize("name", ["paper_3x3", "monofilament"])
def test_homochiral_lengthens_on_heating_at_the_cold_end(name):
    """Below ~243 K alpha_1 > 0 and the presets lengthen on heating: the property test makes no
    contraction claim there (it starts at T_ref)."""
    from tcp_muscle.model import coil_sensitivity

    p = presets.PRESETS[name]()
    s = coil_equilibrium(p, 233.15, 1.0)
    assert coil_sensitivity(p, s)[0] > 0.0


#: Found by the property suite: a small coil (R_c = 1.39e-4 m) that 1 N pulls longer than its
#: rope. coil_equilibrium once returned that state (7.5 % rope strain) as an equilibrium.
PULLED_STRAIGHT = dict(SMALL, filament_radius=1.4999999999999999e-05,
                       coil_radius=0.00013928203230275507, thermal_torsion_efficiency=0.0)


def test_isotonic_state_longer_than_the_rope_is_an_overload():
    p = Params(**PULLED_STRAIGHT)
    l_rope = section_constants(p).length_rope
    with pytest.raises(OverloadError) as exc:
        coil_equilibrium(p, 274.0, 1.0)
    e = exc.value
    assert (e.temperature, e.load, e.mode) == (274.0, 1.0, "isotonic")
    assert e.length >= l_rope                      # the state it refused
    msg = str(e)
    assert "temperature = 274 K" in msg and "load = 1 N" in msg and "length" in msg
    assert "straight" in msg


def test_actuation_metrics_of_a_pulled_straight_coil_names_the_cold_state():
    """The metrics' first solve (T_ref, 1 N) fails: the error is that one, not the isometric
    blocked-force solve refusing a length it was handed."""
    from tcp_muscle.model import actuation_metrics

    p = Params(**PULLED_STRAIGHT)
    with pytest.raises(OverloadError) as exc:
        actuation_metrics(p, 234.0, 1.0)
    assert exc.value.mode == "isotonic" and exc.value.temperature == p.T_ref
    assert exc.value.load == 1.0 and "temperature" in str(exc.value)


def test_lighter_loads_on_the_same_coil_stay_coils():
    """Below the load that pulls it straight the coil is shorter than its rope, and its length
    rises with the load (positive stiffness) up to there."""
    p = Params(**PULLED_STRAIGHT)
    c = section_constants(p)
    lengths = [coil_equilibrium(p, 274.0, F).length for F in (0.01, 0.05, 0.1, 0.2, 0.3)]
    assert all(L < c.length_rope for L in lengths)
    assert all(b > a for a, b in zip(lengths, lengths[1:], strict=False))
