"""The tracking bound and the reachability warnings under a voltage limit: the power cap
V_max^2 / R(T, c) that falls as the muscle warms."""

from __future__ import annotations

import numpy as np
import pytest

from tcp_muscle.controllers.bound import tracking_bound
from tcp_muscle.controllers.drive import default_voltage_limit, voltage_limited_temperature
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.controllers.schedule import load_at
from tcp_muscle.controllers.settings import default_power_limit
from tcp_muscle.experiments.loop import TrackingSettings, run_experiment
from tcp_muscle.experiments.scenarios import scenario
from tcp_muscle.model import coil_equilibrium, electrical, presets, thermal

P = presets.paper_3x3()
T_AMB, T_MAX = 298.15, 393.15
SC = scenario("standard", 40.0)


def _bound(V_max=None):
    return tracking_bound(P, SC.reference, SC.duration, 0.2, SC.load, SC.load_steps,
                          V_max=V_max)


@pytest.mark.slow
def test_bound_power_stays_within_the_voltage_cap_and_the_bound_rises():
    free = _bound()
    capped = _bound(3.0)
    pr = prediction(P)
    F = np.array([load_at(float(t), SC.load, SC.load_steps) for t in capped.time])
    R = np.array([float(electrical.resistance(P, T, float(pr.contraction(T, f))))
                  for T, f in zip(capped.T, F, strict=True)])
    ratio = capped.P * R / 9.0
    assert np.max(ratio) <= 1.0 + 1e-7
    assert np.max(ratio) > 0.999                 # the cap binds somewhere
    # a tighter limit can only worsen the best tracking
    assert capped.rmse > free.rmse * 1.5
    # a limit that never binds changes nothing
    loose = _bound(default_voltage_limit(P, default_power_limit(P, T_MAX, T_AMB), T_MAX))
    assert loose.rmse == pytest.approx(free.rmse, rel=1e-6)


@pytest.mark.parametrize("V_max", [1.0, 2.5, 3.0])
def test_voltage_limited_temperature_balances_joule_heat_and_loss(V_max):
    F = 0.981
    T = voltage_limited_temperature(P, V_max, F, T_AMB, T_MAX)
    assert T_AMB < T < T_MAX
    # at that temperature the voltage heats with exactly the power that holds it, computed
    # here from the library's own equilibrium (not the controllers' prediction)
    c = coil_equilibrium(P, T, F).contraction
    joule = V_max**2 / float(electrical.resistance(P, T, c))
    assert joule == pytest.approx(float(thermal.power_for_temperature(P, T, T_AMB)), rel=1e-7)


def test_voltage_limited_temperature_is_the_cap_when_the_voltage_suffices():
    assert voltage_limited_temperature(P, 50.0, 0.981, T_AMB, T_MAX) == T_MAX


@pytest.mark.slow
def test_summary_names_the_voltage_limit_when_it_makes_the_reference_unreachable():
    s = run_experiment(TrackingSettings(controller="pid", plant="library", drive="voltage",
                                        V_max=2.0, duration=40.0))
    msgs = [w for w in s["warnings"] if w.startswith("unreachable reference: above")]
    assert msgs and all("the voltage limit V_max = 2 V" in w for w in msgs)
    steps = [w for w in s["warnings"] if w.startswith("reference step at")]
    assert steps and all("V <= 2 V" in w for w in steps)
    free = run_experiment(TrackingSettings(controller="pid", plant="library", duration=40.0))
    assert not any("unreachable reference: above" in w for w in free["warnings"])
