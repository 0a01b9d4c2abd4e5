"""identify with the thermal options' parameters: the natural heat loss's emissivity against
its convection factor (nearly collinear over a small temperature span), and the two-node
structure with natural heat loss. The truths are integrated here (scipy's LSODA on
``thermal.state_rhs`` of the true parameter set, :func:`tests.test_identify_truths.truth_runs`)
with noise."""

from __future__ import annotations

import numpy as np
import pytest

from tcp_muscle.identification.identify import identify
from tcp_muscle.identification.structures import compare, fit_names
from tcp_muscle.model import thermal

from .test_identify_truths import MOVED, START, TRUE, truth_runs


def within(f, name, true, rel):
    v, s = f.value(name), f.stderr(name)
    assert abs(v - true) <= 3 * s and abs(v / true - 1) <= rel, (name, v, true, s)


def test_structures_fit_only_parameters_with_an_effect():
    asked = ("h_conv", "emissivity", "specific_heat", "core_fraction", "T0")
    assert fit_names("one-linear", asked) == ("h_conv", "specific_heat", "T0")
    assert fit_names("one-natural", asked) == ("convection_factor", "emissivity",
                                               "specific_heat", "T0")
    assert fit_names("two-linear", asked) == ("h_conv", "specific_heat", "core_fraction", "T0",
                                              "internal_conductance")
    assert fit_names("two-natural", asked) == ("convection_factor", "emissivity",
                                               "specific_heat", "core_fraction", "T0",
                                               "internal_conductance")


@pytest.mark.slow
def test_emissivity_and_convection_factor_over_a_small_span_warn():
    # the rope's convection and the grey body (the coil's envelope loses less: a larger span)
    q = TRUE.replace(heat_loss_model="natural", convection_factor=1.3, emissivity=0.8,
                     convection_geometry="rope", radiation_view="none")
    small = [(0.3, [(5.0, 0.4), (60.0, 0.0)]), (1.0, [(5.0, 0.5), (70.0, 0.2)])]
    runs = truth_runs(lambda x, P, Ta: thermal.state_rhs(q, list(x), P, Ta), schedules=small)
    assert max(float(np.ptp(r.T)) for r in runs) < 20.0        # a span of about 15 K
    start = q.replace(convection_factor=1.0, emissivity=0.9, specific_heat=START.specific_heat)
    ident = identify(runs, start, fit=("convection_factor", "emissivity", "specific_heat", "T0"))
    flagged = [w for w in ident.warnings if {"convection_factor", "emissivity"}
               <= set(w.parameters)]
    assert flagged and flagged[0].kind in ("correlation", "identifiability")
    assert "every parameter is determined" not in ident.text()
    # the combination the data do fix is the heat loss: the specific heat is still recovered
    within(ident.fit, "specific_heat", q.specific_heat, 0.01)


@pytest.mark.slow
def test_two_node_natural_truth_recovers_conductance_and_split():
    q = TRUE.replace(thermal_nodes="two", heat_loss_model="natural", convection_factor=1.3,
                     core_fraction=0.6, internal_conductance=0.08)
    runs = truth_runs(lambda x, P, Ta: thermal.state_rhs(q, list(x), P, Ta), nodes=2)
    ident = compare(runs, START, structures=("one-linear", "two-natural"))
    sec = ident.extra["structures"]
    assert sec["chosen"] == "two-natural"
    assert ident.params.thermal_nodes == "two" and ident.params.heat_loss_model == "natural"
    assert {w.kind for w in ident.warnings} <= {"correlation"}, [w.line() for w in ident.warnings]
    for name in MOVED[1:] + ("convection_factor", "core_fraction", "internal_conductance"):
        within(ident.fit, name, getattr(q, name), 0.01)
