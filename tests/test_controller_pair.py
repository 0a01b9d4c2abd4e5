"""The antagonistic pair: the pulley joint against the closed form of a damped oscillator,
its parameter checks, and the pair under two controller FMUs at rest (torque balance, the
kinematic angle) and under mirrored references (a mirrored angle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import pulley as pl

J = pl.Pulley(r=0.01, J=2e-4, b=2e-3, k=40.0, F_pre=1.0, L_ref=(0.11, 0.11))


def test_the_joint_with_held_lengths_is_the_damped_oscillator():
    """Both tendons taut, the lengths held: J th'' + b th' + 2 k r^2 th = r k (s1 - s2),
    s_i the muscles' shortenings; the closed-form underdamped response from rest."""
    L = (0.108, 0.1105)                              # muscle 1 shortened 2 mm, 2 lengthened
    wn2 = 2 * J.k * J.r**2 / J.J
    th_inf = J.r * J.k * ((J.L_ref[0] - L[0]) - (J.L_ref[1] - L[1])) / (J.J * wn2)
    a = J.b / (2 * J.J)
    wd = math.sqrt(wn2 - a * a)
    for h in (0.05, 0.2, 1.0):
        th, om = pl.step(J, np.zeros(2), L, h)
        e = math.exp(-a * h)
        want = th_inf * (1 - e * (math.cos(wd * h) + a / wd * math.sin(wd * h)))
        want_om = th_inf * e * (wn2 / wd) * math.sin(wd * h)
        assert th == pytest.approx(want, rel=1e-8, abs=1e-12)
        assert om == pytest.approx(want_om, rel=1e-7, abs=1e-10)
    assert pl.rest_angle(J, L) == pytest.approx(th_inf, rel=1e-12)
    F1, F2 = pl.tendon_forces(J, th_inf, L)
    assert F1 == pytest.approx(F2, rel=1e-12)            # torque balance at rest


def test_a_slack_tendon_pulls_nothing():
    F1, F2 = pl.tendon_forces(J, 0.0, (0.11 + 2 * J.F_pre / J.k, 0.11))
    assert F1 == 0.0 and F2 == J.F_pre


@pytest.mark.parametrize("field, value", [("r", 0.0), ("J", -1.0), ("k", math.nan),
                                          ("b", -0.1), ("F_pre", math.inf)])
def test_bad_joint_parameters_are_refused_by_name(field, value):
    kw = {**dict(r=0.01, J=2e-4, b=2e-3, k=40.0, F_pre=1.0, L_ref=(0.11, 0.11)), field: value}
    with pytest.raises(ValueError, match=f"pulley {field} = "):
        pl.Pulley(**kw)


def test_a_tendon_stiffer_than_the_muscle_is_refused():
    from tcp_muscle.experiments.antagonistic import run_pair

    with pytest.raises(ValueError, match=r"tendon stiffness k = 500.0 N/m: allowed: \(0, "):
        run_pair(1.0, [lambda t: 0 * t, lambda t: 0 * t], k=500.0)


def _step(a: float, b: float, t_switch: float = 20.0):
    return lambda t: np.where(np.asarray(t) < t_switch, a, b)


@pytest.fixture(scope="module")
def pair_runs(tmp_path_factory):
    from tcp_muscle.experiments.antagonistic import run_pair

    td = tmp_path_factory.mktemp("pair")
    refs = [_step(-0.05, 0.02), _step(-0.03, -0.08)]
    a = run_pair(40.0, refs, workdir=td)
    b = run_pair(40.0, refs[::-1], workdir=td)
    return a, b


def test_the_pair_at_rest_balances_and_sits_at_the_kinematic_angle(pair_runs):
    """At the end of each plateau: the tendons' forces equal (no torque left), the angle the
    one the muscles' true contractions give, each muscle at its reference."""
    from tcp_muscle.controllers.prediction import prediction
    from tcp_muscle.model import presets

    rows, _ = pair_runs
    L0 = prediction(presets.paper_3x3()).L0              # the fabricated length [m]
    r = 0.01
    for k in (99, 199):                              # 19.8 s and 39.8 s
        assert rows["F1"][k] == pytest.approx(rows["F2"][k], abs=1e-6)
        kin = L0 * (rows["c1"][k] - rows["c2"][k]) / (2 * r)
        assert rows["theta"][k] == pytest.approx(kin, abs=1e-6)
        assert rows["c1"][k] == pytest.approx(rows["ref1"][k], abs=1e-4)
        assert rows["c2"][k] == pytest.approx(rows["ref2"][k], abs=1e-4)
    assert rows["theta"][199] > 0.4                   # muscle 1 shortened: positive angle


def test_mirrored_references_mirror_the_joint(pair_runs):
    a, b = pair_runs
    assert np.allclose(a["theta"], -b["theta"], rtol=0, atol=1e-9)
    assert np.allclose(a["F1"], b["F2"], rtol=0, atol=1e-9)
    assert np.allclose(a["P1"], b["P2"], rtol=0, atol=1e-9)


def test_the_pair_is_the_same_on_fmi_2(pair_runs, tmp_path):
    """The FMI 2.0 builds of the muscle and the controller give the FMI 3.0 pair."""
    from tcp_muscle.experiments.antagonistic import run_pair

    a, _ = pair_runs
    refs = [_step(-0.05, 0.02), _step(-0.03, -0.08)]
    b = run_pair(24.0, refs, fmi_version=2, workdir=tmp_path)
    for key in ("theta", "F1", "F2", "P1", "P2", "T1", "T2"):
        assert np.allclose(b[key], a[key][:len(b[key])], rtol=0, atol=1e-12), key
