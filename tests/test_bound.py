"""The tracking bound (controllers/bound.py): the offline optimum of a closed-loop run.

Independent checks: a held steady state gives zero error (closed form from the library's
equilibrium); the bound's power sequence replayed on the library plant reproduces its RMSE;
no feasible power sequence (the PID's, seeded random ones) does better; the limits hold; the
causal bound is never below the clairvoyant one; and the MPC sits on the causal bound.
"""

import numpy as np
import pytest

from tcp_muscle.controllers.bound import tracking_bound
from tcp_muscle.experiments.loop import run_tracking
from tcp_muscle.experiments.scenarios import piecewise, scenario
from tcp_muscle.model import coil_equilibrium, presets, thermal
from tcp_muscle.runtime.library_plant import LibraryPlant

P = presets.paper_3x3()
F0 = 0.981
DT = 0.2


def replay(powers, reference, load_steps=(), F=F0, T0=298.15):
    """RMSE of an open-loop power sequence on the library plant, sampled as the loop does."""
    pl = LibraryPlant(P, {"T": T0, "F_load": F})
    steps = sorted(load_steps)
    err, Tmax = [], T0
    for k, Pk in enumerate(powers):
        t = k * DT
        for ts, Fs in steps:
            if t >= ts - 1e-9:
                F = Fs
        pl.set_inputs(F_load=F)
        err.append(pl.read("contraction")["contraction"] - float(reference(np.array([t]))[0]))
        pl.set_inputs(P_heat=float(Pk))
        pl.step(DT)
        Tmax = max(Tmax, pl.T)
    return float(np.sqrt(np.mean(np.square(err)))), Tmax


@pytest.fixture(scope="module")
def short_case():
    ref = piecewise([(0.0, -0.09), (3.0, -0.03), (12.0, -0.06)], name="short")
    steps = [(8.0, 1.5 * F0)]
    causal = tracking_bound(P, ref, 20.0, DT, F0, steps)
    clair = tracking_bound(P, ref, 20.0, DT, F0, steps, mode="clairvoyant")
    return ref, steps, causal, clair


def test_held_steady_state_has_zero_bound():
    T_star = 360.0
    c_star = coil_equilibrium(P, T_star, F0).contraction
    ref = piecewise([(0.0, c_star)])
    b = tracking_bound(P, ref, 10.0, DT, F0, T0=T_star)
    assert b.rmse < 1e-7
    # the optimal power is the steady power of the lumped capacitance at T_star
    P_hold = thermal.power_for_temperature(P, T_star, 298.15)
    assert np.allclose(b.P[:-1], P_hold, rtol=1e-4)


def test_replayed_bound_reproduces_its_rmse(short_case):
    ref, steps, causal, clair = short_case
    for b in (causal, clair):
        rmse, _ = replay(b.P, ref, steps)
        assert rmse == pytest.approx(b.rmse, rel=1e-4, abs=1e-8)


def test_no_feasible_sequence_beats_the_clairvoyant_bound(short_case):
    ref, steps, causal, clair = short_case
    assert clair.rmse <= causal.rmse + 1e-9
    rng = np.random.default_rng(1)
    n = len(clair.P)
    tries = [np.clip(clair.P + rng.normal(0, 0.3, n), 0, 1.5) for _ in range(3)]
    tries += [rng.uniform(0, 1.5, n), np.full(n, 1.2)]
    for seq in tries:
        rmse, Tmax = replay(seq, ref, steps)
        assert Tmax < 393.15
        assert rmse >= clair.rmse * (1 - 1e-6)
    pid = run_tracking("pid", reference=ref, duration=20.0, load_steps=steps, plant="library",
                       noise_length=0.0, png=False, return_trace=True)
    rmse, _ = replay(pid["_trace"].P, ref, steps)
    assert rmse == pytest.approx(pid["rmse"], rel=1e-6)
    assert pid["rmse"] >= causal.rmse


def test_limits_hold_on_an_unreachable_reference():
    sc = scenario("unreachable")
    b = tracking_bound(P, sc.reference, sc.duration, DT, sc.load)
    P_max = 1.5 * thermal.power_for_temperature(P, 393.15, 298.15)
    assert b.T.max() <= 393.15 + 1e-6
    assert b.T.max() > 392.0                   # the limit is what stops it
    assert b.P.min() >= -1e-9 and b.P.max() <= P_max + 1e-9


def test_mpc_sits_on_the_causal_bound():
    s = run_tracking("mpc", "standard", duration=60.0, plant="library", png=False,
                     bound=True)
    pid = run_tracking("pid", "standard", duration=60.0, plant="library", png=False)
    assert s["rmse_bound"] > 0
    assert 0.98 <= s["rmse_over_replanning"] <= 1.02
    assert s["rmse_over_bound"] >= 1.0
    assert pid["rmse"] > 1.5 * s["rmse_bound"]


@pytest.mark.parametrize("kw, name", [({"mode": "oracle"}, "mode"), ({"dt": 0.5}, "dt"),
                                      ({"duration": 0.05}, "duration")])
def test_bad_arguments_name_the_parameter(kw, name):
    args = {"duration": 5.0, **kw}
    with pytest.raises(ValueError, match=name):
        tracking_bound(P, piecewise([(0.0, -0.05)]), **args)
