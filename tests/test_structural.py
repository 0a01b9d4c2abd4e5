"""Controllers against plants whose structure differs from the model: a user's own plant, a
measurement delay, a lagged thermometer, the innovation monitor, the PID under an unknown
heavier load, the standard scenario in each preset's units, one instant per CSV row. Runs are
short; seeds fixed."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from tcp_muscle.controllers.consistency import InnovationMonitor
from tcp_muscle.controllers.limits import strain_temperature
from tcp_muscle.controllers.protocols import Plant
from tcp_muscle.experiments.loop import TrackingSettings, run_experiment
from tcp_muscle.experiments.scenarios import Reference, piecewise, scenario, standard_for
from tcp_muscle.model import coil_equilibrium, presets
from tcp_muscle.runtime.library_plant import LibraryPlant
from tcp_muscle.runtime.sensors import (
    DelayedSensor,
    LaggedThermometer,
    structural_plant,
)

P = presets.paper_3x3()
T_AMB = 298.15


def library(noise: float = 1e-5, seed: int = 0, load: float = 0.981, T_noise: float = 0.0):
    noise_d = {"length": noise} if noise > 0 else {}
    if T_noise > 0:
        noise_d["T"] = T_noise
    return LibraryPlant(P, {"T": T_AMB, "T_amb": T_AMB, "F_load": load}, noise=noise_d,
                        seed=seed)


class RampPlant:
    """A plant whose temperature is a known ramp T_AMB + rate t (for the sensor wrappers)."""

    def __init__(self, rate: float = 2.0):
        self.rate, self.t = rate, 0.0

    def set_inputs(self, **values):
        pass

    def _v(self):
        return {"time": self.t, "T": T_AMB + self.rate * self.t, "length": 0.05 + self.t,
                "contraction": 0.0}

    def step(self, dt):
        self.t += dt
        return self._v()

    def measure(self):
        return self._v()

    def read(self, *names):
        v = self._v()
        return {n: v[n] for n in names}

    def close(self):
        pass


# ------------------------------------------------------------------------------ wrappers
def test_delayed_sensor_returns_the_value_taken_delay_earlier():
    pl = DelayedSensor(RampPlant(), 0.6)
    out = [pl.step(0.2) for _ in range(10)]
    # t = 0.2 k; the length (0.05 + t) arrives 0.6 s late, held at the first value before
    assert out[0]["length"] == pytest.approx(0.05)      # nothing 0.6 s old yet: the first
    for k in range(3, 10):
        assert out[k]["length"] == pytest.approx(0.05 + 0.2 * (k + 1) - 0.6)
        assert out[k]["T"] == pytest.approx(T_AMB + 2.0 * 0.2 * (k + 1))   # not delayed
    # a re-read at the same time is not a new sample
    assert pl.measure()["length"] == pytest.approx(out[-1]["length"])


def test_lagged_thermometer_matches_the_closed_form_ramp_response():
    """tau dy/dt = u - y with u = T0 + s t, y(0) = T0: y = T0 + s (t - tau (1 - e^(-t/tau)))."""
    tau, s = 1.5, 2.0
    pl = LaggedThermometer(RampPlant(s), tau)
    for k in range(1, 31):
        y = pl.step(0.2)["T"]
        t = 0.2 * k
        assert y == pytest.approx(T_AMB + s * (t - tau * (1 - math.exp(-t / tau))), abs=1e-9)


def test_wrapper_constructors_refuse_bad_values():
    with pytest.raises(ValueError, match="delay"):
        DelayedSensor(RampPlant(), -0.2)
    with pytest.raises(ValueError, match="tau"):
        LaggedThermometer(RampPlant(), 0.0)
    with pytest.raises(ValueError, match="T_sensor"):
        structural_plant(RampPlant(), T_sensor="inside")
    with pytest.raises(TypeError, match="set_inputs"):
        DelayedSensor(object(), 0.2)
    assert isinstance(structural_plant(RampPlant(), 0.2, 1.0), Plant)


# ------------------------------------------------------------------------------ monitor
def test_innovation_monitor_passes_white_noise_and_flags_a_bias():
    rng = np.random.default_rng(0)
    m = InnovationMonitor(25, 1e-3)
    flagged = 0
    for _ in range(4000):
        m.add({"length": float(rng.standard_normal())})
        flagged += not m.consistent
    assert flagged / 4000 < 0.01            # windows overlap: a few alarms at most
    m.reset()
    for _ in range(50):
        m.add({"length": 3.0 + float(rng.standard_normal())})
    assert not m.consistent
    ev = m.intervals(0.2)
    assert len(ev) == 1 and ev[0]["channel"] == "length"
    assert ev[0]["sigma"] == pytest.approx(math.sqrt(10.0), rel=0.3)   # E[(3 + n)^2] = 10


# ------------------------------------------------------------------------------ own plant
class MyPlant:
    """A user's plant: the library model behind a class of its own (not a LibraryPlant)."""

    def __init__(self):
        self._p = library()
        self.closed = False

    def set_inputs(self, **values):
        self._p.set_inputs(**values)

    def step(self, dt):
        return self._p.step(dt)

    def measure(self):
        return self._p.measure()

    def read(self, *names):
        return self._p.read(*names)

    def close(self):
        self.closed = True


