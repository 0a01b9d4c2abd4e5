"""A length sensor that lags, told to the estimator (the lagged contraction as a state), and a
supply limit told to the controllers. The plants are the library plant behind the wrappers of
:mod:`tcp_muscle.runtime.sensors`, run through ``TrackingSettings(plant=obj)``; seeds fixed."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tcp_muscle.controllers.estimator import EKF, EKFSettings, length_lag_weights
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.experiments.loop import TrackingSettings, run_experiment
from tcp_muscle.model import presets
from tcp_muscle.runtime.library_plant import LibraryPlant
from tcp_muscle.runtime.sensors import LaggedLength, SupplyLimit

P = presets.paper_3x3()
T_AMB = 298.15
#: the estimator the loop makes (make_controller's overrides)
LOOP_EKF = {"heat_disturbance": True, "q_F": 3e-4, "q_d": 0.02, "q_T_rel": 0.5}


def library(load: float = 0.981, seed: int = 0) -> LibraryPlant:
    return LibraryPlant(P, {"T": T_AMB, "T_amb": T_AMB, "F_load": load},
                        noise={"length": 1e-5}, seed=seed)


def run(controller: str, plant, **kw) -> dict:
    return run_experiment(TrackingSettings(controller=controller, plant=plant, **kw), png=False)


# ------------------------------------------------------------------------------ the filter
def test_lag_weights_are_the_ramp_solution():
    """The one-sample weights against the closed-form response of tau y' = u - y to a ramp
    u = u0 + r t from y0: y(t) = u(t) - r tau + (y0 - u0 + r tau) exp(-t / tau); a constant
    input is the ramp with r = 0."""
    for dt, tau in ((0.2, 0.5), (0.2, 1.0), (0.05, 3.0), (0.2, 0.01)):
        a, w0, w1 = length_lag_weights(dt, tau)
        assert a + w0 + w1 == pytest.approx(1.0, abs=1e-15)
        for u0, r, y0 in ((0.1, 0.0, -0.05), (0.02, 0.3, 0.0), (-0.1, -0.2, 0.04)):
            y = y0
            for k in range(25):
                y = a * y + w0 * (u0 + r * k * dt) + w1 * (u0 + r * (k + 1) * dt)
            t = 25 * dt
            exact = u0 + r * t - r * tau + (y0 - u0 + r * tau) * math.exp(-t / tau)
            assert y == pytest.approx(exact, abs=1e-12)


def test_lagged_state_follows_a_constant_input():
    """At rest at ambient with no power the muscle's contraction c(T_amb, F) is constant;
    the filter's lagged contraction, started elsewhere, relaxes to it as c + (c_s0 - c)
    exp(-t / tau) (the closed form of a first-order lag of a constant input), sample by
    sample, while the core stays at ambient."""
    tau, dt = 0.8, 0.2
    ekf = EKF(P, T0=T_AMB, F0=0.981, dt=dt, length_sensor_lag=tau, T_amb=T_AMB)
    i = ekf.i_length
    c = float(prediction(P).contraction(T_AMB, 0.981))
    x, cov = ekf.x.copy(), ekf.P.copy()
    x[i] = c + 0.02
    for k in range(1, 16):
        x, cov = ekf._propagate(x, cov, 0.0, T_AMB)
        assert x[0] == pytest.approx(T_AMB, abs=1e-9)
        assert x[i] == pytest.approx(c + 0.02 * math.exp(-k * dt / tau), abs=1e-12)


@pytest.mark.parametrize("two_node", [False, True])
def test_lagged_state_jacobian_matches_finite_differences(two_node):
    """The time update's Jacobian (the lagged contraction's row included) against central
    differences of the step itself, while heating, for the three-state filter on one node and
    with a two-node model and a lagging thermometer."""
    import dataclasses

    from tcp_muscle.model import thermal

    p = P
    kw = {}
    if two_node:
        p = dataclasses.replace(P, thermal_nodes="two", core_fraction=0.5,
                                internal_conductance=4.0 * thermal.conductance(P))
        kw = {"T_sensor_lag": 1.5, "T_sensor_at": "surface"}
    ekf = EKF(p, T0=330.0, F0=1.2, length_sensor_lag=0.6, **(LOOP_EKF | kw))
    x = ekf.x.copy()
    x[0] += 5.0                                   # the core hotter than the other states
    x[ekf.i_length] += 0.01
    _, Fm, _ = ekf._step_jac(x, 2.5, T_AMB)
    i = ekf.i_length
    steps = {0: 1e-3, 1: 1e-5, 2: 1e-4, i: 1e-6}
    for j in range(ekf.n):
        h = steps.get(j, 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        num = (ekf._step_jac(xp, 2.5, T_AMB)[0][i] - ekf._step_jac(xm, 2.5, T_AMB)[0][i]) / (2 * h)
        assert Fm[i, j] == pytest.approx(num, rel=1e-5, abs=1e-9), j


def test_lag_zero_adds_no_state():
    """Without a told length lag the filter's state and covariance keep their size (three
    states, five with a two-node model and a lagging thermometer) and its estimate has no
    lagged contraction; a told lag adds exactly one state, started at the contraction at
    rest."""
    base = EKF(P, T0=T_AMB, F0=0.981, **LOOP_EKF)
    zero = EKF(P, T0=T_AMB, F0=0.981, length_sensor_lag=0.0, **LOOP_EKF)
    told = EKF(P, T0=T_AMB, F0=0.981, length_sensor_lag=0.5, **LOOP_EKF)
    assert base.n == zero.n == 3 and zero.x.shape == (3,) and zero.P.shape == (3, 3)
    assert zero.i_length is None and "c_sensor" not in zero.estimate
    assert told.n == 4 and told.x.shape == (4,) and told.P.shape == (4, 4)
    assert told.estimate["c_sensor"] == pytest.approx(
        float(prediction(P).contraction(T_AMB, 0.981)), abs=1e-12)
    # the MPC's view (thermal nodes and d) does not hold the sensor's state
    assert told.estimate["z"].shape == base.estimate["z"].shape
    assert told.estimate["cov_zd"].shape == base.estimate["cov_zd"].shape
    np.testing.assert_array_equal(zero.x, base.x)
    np.testing.assert_array_equal(zero.P, base.P)


def test_length_lag_setting_is_checked():
    with pytest.raises(ValueError, match=r"length_sensor_lag = -0.5 s is out of range"):
        EKFSettings(length_sensor_lag=-0.5)
    with pytest.raises(ValueError, match=r"length_sensor_lag = nan"):
        TrackingSettings(plant="library", length_sensor_lag=math.nan).check()


# ------------------------------------------------------------------------------ the loop
@pytest.fixture(scope="module")
def lag_runs() -> dict:
    """Standard scenario to 150 s (its untold load step at 120 s included), MPC, length only:
    the nominal plant, and a 1 s length lag untold, told as a lag and told as a 1 s delay."""
    out = {"nominal": run("mpc", library(), duration=150.0)}
    for name, kw in (("untold", {}), ("told", {"length_sensor_lag": 1.0}),
                     ("as delay", {"sensor_delay": 1.0})):
        out[name] = run("mpc", LaggedLength(library(), 1.0), duration=150.0, **kw)
    return out


def test_told_length_lag_recovers_the_nominal_rmse(lag_runs):
    """Told, the 1 s lag costs at most 5 % of the nominal RMSE (measured 1.01x) and the
    estimate stays consistent; untold it costs more and reads inconsistent, and told as a
    delay it is worse than untold."""
    nom = lag_runs["nominal"]["rmse"]
    told, untold, delay = (lag_runs[k]["rmse"] for k in ("told", "untold", "as delay"))
    assert told <= 1.05 * nom
    assert told < untold < delay
    assert lag_runs["told"]["estimator_consistent"] is True
    assert lag_runs["untold"]["estimator_consistent"] is False
    assert lag_runs["told"]["estimator"]["length_sensor_lag_s"] == 1.0
    # the load step is still found through the lag
    assert lag_runs["told"]["estimator"]["load_jumps_detected"] == 1


def test_length_only_pid_says_it_is_not_told():
    """The length-only PID has no estimator: a told length lag is named as not used."""
    s = run("pid", LaggedLength(library(), 0.5), duration=5.0, length_sensor_lag=0.5)
    assert any(w.startswith("length_sensor_lag = 0.5 s not used") for w in s["warnings"])
    s = run("pid", LaggedLength(library(), 0.5), duration=5.0, length_sensor_lag=0.5,
            use_temperature=True)
    assert not any("length_sensor_lag" in w for w in s["warnings"])


def test_track_sensor_length_lag(tmp_path, capsys):
    """``track --plant-length-lag 1 --sensor-length-lag 1`` tells the estimator (the RMSE
    falls against the untold run, the summary records it); a negative lag is a one-line
    error naming the flag."""
    from tcp_muscle.cli import main

    rmse = {}
    for name, extra in (("untold", []), ("told", ["--sensor-length-lag", "1"])):
        rc = main(["track", "--plant", "library", "--scenario", "step", "--duration", "40",
                   "--plant-length-lag", "1", *extra, "--out", str(tmp_path / name)])
        assert rc == 0
        rmse[name] = json.loads(capsys.readouterr().out)["rmse"]
    assert rmse["told"] < rmse["untold"]
    s = json.loads((tmp_path / "told" / "summary.json").read_text())
    assert s["estimator"]["length_sensor_lag_s"] == 1.0
    rc = main(["track", "--sensor-length-lag", "-1", "--duration", "1", "--out",
               str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert rc == 2 and "--sensor-length-lag -1.0" in err and "Traceback" not in err


# ------------------------------------------------------------------------------ supply limit
@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_told_supply_limit_gives_consistent_estimates(controller):
    """A 2.5 W supply (the top holds need more): untold, the controllers' models believe in
    powers the plant never got and the estimate reads inconsistent; told, their P_max is the
    supply's, the estimate is consistent and the summary names the supply as the limit of
    the unreachable holds, with the power sat at it ("followed as closely as the limits
    permit"). The standard scenario to 70 s: its top hold (+0.04 from 35 s) inside."""
    from tcp_muscle.experiments.loop import FOLLOWED

    untold = run(controller, SupplyLimit(library(), 2.5), duration=70.0)
    told = run(controller, SupplyLimit(library(), 2.5), duration=70.0, supply_limit=2.5)
    assert untold["estimator_consistent"] is False
    assert told["estimator_consistent"] is True
    assert told["P_max"] == 2.5 < untold["P_max"] and told["supply_limit_told"] == 2.5
    assert "told to the controller" in told["reachability_limits"]
    w = [x for x in told["warnings"] if x.startswith("unreachable reference: above")]
    assert w and all("the plant's supply limit 2.5 W allows" in x for x in w)
    assert any(FOLLOWED in x for x in w)
    assert told["rmse"] < untold["rmse"]


def test_power_limit_too_low_for_t_max_is_unreachable():
    """A P_max (here through a told supply, no plant limit) below the power that holds the top
    holds' temperature makes them unreachable, named as the power limit (the steady
    reachability used to ignore P_max)."""
    pr = prediction(P)
    assert T_AMB + 2.5 / pr.G < 393.15 - 15.0       # 2.5 W holds about 376 K
    s = run("pid", library(), duration=70.0, supply_limit=2.5)
    assert s["reference_reachable"] is False and "P_max_plant" not in s
    assert any("the power limit P_max = 2.5 W allows" in x for x in s["warnings"])


def test_track_supply_limit_flag(tmp_path, capsys):
    """``track --supply-limit`` reaches the controller (P_max in the summary; V_max with a
    voltage drive), a bad value is a one-line error naming the flag."""
    from tcp_muscle.cli import main

    rc = main(["track", "--plant", "library", "--scenario", "step", "--duration", "10",
               "--plant-supply-limit", "2.5", "--supply-limit", "2.5", "--out",
               str(tmp_path / "a")])
    assert rc == 0
    capsys.readouterr()
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["P_max"] == 2.5 and s["supply_limit_told"] == 2.5
    s = run("mpc", "library", duration=10.0, drive="voltage", supply_limit=4.0,
            plant_sensors={"supply_limit": 4.0})
    assert s["V_max"] == 4.0 and s["supply_limit_told"] == 4.0 and s["max_voltage"] <= 4.0
    assert "its V_max is at most that" in s["reachability_limits"]
    rc = main(["track", "--supply-limit", "0", "--duration", "1", "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert rc == 2 and "--supply-limit 0.0" in err and "Traceback" not in err


# ------------------------------------------------------------------------------ campaign
def test_campaign_controller_tells_the_length_lag(tmp_path):
    """``length_sensor_lag`` of a ``[[controller]]`` reaches the run's settings and its
    TrackingSettings; a controller without it has no such key, so its runs keep their ids
    (the key was added later); a negative lag is refused naming the key."""
    from tcp_muscle.experiments.campaign import load_spec
    from tcp_muscle.experiments.campaign.run import settings_to_tracking
    from tcp_muscle.experiments.campaign.spec import SpecError

    text = """
[campaign]
name = "lag"

[plant]
kind = "library"

[[controller]]
name = "plain"
type = "mpc"

[[controller]]
name = "told"
type = "mpc"
length_sensor_lag = {lag}

[[scenario]]
name = "step"
duration = 2.0
"""
    (tmp_path / "a.toml").write_text(text.format(lag=0.5))
    runs = {r.controller: r for r in load_spec(tmp_path / "a.toml").runs}
    assert "length_sensor_lag" not in runs["plain"].settings["controller"]
    assert runs["told"].settings["controller"]["length_sensor_lag"] == 0.5
    assert settings_to_tracking(runs["told"].settings).length_sensor_lag == 0.5
    assert settings_to_tracking(runs["plain"].settings).length_sensor_lag == 0.0
    (tmp_path / "b.toml").write_text(text.format(lag=-1.0))
    with pytest.raises(SpecError, match=r"length_sensor_lag"):
        load_spec(tmp_path / "b.toml")
