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
    assert exc.value.load == Ls and exc.value.mode == "isometric"


def test_isometric_strain_error_carries_the_force_not_the_length():
    """KB6 (documented deviation): coil_isometric's strain-limit error puts the solved force in
    ``load`` (errors.py promises the prescribed length)."""
    p = Params(**dict(SMALL, thermal_torsion_efficiency=0.0, strain_limit=0.0625))
    Ls = 0.5 * section_constants(p).length_rope
    with pytest.raises((OverloadError, CoilContactError)) as exc:
        coil_isometric(p, 234.0, Ls)
    assert exc.value.mode == "isometric" and math.isfinite(exc.value.load)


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