def test_own_plant_runs_and_matches_the_library_plant():
    mine = MyPlant()
    a = run_experiment(TrackingSettings(controller="pid", scenario="step", duration=10.0,
                                        plant=mine), png=False)
    b = run_experiment(TrackingSettings(controller="pid", scenario="step", duration=10.0,
                                        plant="library"), png=False)
    assert a["status"] == "ok" and a["plant"] == "MyPlant"
    assert a["rmse"] == pytest.approx(b["rmse"], rel=1e-9)
    assert not mine.closed                     # the caller keeps its plant
    with pytest.raises(ValueError, match="Plant protocol"):
        TrackingSettings(plant=object()).check()


@pytest.mark.parametrize("kw, msg", [
    ({"sensor_delay": -0.2}, "sensor_delay"),
    ({"T_sensor_lag": float("nan")}, "T_sensor_lag"), ({"T_sensor_at": "inside"}, "T_sensor_at"),
    ({"T_sensor_at": "surface"}, "two-node"),
])
def test_sensor_settings_refuse_bad_values(kw, msg):
    with pytest.raises(ValueError, match=msg):
        TrackingSettings(**kw).check()


# ------------------------------------------------------------------------------ delay
STEP_REF = piecewise([(0.0, -0.0976), (2.0, -0.02)], name="step")


@pytest.mark.slow
def test_told_delay_no_false_jumps_offset_free():
    pl = structural_plant(library(), length_delay=0.4)
    s = run_experiment(TrackingSettings(scenario="step", duration=40.0, plant=pl,
                                        sensor_delay=0.4), png=False)
    assert s["status"] == "ok"
    assert s["estimator"]["load_jumps_detected"] == 0
    assert s["estimator_consistent"]
    assert abs(s["hold_offsets"][-1]["mean_error"]) < 1e-3


@pytest.mark.slow
def test_untold_delay_is_flagged_without_false_jumps():
    pl = structural_plant(library(), length_delay=0.4)
    s = run_experiment(TrackingSettings(scenario="step", duration=40.0, plant=pl), png=False)
    assert s["status"] == "ok"
    assert s["estimator"]["load_jumps_detected"] == 0
    assert not s["estimator_consistent"]
    msgs = [w for w in s["warnings"] if w.startswith("estimator inconsistent")]
    assert msgs and "length measurements" in msgs[0]
    assert not any("followed as closely as the limits permit" in w for w in s["warnings"])


@pytest.mark.slow
def test_told_delay_still_detects_a_real_load_jump():
    pl = structural_plant(library(), length_delay=0.4)
    s = run_experiment(TrackingSettings(scenario="load_step", duration=45.0, plant=pl,
                                        sensor_delay=0.4), png=False, return_trace=True)
    tr = s["_trace"]
    assert s["estimator"]["load_jumps_detected"] >= 1
    late = tr.time > 40.0
    assert np.abs(tr.F_est[late] - 1.4715).max() < 0.05


@pytest.mark.slow
def test_told_thermometer_lag_holds_the_limit_on_unreachable():
    pl = structural_plant(library(T_noise=0.1), T_lag=1.5)
    s = run_experiment(TrackingSettings(scenario="unreachable", duration=30.0, plant=pl,
                                        use_temperature=True, T_sensor_lag=1.5), png=False)
    assert s["status"] == "ok"
    assert s["limit_violations"] == 0
    assert s["estimator_consistent"]


# ------------------------------------------------------------------------------ PID
@pytest.mark.slow
def test_pid_survives_an_unknown_load_of_2_5x():
    F = 2.5 * 0.981
    s = run_experiment(TrackingSettings(controller="pid", scenario="load_step", duration=60.0,
                                        plant="library", load_steps=[(20.0, F)]),
                       png=False, return_trace=True)
    assert s["status"] == "ok"
    tr = s["_trace"]
    T_s = strain_temperature(P, F, T_AMB, 393.15)
    assert T_s < 393.15                                   # the strain limit binds here
    assert tr.T[tr.time > 20.0].max() <= T_s
    assert tr.F_est[-1] == pytest.approx(F, rel=0.05)


