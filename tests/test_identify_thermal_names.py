"""The parameters the cached thermal response of identification depends on
(:func:`tcp_muscle.identification.simulate.thermal_names`): a parameter left out must not change
the thermal right-hand side, and the coil radius, on which the coil's natural heat loss depends
(its envelope's convection, the helix's view factor), must be in."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from tcp_muscle.identification.simulate import thermal_names, thermal_response
from tcp_muscle.model import Params, thermal

from .test_identify_truths import TRUE, truth_runs

OPTIONS = [dict(), dict(heat_loss_model="natural"), dict(thermal_nodes="two"),
           dict(thermal_nodes="two", heat_loss_model="natural", heater_node="surface"),
           dict(heat_loss_model="natural", convection_geometry="rope", radiation_view="none")]


def _thermal(p: Params) -> np.ndarray:
    n = thermal.n_states(p)
    x = [330.0 + 4.0 * i for i in range(n)]
    return np.concatenate([np.array(thermal.state_rhs(p, x, 0.4, 298.0), dtype=float),
                           np.array(thermal.steady_state(p, 0.4, 298.0), dtype=float).ravel()])


@pytest.mark.parametrize("opts", OPTIONS)
def test_parameters_left_out_do_not_change_the_thermal_model(opts):
    p = TRUE.replace(**opts)
    names = thermal_names(p)
    ref = _thermal(p)
    moved = 0
    for f in fields(p):
        v = getattr(p, f.name)
        if f.name in names or isinstance(v, (str, bool)) or not isinstance(v, (int, float)):
            continue
        tries = ([v + 1, v - 1, -v] if isinstance(v, int)
                 else [v * 1.02, v * 0.98] if v != 0 else [1e-3, -1e-3])
        q = None
        for w in tries:
            try:
                q = p.replace(**{f.name: w})
                break
            except ValueError:       # outside its range: the next candidate
                continue
        assert q is not None, f.name
        assert np.array_equal(_thermal(q), ref), f.name
        moved += 1
    assert moved >= 5


def test_the_coil_radius_enters_the_natural_heat_loss_only():
    for opts, enters in ((dict(), False), (dict(heat_loss_model="natural"), True),
                         (dict(heat_loss_model="natural", convection_geometry="rope"), True),
                         (dict(heat_loss_model="natural", convection_geometry="rope",
                               radiation_view="none"), False)):
        p = TRUE.replace(**opts)
        changed = not np.array_equal(_thermal(p.replace(coil_radius=p.coil_radius * 1.05)),
                                     _thermal(p))
        assert changed == enters, opts
        assert ("coil_radius" in thermal_names(p)) == enters, opts


def test_the_cached_response_follows_the_coil_radius():
    p = TRUE.replace(heat_loss_model="natural")
    run = truth_runs(lambda x, P, Ta: thermal.state_rhs(p, list(x), P, Ta))[0]
    T1, _ = thermal_response(p, run, 298.0)
    T2, _ = thermal_response(p.replace(coil_radius=p.coil_radius * 1.1), run, 298.0)
    assert np.max(np.abs(T2 - T1)) > 0.1
