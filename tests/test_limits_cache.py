"""The strain-limit tables a process keeps, and the reachability's reuse of them: a kept table
equals the one computed afresh bit for bit, is used again only for the very same inputs (each
parameter's type and bits, the range, the top load, the fraction, the grid), and a change to
one instance's arrays never reaches another; ``_reach`` gives the same arrays as the
per-sample computation it replaces."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import tcp_muscle.controllers.limits as limits
from tcp_muscle.controllers.limits import StrainLimit, clear_table_cache, params_key
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.experiments import loop
from tcp_muscle.experiments.loop import ARRAYS, Trace
from tcp_muscle.model import presets

P = presets.paper_3x3()
T_LOW, T_HIGH = 298.15, 393.15


@pytest.fixture
def counted(monkeypatch):
    """The number of bisections (``strain_temperature`` calls) the tables run."""
    calls = [0]
    orig = limits.strain_temperature

    def counting(*a, **k):
        calls[0] += 1
        return orig(*a, **k)

    monkeypatch.setattr(limits, "strain_temperature", counting)
    clear_table_cache()
    yield calls
    clear_table_cache()


def arrays(t: StrainLimit) -> tuple[bytes, bytes, bytes]:
    return t.loads.tobytes(), t.temperatures.tobytes(), t.curvature_drops.tobytes()


def test_a_kept_table_is_the_computed_one_and_costs_no_bisection(counted):
    fresh = StrainLimit(P, T_LOW, T_HIGH, fraction=1.0, n=20)
    n_fresh = counted[0]
    assert n_fresh > 20                                  # the grid and the midpoints
    again = StrainLimit(P, T_LOW, T_HIGH, fraction=1.0, n=20)
    assert counted[0] == n_fresh                         # no bisection the second time
    assert arrays(again) == arrays(fresh)
    assert again.binding_load == fresh.binding_load
    for F in np.linspace(0.0, 12.0, 49):
        a, b = again.temperature(F), fresh.temperature(F)
        assert a == b or (math.isinf(a) and math.isinf(b))
    # the same table as one built with no cache at all (the bisections themselves)
    clear_table_cache()
    assert arrays(StrainLimit(P, T_LOW, T_HIGH, fraction=1.0, n=20)) == arrays(fresh)


@pytest.mark.parametrize("change", [
    dict(params=dataclasses.replace(P, strain_limit=P.strain_limit * (1 + 1e-12))),
    dict(params=dataclasses.replace(P, coil_radius=P.coil_radius * 1.01)),
    dict(params=dataclasses.replace(P, h_conv=P.h_conv * 1.2)),    # any field: a new key
    dict(T_low=T_LOW - 1.0), dict(T_high=T_HIGH - 5.0), dict(F_top=8.0),
    dict(fraction=0.98), dict(n=21),
])
def test_any_changed_input_computes_a_new_table(counted, change):
    base = dict(params=P, T_low=T_LOW, T_high=T_HIGH, F_top=10.0, fraction=1.0, n=20)
    StrainLimit(**base)
    before = counted[0]
    new = StrainLimit(**(base | change))
    assert counted[0] > before
    clear_table_cache()
    assert arrays(StrainLimit(**(base | change))) == arrays(new)


def test_the_key_tells_types_and_the_sign_of_zero_apart():
    k = limits.table_key
    assert k(P, 298.15, 393.15, 10.0, 1.0, 60) == k(P, 298.15, 393.15, 10.0, 1.0, 60)
    assert k(P, 298.15, 393.15, 10, 1.0, 60) != k(P, 298.15, 393.15, 10.0, 1.0, 60)
    assert k(P, 298.15, 393.15, 10.0, 1.0, 60) != \
        k(P, np.float64(298.15), 393.15, 10.0, 1.0, 60)
    assert params_key(dataclasses.replace(P, R_contraction=0.0)) != \
        params_key(dataclasses.replace(P, R_contraction=-0.0))
    assert params_key(dataclasses.replace(P)) == params_key(P)


def test_an_instance_arrays_are_its_own(counted):
    a = StrainLimit(P, T_LOW, T_HIGH, fraction=1.0, n=20)
    kept = arrays(a)
    a.temperatures[:] = 0.0                              # a caller scribbling on its table
    a.loads[0] = 99.0
    b = StrainLimit(P, T_LOW, T_HIGH, fraction=1.0, n=20)
    assert arrays(b) == kept


def test_the_cache_is_bounded(counted, monkeypatch):
    monkeypatch.setattr(limits, "TABLE_CACHE_SIZE", 2)
    for top in (6.0, 7.0, 8.0):
        StrainLimit(P, T_LOW, T_HIGH, F_top=top, n=8)
    assert len(limits._TABLES) == 2
    n = counted[0]
    StrainLimit(P, T_LOW, T_HIGH, F_top=6.0, n=8)       # the oldest was dropped
    assert counted[0] > n


def _trace(F: np.ndarray, Ta: np.ndarray) -> Trace:
    n = len(F)
    d = {k: np.zeros(n) for k in ARRAYS}
    d["time"] = 0.2 * np.arange(n)
    d["F_load"], d["T_amb"] = F, Ta
    return Trace(**d)


def test_reach_equals_the_per_sample_computation():
    """``_reach`` computes each distinct (load, ambient) once; its arrays equal the contraction
    of every sample computed one by one (at ambient, and at the highest temperature the
    limits allow), bit for bit."""
    F = np.repeat([0.981, 2.5, 3.5, 0.981, -0.0, 0.0], 7)
    Ta = np.repeat([298.15, 298.15, 303.15, 310.0, 298.15, 298.15], 7)
    ymin, ymax, cap, T_top = loop._reach(P, _trace(F, Ta), T_HIGH, V_max=None, P_supply=2.0)
    pr = prediction(P)
    assert {"strain", "supply"} <= set(cap)              # both limits bind somewhere
    for i in range(len(F)):
        assert ymin[i] == float(pr.contraction(Ta[i], F[i]))
        assert ymax[i] == float(pr.contraction(max(T_top[i], Ta[i]), F[i]))
    assert ymax[7] < float(pr.contraction(T_HIGH, 2.5))  # the strain limit caps 2.5 N


def test_prediction_is_shared_by_equal_parameter_sets_and_not_by_others():
    import dataclasses

    from tcp_muscle.controllers.prediction import prediction
    from tcp_muscle.model import presets

    p = presets.paper_3x3()
    twin = dataclasses.replace(p)                      # another object, every value equal
    other = dataclasses.replace(p, T_ref=p.T_ref + 1e-9)
    assert twin is not p
    a = prediction(p)
    assert prediction(twin) is a
    b = prediction(other)
    assert b is not a
    T = p.T_ref + 30.0
    assert float(b.contraction(T, 1.0)) != float(a.contraction(T, 1.0))
