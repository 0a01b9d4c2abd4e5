"""Self-sensing and the voltage drive in the controllers: the resistance's measurement model
against finite differences of the library, the temperature read from the resistance against
the model's closed-form inverse, refused settings, the voltage limit at every sample, and the
closed loop without a thermocouple against the same loop with one (library plant and the
voltage-driven FMU; same plant, same noise seed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.controllers.drive import VoltageDrive, default_voltage_limit
from tcp_muscle.controllers.estimator import EKF
from tcp_muscle.experiments.loop import TrackingSettings, make_plant, run_experiment
from tcp_muscle.model import coil_equilibrium, electrical, presets, thermal

P = presets.paper_3x3()
#: touching turns short part of a coating: the resistance falls with the contraction
P_CONTACT = P.replace(R_contraction=-0.5)
T_MAX = 393.15


def _library_resistance(p, T, F):
    """R(T, c) with c from the library's own coil equilibrium (not the controllers' unrolled
    Newton)."""
    return electrical.resistance(p, T, coil_equilibrium(p, T, F).contraction)


@pytest.mark.parametrize("T, F", [(300.0, 0.981), (360.0, 1.4), (390.0, 0.5)])
def test_resistance_measurement_jacobian_matches_finite_differences(T, F):
    ekf = EKF(P_CONTACT, use_resistance=True)
    R, J = ekf.h_resistance(T, F)
    J = np.asarray(J).ravel()
    hT, hF = 1e-3, 1e-4
    fd = [(_library_resistance(P_CONTACT, T + hT, F) - _library_resistance(P_CONTACT, T - hT, F))
          / (2 * hT),
          (_library_resistance(P_CONTACT, T, F + hF) - _library_resistance(P_CONTACT, T, F - hF))
          / (2 * hF)]
    assert float(R) == pytest.approx(_library_resistance(P_CONTACT, T, F), rel=1e-10)
    assert J[0] == pytest.approx(fd[0], rel=1e-6)
    assert J[1] == pytest.approx(fd[1], rel=1e-6)
    # the contraction term is what makes R depend on the load
    assert abs(J[1]) > 0.05


def test_the_estimate_from_resistance_is_the_models_inverse():
    """Held at a steady state, an EKF that measures length and resistance (no thermocouple)
    settles on the temperature the closed-form inverse of R(T, c) gives for the measured
    resistance and contraction."""
    T_true, F = 360.0, 0.981
    st = coil_equilibrium(P_CONTACT, T_true, F)
    R = float(electrical.resistance(P_CONTACT, T_true, st.contraction))
    ekf = EKF(P_CONTACT, T0=300.0, F0=F, use_resistance=True, heat_disturbance=True)
    P_hold = float(thermal.power_for_temperature(P_CONTACT, T_true, 298.15))
    for _ in range(100):
        est = ekf.update({"length": st.length, "R": R})
        ekf.predict(P_hold)
    T_inv = float(electrical.temperature_from_resistance(P_CONTACT, R, st.contraction))
    assert T_inv == pytest.approx(T_true, abs=1e-9)
    assert est["T"] == pytest.approx(T_inv, abs=0.02)


@pytest.mark.parametrize("kw, match", [
    (dict(drive="voltage", V_max=-1.0), r"V_max = -1.0 V is out of range; allowed: \(0, inf\) V"),
    (dict(drive="voltage", V_max=0.0), r"V_max = 0.0 V is out of range"),
    (dict(drive="voltage", V_max=math.nan), r"V_max = nan V is out of range"),
    (dict(V_max=3.0), r"V_max = 3.0 V with drive = 'power'"),
    (dict(noise_resistance=-0.1), r"noise_resistance = -0.1 Ohm is out of range; allowed: "
                                  r"\[0, inf\) Ohm"),
    (dict(drive="current"), r"drive = 'current' is unknown; allowed: power, voltage"),
    (dict(measure_resistance=True, use_temperature=True), r"choose one"),
    (dict(measure_resistance=True, params=P.replace(alpha_R=0.0)), r"'alpha_R' = 0.0"),
])
def test_bad_settings_are_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        TrackingSettings(plant="library", **kw).check()


def test_bad_estimator_and_drive_values_are_refused_by_name():
    with pytest.raises(ValueError, match=r"sigma_R_meas = -0.001 Ohm is out of range; "
                                         r"allowed: \(0, inf\) Ohm"):
        EKF(P, use_resistance=True, sigma_R_meas=-1e-3)
    with pytest.raises(ValueError, match=r"V_max = -2.0 V is out of range"):
        VoltageDrive(P, -2.0)


@pytest.mark.parametrize("argv, msg", [
    (["--drive", "voltage", "--voltage-max", "-1"], "--voltage-max: V_max = -1.0 V"),
    (["--measure", "resistance", "--noise-resistance", "-0.5"],
     "--noise-resistance: noise_resistance = -0.5 Ohm"),
])
def test_cli_refuses_bad_drive_settings(argv, msg, tmp_path, capsys):
    from tcp_muscle.cli.main import main

    rc = main(["track", "--plant", "library", *argv, "--duration", "1", "--out",
               str(tmp_path / "x")])
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_self_sensing_plant_measures_no_temperature():
    pl = make_plant("library", P, 298.15, 298.15, 0.981, 1e-5, 0, drive="voltage",
                    measure_resistance=True, noise_resistance=2e-3)
    pl.set_inputs(V=4.0)
    m = pl.step(0.2)
    assert "T" not in m and "R" in m
    T = pl.read("T")["T"]
    # the reported resistance is the model's at the plant's state, to the noise
    assert m["R"] == pytest.approx(float(electrical.resistance(P, T, m["contraction"])),
                                   abs=1e-2)


def test_default_voltage_limit_heats_with_the_power_limit_at_T_max():
    V = default_voltage_limit(P, 4.0, T_MAX)
    assert V**2 / float(electrical.resistance(P, T_MAX, 0.0)) == pytest.approx(4.0, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_voltage_limit_holds_at_every_sample(controller):
    """A voltage limit that binds (3 V, where the power limit needs about 4.5 V): every sample's
    voltage is within it, and it is reached (so the test can fail)."""
    s = run_experiment(TrackingSettings(controller=controller, plant="library", drive="voltage",
                                        V_max=3.0, duration=40.0), return_trace=True)
    V = s["_trace"].V
    assert s["status"] == "ok"
    assert V is not None and V.size == 200
    assert np.all(V <= 3.0)
    assert np.max(V) == pytest.approx(3.0, rel=1e-9)
    assert s["voltage_violations"] == 0
    # the power planned while the limit binds is what 3 V gives at the model's resistance
    assert np.all(s["_trace"].P <= 9.0 / float(electrical.resistance(P, 298.15, 0.0)) + 1e-9)


def _loop(plant, **kw):
    s = run_experiment(TrackingSettings(controller="mpc", plant=plant, drive="voltage", seed=0,
                                        **kw), return_trace=True)
    assert s["status"] == "ok", s.get("error")
    return s


@pytest.mark.slow
@pytest.mark.parametrize("plant, duration", [
    pytest.param("library", None, marks=pytest.mark.long), ("fmu", 130.0)])
def test_self_sensing_tracks_as_well_as_a_thermocouple(plant, duration):
    """Standard scenario, voltage drive: with the resistance and no thermocouple the MPC holds
    T below T_max and tracks within 1.1x the RMSE it reaches with a thermocouple (same plant,
    same noise seed); the voltage stays within its limit. On the FMU to 10 s after the load
    step; the whole scenario on the library plant (the same model; ``long``: the FMU's run
    covers the property in the plain test command, within 4e-5 of the library's ratio)."""
    kw = {} if duration is None else {"duration": duration}
    tc = _loop(plant, use_temperature=True, **kw)
    sr = _loop(plant, measure_resistance=True, **kw)
    for s in (tc, sr):
        assert s["limit_violations"] == 0
        assert s["max_temperature"] < T_MAX
        assert s["voltage_violations"] == 0
        assert np.all(s["_trace"].V <= s["V_max"])
    assert sr["rmse"] <= 1.1 * tc["rmse"]
    # the estimate from the resistance follows the plant's temperature
    tr = sr["_trace"]
    assert np.max(np.abs(tr.T_est[25:] - tr.T[25:])) < 1.5


@pytest.mark.slow
def test_mpc_plan_respects_per_move_power_limits():
    """A reference far above reach asks for full power: the plan sits at the per-move limits
    (a voltage limit's power at the predicted resistance), never above them."""
    from tcp_muscle.controllers.mpc import MPC

    mpc = MPC(P)
    cap = np.linspace(2.0, 1.0, mpc.N)
    res = mpc.solve(320.0, 0.981, np.full(mpc.K, 0.2), 0.0, P_upper=cap)
    assert np.all(res.plan <= cap + 1e-9)
    assert res.plan[0] == pytest.approx(cap[0], abs=1e-6)
    free = mpc.solve(320.0, 0.981, np.full(mpc.K, 0.2), 0.0)
    assert free.plan[0] > cap[0] + 1.0       # without them the plan uses more power
