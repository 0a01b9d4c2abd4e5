"""Property-based robustness of the model library.

Over the whole parameter space (every numeric field inside its documented range from
``parameter_table()``, choice fields from their choices; presets with perturbations as a second
source), over temperature in [233.15, 453.15] K and load >= 0, every public call either returns
finite, physically ordered outputs or raises the library's documented error naming the cause:
``ValueError`` (construction, bad inputs) or ``OverloadError`` / ``CoilContactError`` /
``ConvergenceError`` with finite ``temperature`` and ``load``. Never a NaN, a hang (each call is
bounded by a count of residual evaluations), a NumPy floating-point warning
(``np.errstate(all='raise')``) or an unrelated exception.

Examples that once failed are pinned with ``@example`` so that what each property checks does
not depend on the hypothesis version. The bugs these properties found (KB1-KB5, KB8-KB11) are
fixed, so no ``assume`` excludes them any more; each has a regression test in
``tests/test_known_bugs.py``:

* KB1: ``actuation_metrics`` with a load whose elongation rounds to zero divided by zero
  (Eq. 62); now a ValueError naming the load.
* KB2: ``actuation_metrics`` with a non-number load raised ``TypeError``; now ValueError.
* KB3: the Newton solve ran the coil radius to infinity (torque-free coil unwinding on
  heating) and divided by a zero determinant; now ConvergenceError.
* KB4: G12 far above E1 gave a negative rope axial stiffness; now ValueError at construction.
* KB5: helix angles below ~1e-150 rad overflowed; now ValueError at construction.
* KB8: free thermal strains of order 100 % gave a coil of negative length; now ValueError
  naming the temperature.
* KB9: nu23 one ulp below 1 gave a singular compliance (LinAlgError); now ValueError.
* KB10: validation raised ZeroDivisionError for 1 - 2 nu12 nu21 - nu23^2 - ... = 0; now its
  positive-definiteness ValueError.
* KB11: ``coil_equilibrium_batch`` returned points the scalar solve rejected for their
  reference state; both now return the same state.
* KB12: ``coil_equilibrium_batch`` returned points whose free thermal strain leaves the
  small-strain model, which the scalar solve rejects; both now raise the same ValueError.

The *smooth* draws (properties that need a state to compare, such as monotonic contraction)
still keep G12/E1 and G23/E2 <= 10, angles >= 1e-3 rad and nu23 <= 0.999: not to hide a bug,
but because outside those the documented errors leave nothing to compare.

Fixed seed (``derandomize=True``), no deadline per example but every call time-bounded. The
README's test command draws a fifth of each property's examples (at least 20; the pinned
``@example`` cases always run); ``.ci/run`` runs the full counts (``TCPM_FULL_PROPERTIES=1``).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from tcp_muscle.model import (
    Params,
    actuation_metrics,
    coil_equilibrium,
    coil_equilibrium_batch,
    coil_isometric,
    coil_sensitivity,
    presets,
    rope_response,
    thermal,
)
from tcp_muscle.model.coil import T_MAX, T_MIN
from tcp_muscle.model.section import section_constants
from tests.fixtures.robust_harness import (
    MODEL_ERRORS,
    TABLE,
    call,
    check_batch,
    check_model_error,
    check_state,
    check_value_error,
    loads,
    params_dicts,
    preset_params,
    temperatures,
)

SETTINGS = dict(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
#: the full example counts with TCPM_FULL_PROPERTIES=1 (.ci/run); a fifth of them (at least 20,
#: the same properties on the first derandomized examples) in the README's test command
FULL = os.environ.get("TCPM_FULL_PROPERTIES") == "1"


def examples(n: int) -> int:
    """``n`` examples in the full run, a fifth of them (at least 20) otherwise."""
    return n if FULL else max(20, n // 5)


def _params_or_value_error(d: dict) -> Params | None:
    """Params(**d) or None after checking the ValueError names a parameter and its range."""
    try:
        return call(Params, **d)
    except ValueError as e:
        check_value_error(e, *[f"'{n}'" for n in TABLE], *[f"{n} =" for n in TABLE])
        return None


@st.composite
def any_params(draw) -> Params:
    """A valid parameter set from anywhere in the documented space, or from a perturbed
    preset (half the draws each)."""
    if draw(st.booleans()):
        p = _params_or_value_error(draw(params_dicts()))
        assume(p is not None)
    else:
        p = draw(preset_params())
    return p


def solve(p: Params, T: float, F: float, guess=None):
    """coil_equilibrium through the harness: the state, or None after a documented error."""
    try:
        s = call(coil_equilibrium, p, T, F, guess)
    except MODEL_ERRORS as e:
        check_model_error(e, T, F, T_ref=p.T_ref)
        return None
    except ValueError as e:
        # an input out of range *for these parameters* (e.g. a temperature whose free thermal
        # strain leaves the small-strain model) is a documented bad-input error
        assert not isinstance(e, np.linalg.LinAlgError), repr(e)
        check_value_error(e, "temperature", "load")
        return None
    check_state(p, s, T, load=F)
    return s


# ---------------------------------------------------------------------------------------------
# Construction
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
@settings(max_examples=examples(300), **SETTINGS)
@given(d=params_dicts())
def test_construction_valid_or_value_error_naming_the_parameter(d):
    """Any combination of in-range fields constructs, or raises ValueError naming the
    parameter(s) and what is allowed; a constructed set survives a JSON round trip and has
    finite section constants with positive stiffnesses."""
    p = _params_or_value_error(d)
    if p is None:
        return
    assert p == Params.from_dict(p.to_dict())
    c = call(section_constants, p)
    for v in (c.a, c.K11, c.K22, c.B, c.length_rope, c.kap0, c.k0):
        assert math.isfinite(v) and v > 0.0, c


# ---------------------------------------------------------------------------------------------
# Isotonic, warm start, sensitivity
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
@settings(max_examples=examples(350), **SETTINGS)
@given(p=any_params(), T=temperatures, F=loads)
def test_coil_equilibrium_ordered_or_documented_error(p, T, F):
    s = solve(p, T, F)
    if s is None:
        return
    dLdT, dLdF = call(coil_sensitivity, p, s)
    assert math.isfinite(dLdT) and math.isfinite(dLdF)
    assert dLdF > 0.0 and dLdF == pytest.approx(1.0 / s.stiffness, rel=1e-9)


@pytest.mark.slow
@settings(max_examples=examples(150), **SETTINGS)
@given(p=any_params(), T1=temperatures, T2=temperatures, F=st.floats(0.0, 2.0))
def test_warm_start_gives_the_cold_start_state(p, T1, T2, F):
    """A warm start from another temperature gives the same equilibrium (or the same error
    class) as the cold start: the solution does not depend on the path."""
    s1 = solve(p, T1, F)
    assume(s1 is not None)
    cold = solve(p, T2, F)
    warm = solve(p, T2, F, guess=s1)
    if cold is not None and warm is not None:
        assert warm.length == pytest.approx(cold.length, rel=1e-9)
        assert warm.coil_angle == pytest.approx(cold.coil_angle, rel=1e-9)


@settings(max_examples=examples(200), **SETTINGS)
@given(T=st.one_of(temperatures, st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([None, "300", True, [300.0]])),
       F=st.one_of(loads, st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([None, "0.1", [0.1]])))
def test_bad_inputs_raise_value_error_naming_them(T, F):
    p = presets.paper_3x3()
    T_ok = (isinstance(T, float) and T_MIN <= T <= T_MAX)
    F_ok = isinstance(F, float) and math.isfinite(F) and F >= 0.0
    if T_ok and F_ok:
        solve(p, T, F)
        return
    with pytest.raises(ValueError) as exc:
        call(coil_equilibrium, p, T, F)
    check_value_error(exc.value, "temperature" if not T_ok else "load")


# ---------------------------------------------------------------------------------------------
# The model's statement: homochiral contracts on heating (docs/model.md N9, test_coil)
# ---------------------------------------------------------------------------------------------


@st.composite
def homochiral_defaults(draw) -> Params:
    """The presets as documented (Table 1 nylon, thermal_torsion_efficiency = 1), homochiral,
    rope_coupling=False (Eq. 55 as printed), eta_f = eta_b = +1 (all helices of one hand), any
    end condition / bending / symmetrisation."""
    name = draw(st.sampled_from(("paper_3x3", "fem_single_fiber", "monofilament")))
    return presets.PRESETS[name](
        coil_chirality=1, rope_coupling=False,
        end_condition=draw(st.sampled_from(("rotation_fixed", "torque_free"))),
        bending=draw(st.sampled_from(("solid", "wire_rope"))),
        symmetrize_rope=draw(st.booleans()), eta_f=1, eta_b=1)


@settings(max_examples=examples(250), **SETTINGS)
@given(p=homochiral_defaults(), u=st.floats(0.0, 1.0), v=st.floats(0.0, 1.0),
       F=st.one_of(st.just(0.0), st.floats(0.0, 0.5)))
@pytest.mark.slow
def test_homochiral_contraction_grows_with_temperature(p, u, v, F):
    """Where the model says it must: the documented presets, homochiral, rope_coupling=False,
    heated above T_ref (where the Table 1 axial CTE alpha_1 < 0 < alpha_2 drives untwisting;
    below ~243 K alpha_1 turns positive and the paper_3x3 coil lengthens on heating, so no claim
    is made there). Contraction is strictly increasing in T at fixed load, dL/dT < 0, and the
    finite difference of the contraction matches -dL/dT / L_c0."""
    T1 = p.T_ref + min(u, v) * (T_MAX - p.T_ref)
    T2 = p.T_ref + max(u, v) * (T_MAX - p.T_ref)
    assume(T2 - T1 >= 0.5)
    s1, s2 = solve(p, T1, F), solve(p, T2, F)
    assume(s1 is not None and s2 is not None)
    assert s2.contraction > s1.contraction, (s1, s2)
    assert s2.actuation_strain > s1.actuation_strain
    for s in (s1, s2):
        dLdT, _ = call(coil_sensitivity, p, s)
        assert dLdT < 0.0, (s, dLdT)
    # mean slope between T1 and T2 lies within the range of the end-point slopes (+ margin)
    slope = (s2.contraction - s1.contraction) / (T2 - T1)
    d1 = -call(coil_sensitivity, p, s1)[0] / p.coil_length
    d2 = -call(coil_sensitivity, p, s2)[0] / p.coil_length
    assert slope > 0.0 and min(d1, d2) * 0.5 <= slope <= max(d1, d2) * 2.0


@pytest.mark.slow
@settings(max_examples=examples(100), **SETTINGS)
@given(p=homochiral_defaults(), u=st.floats(0.0, 1.0), F=st.floats(0.0, 0.5))
def test_heterochiral_mirror_extends_on_heating(p, u, F):
    """The heterochiral mirror of the same presets extends on heating above T_ref."""
    q = p.replace(coil_chirality=-1)
    T = q.T_ref + 1.0 + u * (T_MAX - q.T_ref - 1.0)
    s0, s1 = solve(q, q.T_ref, F), solve(q, T, F)
    assume(s0 is not None and s1 is not None)
    assert s1.contraction < s0.contraction


# ---------------------------------------------------------------------------------------------
# Isometric
# ---------------------------------------------------------------------------------------------


@settings(max_examples=examples(250), **SETTINGS)
@given(p=any_params(), T=temperatures, frac=st.floats(0.0, 1.5, exclude_min=True),
       check=st.booleans())
@pytest.mark.slow
def test_coil_isometric_ordered_or_documented_error(p, T, frac, check):
    """Prescribed length anywhere in (0, 1.5 x rope length): the force (negative = pushed)
    with an ordered state, or a documented error naming temperature and length."""
    c = section_constants(p)
    Ls = frac * c.length_rope
    assume(Ls > 0.0)
    try:
        s = call(coil_isometric, p, T, Ls, check_strain=check)
    except MODEL_ERRORS as e:
        check_model_error(e, T, Ls, T_ref=p.T_ref, isometric=True)
        return
    except ValueError as e:
        assert not isinstance(e, np.linalg.LinAlgError), repr(e)
        check_value_error(e, "temperature", "length")
        return
    check_state(p, s, T, length=Ls, strain_checked=check, stable=False)
    if s.load >= 0.0 and check and s.stiffness > 0.0:
        iso = solve(p, T, s.load)          # and the isotonic solve at that force agrees
        if iso is not None:
            assert iso.length == pytest.approx(Ls, rel=1e-7)


@settings(max_examples=examples(100), **SETTINGS)
@given(p=any_params(), T=temperatures,
       L=st.one_of(st.floats(allow_nan=True, allow_infinity=True).filter(
           lambda x: not (math.isfinite(x) and x > 0)), st.sampled_from([None, "0.1"])))
@pytest.mark.slow
def test_coil_isometric_bad_length_value_error(p, T, L):
    with pytest.raises(ValueError) as exc:
        call(coil_isometric, p, T, L)
    check_value_error(exc.value, "length")


#: KB12: the free twist of thermal_torsion_efficiency = 3 gives a thermal surface strain of
#: 0.202 at 370 K, just beyond THERMAL_STRAIN_LIMIT
TWISTED_HOT = Params(structure="hierarchical", n_bundles=3, m_filaments=3,
                     filament_radius=0.00015, filament_angle=1.3089969389957472,
                     bundle_angle=1.3089969389957472, coil_radius=0.0013928203230275508,
                     coil_angle=0.8643137585415277, bias_angle=0.7853981633974483,
                     coil_length=0.1, nu12=0.0, nu23=0.0, T_ref=274.0,
                     thermal_torsion_efficiency=3.0, strain_limit=0.25)


# ---------------------------------------------------------------------------------------------
# Vectorised
# ---------------------------------------------------------------------------------------------


@settings(max_examples=examples(120), **SETTINGS)
@given(p=any_params(), T=st.lists(temperatures, min_size=1, max_size=6),
       F=st.lists(st.one_of(st.just(0.0), st.floats(0.0, 2.0), st.floats(0.0, 1e6)),
                  min_size=1, max_size=6),
       outer=st.booleans())
@pytest.mark.slow
@example(p=TWISTED_HOT, T=[370.0], F=[0.0], outer=False)                    # KB12
def test_batch_equals_scalar_or_raises_the_scalar_error(p, T, F, outer):
    """The batch returns finite ordered arrays equal to the scalar solves, or raises the
    documented error of one of its points (the scalar path raises too there). Intermediate
    overflow of the fixed-step Newton is by design (re-solved), so NumPy FP errors are ignored
    inside the batch, but the output must be finite."""
    Ta = np.array(T)[:, None] if outer else np.array(T[:1] * len(F))
    Fa = np.array(F)[None, :] if outer else np.array(F)
    try:
        b = call(coil_equilibrium_batch, p, Ta, Fa, np_raise=False)
    except MODEL_ERRORS as e:
        pairs = {(float(t), float(f)) for t, f in zip(*(x.ravel() for x in
                                                        np.broadcast_arrays(Ta, Fa)), strict=True)}
        assert (e.temperature, e.load) in pairs or (
            e.temperature == p.T_ref and e.load in {f for _, f in pairs})
        check_model_error(e, e.temperature, e.load)
        assert solve(p, e.temperature, e.load) is None
        return
    except ValueError as e:
        assert not isinstance(e, np.linalg.LinAlgError), repr(e)
        check_value_error(e, "temperature", "load")
        return
    check_batch(b, Ta, Fa)
    for t, f, L in zip(b.temperature.ravel(), b.load.ravel(), b.length.ravel(), strict=True):
        s = call(coil_equilibrium, p, float(t), float(f))   # the batch's points solve alone
        assert L == pytest.approx(s.length, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Straight rope
# ---------------------------------------------------------------------------------------------


@settings(max_examples=examples(200), **SETTINGS)
@given(p=any_params(), eps=st.floats(-1.5, 1.0), gam=st.floats(-1.5, 1.5),
       vec=st.booleans())
@pytest.mark.slow
def test_rope_response_finite_or_value_error(p, eps, gam, vec):
    """Straight-rope resultants: finite forces/torques and ordered geometry, or ValueError
    naming the strain (or the structure, for a monofilament)."""
    args = (np.array([eps, 0.0]), np.array([gam, 0.0])) if vec else (eps, gam)
    try:
        r = call(rope_response, p, *args)
    except ValueError as e:
        check_value_error(e, "axial_strain", "torsional_strain", "'structure'")
        return
    assert p.structure == "hierarchical"
    for v in (r.force, r.torque, r.bundle_angle, r.radius, r.bundle_strain):
        assert np.all(np.isfinite(v))
    assert np.all(r.radius > 0.0)
    assert np.all((r.bundle_angle > 0.0) & (r.bundle_angle <= 0.5 * math.pi + 1e-12))
    if vec:   # the unstrained rope carries nothing
        assert abs(r.force[1]) <= 1e-9 * section_constants(p).K11
        assert abs(r.torque[1]) <= 1e-9 * section_constants(p).K11 * section_constants(p).a


# ---------------------------------------------------------------------------------------------
# Actuation metrics
# ---------------------------------------------------------------------------------------------


#: A coil pulled longer than its rope under 1 N at T_ref: once returned as an equilibrium,
#: which the blocked-force solve then refused with an error that named no temperature.
PULLED_STRAIGHT = Params(**dict(
    n_bundles=3, m_filaments=3, filament_radius=1.4999999999999999e-05,
    coil_radius=0.00013928203230275507,
    coil_angle=0.8643137585415277, nu12=0.0, nu23=0.0, T_ref=274.0,
    thermal_torsion_efficiency=0.0, strain_limit=0.25))

#: A stiff monofilament that 1 N holds as a coil at 234 K but pulls straight at T_ref = 274 K:
#: the metrics' cold solve then fails in its actuation-strain reference state.
PULLED_STRAIGHT_AT_T_REF = Params(**dict(
    structure="monofilament", n_bundles=1, m_filaments=1, filament_radius=0.00016024467130286126,
    coil_radius=0.0011217126991200288, coil_angle=1.2371249665519253, E1=23510000000.0,
    nu12=0.0, nu23=0.0, T_ref=274.0, thermal_torsion_efficiency=0.0, strain_limit=0.25))


@settings(max_examples=examples(150), **SETTINGS)
@given(p=any_params(), T_hot=temperatures, T_cold=st.one_of(st.none(), temperatures),
       F=st.floats(1e-6, 1e6))
@pytest.mark.slow
@example(p=PULLED_STRAIGHT, T_hot=234.0, T_cold=None, F=1.0)
@example(p=PULLED_STRAIGHT_AT_T_REF, T_hot=234.0, T_cold=234.0, F=1.0)
def test_actuation_metrics_finite_or_documented_error(p, T_hot, T_cold, F):
    """Loads >= 1e-6 N (smaller ones are KB1's ValueError): every metric finite, blocked force state
    consistent, or the documented error of one of its solves."""
    try:
        m = call(actuation_metrics, p, T_hot, F, T_cold)
    except MODEL_ERRORS as e:
        T0 = p.T_ref if T_cold is None else T_cold
        msg = str(e).lower()
        # one of its solves: cold, hot, blocked, or the actuation strain's reference (T_ref)
        assert e.temperature in (T0, T_hot) or (
            e.temperature == p.T_ref and "reference state" in msg), (e.temperature, msg)
        assert "temperature" in msg
        if e.mode == "isometric":          # the blocked-force solve at the cold length
            assert math.isfinite(e.length) and e.length > 0.0 and "length" in msg
        else:
            assert e.load == F and "load" in msg
        return
    except ValueError as e:
        assert not isinstance(e, np.linalg.LinAlgError), repr(e)
        check_value_error(e, "temperature", "load")
        return
    for f in ("stroke", "actuation_strain", "effective_stiffness", "actuation_stress",
              "energy_density", "blocked_force", "strain_eq61", "stiffness_eq62",
              "stress_eq60", "energy_eq59"):
        assert math.isfinite(getattr(m, f)), (f, m)
    assert m.effective_stiffness > 0.0
    assert m.actuation_strain == pytest.approx(
        m.stroke / solve(p, m.T_cold, F).length, rel=1e-12)


@settings(max_examples=examples(60), **SETTINGS)
@given(F=st.one_of(st.floats(max_value=0.0), st.just(float("nan")),
                   st.just(float("inf"))))
def test_actuation_metrics_bad_load_value_error(F):
    with pytest.raises(ValueError) as exc:
        call(actuation_metrics, presets.paper_3x3(), 350.0, F)
    check_value_error(exc.value, "load")


# ---------------------------------------------------------------------------------------------
# Thermal
# ---------------------------------------------------------------------------------------------


@settings(max_examples=examples(300), **SETTINGS)
@given(p=any_params(), T=temperatures, Ta=temperatures, P=st.floats(0.0, 1e3),
       vec=st.booleans())
@pytest.mark.slow
def test_thermal_functions_finite_and_consistent(p, T, Ta, P, vec):
    # the one-node linear model over every drawn muscle; the other options below
    p = p.replace(thermal_nodes="one", heat_loss_model="linear")
    V, C = call(thermal.material_volume, p), call(thermal.heat_capacity, p)
    A, G = call(thermal.surface_area, p), call(thermal.conductance, p)
    tau = call(thermal.time_constant, p)
    for x in (V, C, A, G, tau):
        assert math.isfinite(x) and x > 0.0, (V, C, A, G, tau)
    Tx = np.array([T, Ta]) if vec else T
    q = call(thermal.heat_loss, p, Tx, Ta)
    rhs = call(thermal.thermal_rhs, p, Tx, P, Ta)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(rhs))
    assert np.all(np.sign(q) == np.sign(np.asarray(Tx) - Ta))
    # balance: steady temperature of the power that holds T is T; rhs vanishes there
    Pq = call(thermal.power_for_temperature, p, T, Ta)
    Ts = call(thermal.steady_temperature, p, Pq, Ta)
    assert Ts == pytest.approx(T, rel=1e-12, abs=1e-9)
    assert abs(call(thermal.thermal_rhs, p, T, Pq, Ta)) <= 1e-9 * (abs(Pq) / C + 1e-300) + \
        1e-12 * abs(T - Ta) / tau
    if T > Ta:
        assert call(thermal.thermal_rhs, p, T, 0.0, Ta) < 0.0


@settings(max_examples=examples(150), **SETTINGS)
@given(nodes=st.sampled_from(["one", "two"]), loss=st.sampled_from(["linear", "natural"]),
       orientation=st.sampled_from(["vertical", "horizontal"]),
       eps=st.floats(0.0, 1.0), factor=st.floats(0.1, 10.0), frac=st.floats(0.05, 0.95),
       Gi=st.floats(1e-4, 1e4), T=st.floats(250.0, 500.0), Ta=st.floats(250.0, 330.0),
       vec=st.booleans())
@pytest.mark.slow
def test_thermal_options_finite_and_consistent(nodes, loss, orientation, eps, factor, frac, Gi,
                                               T, Ta, vec):
    """Every thermal option: finite loss of the sign of T - T_amb, positive time constants,
    power_for_temperature and steady_state inverse to each other, state_rhs zero there."""
    p = presets.paper_3x3(thermal_nodes=nodes, heat_loss_model=loss, orientation=orientation,
                          emissivity=eps, convection_factor=factor, core_fraction=frac,
                          internal_conductance=Gi)
    Tx = np.array([T, Ta]) if vec else T
    q = call(thermal.heat_loss, p, Tx, Ta)
    assert np.all(np.isfinite(q)) and np.all(np.sign(q) == np.sign(np.asarray(Tx) - Ta))
    taus = call(thermal.time_constants, p, T if T != Ta else Ta + 1.0, Ta)
    assert len(taus) == thermal.n_states(p) and all(math.isfinite(t) and t > 0 for t in taus)
    Pq = call(thermal.power_for_temperature, p, T, Ta)
    x = call(thermal.steady_state, p, Pq, Ta)
    assert x[0] == pytest.approx(T, rel=1e-11, abs=1e-9)
    C = thermal.heat_capacity(p)
    rhs = call(thermal.state_rhs, p, list(x), Pq, Ta)
    # a heat flow G (T1 - T2) between temperatures known to an ulp is known to G ulp(T) at best
    # (two nodes: the internal conductance Gi; 8 ulps of the larger temperature)
    floor = 8.0 * np.finfo(float).eps * max(T, Ta) * (Gi if nodes == "two" else 0.0)
    assert max(abs(r) for r in rhs) * C <= 1e-8 * (abs(Pq) + 1e-6) + floor
    if T > Ta:       # every node at T, no heating: the stored heat decreases
        r0 = call(thermal.state_rhs, p, thermal.initial_state(p, T), 0.0, Ta)
        assert sum(c * r for c, r in zip(thermal.node_capacities(p), r0, strict=True)) < 0.0