# ------------------------------------------------------------------------------ scenarios
def test_standard_scenario_is_todays_for_paper_3x3():
    base = scenario("standard")
    sc = standard_for(P)
    t = np.arange(0.0, 240.0, 0.2)
    assert np.array_equal(sc.reference(t), base.reference(t))
    assert sc.load == base.load and sc.load_steps == base.load_steps


def test_standard_scenario_scales_to_the_told_load():
    sc = standard_for(P, load=0.2)
    assert sc.load == 0.2
    assert sc.load_steps == [(120.0, pytest.approx(0.3))]
    t = np.arange(0.0, 240.0, 0.2)
    r = sc.reference(t)
    for (a, b), F in (((0.0, 120.0), 0.2), ((120.0, 240.0), 0.3)):
        m = (t >= a) & (t < b)
        lo = coil_equilibrium(P, T_AMB, F).contraction
        hi = coil_equilibrium(P, 393.15, F).contraction
        assert lo - 1e-12 <= r[m].min() and r[m].max() <= hi + 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_standard_scenario_for_every_preset_ends_without_plant_error(name):
    p = presets.get(name)
    # past the unannounced load step at 120 s (where the unscaled scenario overloaded)
    s = run_experiment(TrackingSettings(params=p, plant="library", duration=130.0), png=False)
    assert s["status"] == "ok", s.get("error")
    assert s["limit_violations"] == 0


def test_ramped_reference_gives_one_warning_per_interval():
    ramp = Reference(lambda t: np.clip(-0.09 + 0.02 * np.asarray(t), -0.09, 0.2), "ramp")
    s = run_experiment(TrackingSettings(controller="pid", reference=ramp, duration=20.0,
                                        plant="library"), png=False)
    unreach = [w for w in s["warnings"] if w.startswith("unreachable reference")]
    steps = [w for w in s["warnings"] if w.startswith("reference step")]
    assert len(unreach) == 1 and len(steps) <= 1


def test_each_csv_row_is_one_instant(tmp_path):
    s = run_experiment(TrackingSettings(controller="pid", scenario="load_step", duration=34.0,
                                        plant="library", noise_length=0.0), tmp_path,
                       png=False)
    assert s["status"] == "ok"
    with (tmp_path / "track.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    i = next(k for k, r in enumerate(rows) if float(r["F_load"]) > 1.0)
    assert float(rows[i]["time"]) == pytest.approx(30.0)
    for r in rows[i - 1:i + 2]:       # noise-free: the measurement is the plant's value
        assert float(r["contraction_measured"]) == pytest.approx(float(r["contraction"]),
                                                                 abs=1e-12)


# ------------------------------------------------------------------------------ two nodes
def test_two_node_step_matches_the_integrated_state_equation():
    from scipy.integrate import solve_ivp

    from tcp_muscle.controllers.prediction import prediction
    from tcp_muscle.model import thermal
    from tcp_muscle.runtime.sensors import two_node_params

    q = two_node_params(P)
    f = prediction(q).state_step(0.2)
    z = np.array([350.0, 330.0])
    for _ in range(5):
        ref = solve_ivp(lambda t, x: thermal.state_rhs(q, x, 2.5, T_AMB), (0, 0.2), z,
                        method="Radau", rtol=1e-12, atol=1e-12).y[:, -1]
        z_next = np.asarray(f(z, 2.5, T_AMB)).ravel()
        assert np.allclose(z_next, ref, rtol=0, atol=1e-8)
        z = z_next


def test_two_node_params_keep_steady_state_and_slow_time_constant():
    from tcp_muscle.model import thermal
    from tcp_muscle.runtime.sensors import two_node_params

    q = two_node_params(P, conductance_ratio=10.0)
    Pw = 3.0
    core, surface = thermal.steady_state(q, Pw, T_AMB)
    assert core == pytest.approx(thermal.steady_temperature(P, Pw, T_AMB), rel=1e-12)
    assert core - surface == pytest.approx(Pw / q.internal_conductance, rel=1e-9)
    assert thermal.time_constant(q) == pytest.approx(thermal.time_constant(P), rel=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_surface_thermometer_told_keeps_the_core_within_the_limit(controller):
    from tcp_muscle.runtime.sensors import two_node_params

    q = two_node_params(P)
    inner = LibraryPlant(q, {"T": T_AMB, "T_amb": T_AMB, "F_load": 0.981},
                         noise={"length": 1e-5, "T": 0.1}, seed=0)
    pl = structural_plant(inner, T_sensor="surface")
    s = run_experiment(TrackingSettings(controller=controller, scenario="unreachable",
                                        duration=30.0, plant=pl, use_temperature=True,
                                        params=q, T_sensor_at="surface"), png=False)
    assert s["status"] == "ok"
    assert s["max_temperature"] <= 393.15          # the plant's T is its core
    assert s["max_temperature"] > 385.0            # and it did go near the limit
