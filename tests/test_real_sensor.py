"""Estimation and control on a sensor as a rig has it: outliers, lost samples. The plants are
the library plant behind the sensor wrappers of :mod:`tcp_muscle.runtime.sensors`, run through
``TrackingSettings(plant=obj)``; seeds fixed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.controllers.estimator import EKF, innovation_gate
from tcp_muscle.experiments.loop import TrackingSettings, run_experiment
from tcp_muscle.model import presets
from tcp_muscle.runtime.library_plant import LibraryPlant
from tcp_muscle.runtime.sensors import DropoutSensor, OutlierSensor

P = presets.paper_3x3()
T_AMB = 298.15
#: [s] the standard scenario cut after its untold load step (120 s) and the fan (100 s) have
#: had 60-80 s to show; the nominal runs and those compared with them share it
NOMINAL_DURATION = 180.0


def library(load: float = 0.981, seed: int = 0) -> LibraryPlant:
    return LibraryPlant(P, {"T": T_AMB, "T_amb": T_AMB, "F_load": load},
                        noise={"length": 1e-5}, seed=seed)


def run(controller: str, plant, **kw) -> dict:
    return run_experiment(TrackingSettings(controller=controller, plant=plant, **kw), png=False,
                          return_trace=True)


@pytest.fixture(scope="module")
def nominal() -> dict:
    return {c: run(c, library(), duration=NOMINAL_DURATION) for c in ("mpc", "pid")}


def prefix_rmse(trace, n: int) -> float:
    """The RMSE (contraction against reference) of a trace's first ``n`` samples: what a run
    of ``n`` samples reports, a shorter run being the longer one's first samples."""
    e = trace.contraction[:n] - trace.reference[:n]
    return float(np.sqrt(np.mean(e[np.isfinite(e)] ** 2)))


# ------------------------------------------------------------------------------ the gate
def test_gate_weights():
    """The CasADi gate: weight 1 inside k std, the Huber weight k/|nu| between k and the gate,
    0 beyond the gate for an isolated sample and for a non-finite one, the Huber weight again
    once the same-sign run reaches n samples."""
    g = innovation_gate()

    def gate(r, S=4.0, run=0.0):
        return [float(v) for v in g(r, S, run, 5.0, 3.0, 3.0)]

    sw, r0, nis, run_, rej = gate(1.0)
    assert (sw, r0, nis, run_, rej) == (1.0, 1.0, 0.25, 0.0, 0.0)
    sw, *_ , rej = gate(8.0)                       # nu = 4: Huber
    assert sw**2 == pytest.approx(3.0 / 4.0) and rej == 0.0
    sw, _, _, run_, rej = gate(-12.0)              # nu = -6: gated
    assert sw == 0.0 and run_ == -1.0 and rej == 1.0
    sw, _, _, run_, rej = gate(-12.0, run=-2.0)    # the third of a run: accepted, Huber
    assert sw**2 == pytest.approx(0.5) and run_ == -3.0 and rej == 0.0
    sw, _, _, run_, rej = gate(12.0, run=-2.0)     # a sign change starts a new run
    assert sw == 0.0 and run_ == 1.0
    sw, r0, _, run_, rej = gate(math.nan, run=2.0)
    assert sw == 0.0 and r0 == 0.0 and run_ == 0.0 and rej == 0.0


def test_ekf_rejects_an_isolated_outlier_and_keeps_a_load_step():
    """At a steady state, one sample 1 mm off leaves the estimate where it was (counted as an
    outlier, no load jump); a load step of the same sign that persists moves the load."""
    from tcp_muscle.controllers.prediction import prediction

    pr = prediction(P)
    T, F = 340.0, 0.981
    length = lambda F_: pr.L0 * (1.0 - float(pr.contraction(T, F_)))   # noqa: E731
    P_hold = pr.power_for_temperature(T, T_AMB)

    def settled(ekf):
        for _ in range(300):
            ekf.update({"length": length(F)})
            ekf.predict(P_hold)
        return ekf

    ekf = settled(EKF(P, T0=T, F0=F, heat_disturbance=True))
    before = ekf.estimate
    ekf.update({"length": length(F) + 1e-3})
    ekf.predict(P_hold)
    ekf.update({"length": length(F)})
    after = ekf.estimate
    assert abs(after["F"] - before["F"]) < 5e-3 and abs(after["T"] - before["T"]) < 0.5
    assert ekf.outliers.get("length") == 1 and ekf.jumps == []
    # a real step: 1.4715 N from now on
    for _ in range(20):
        ekf.update({"length": length(1.4715)})
        ekf.predict(P_hold)
    assert len(ekf.jumps) == 1
    assert ekf.estimate["F"] == pytest.approx(1.4715, abs=0.02)
    # the same isolated sample with the gate off: the old filter takes it as a load jump
    old = settled(EKF(P, T0=T, F0=F, heat_disturbance=True, gate_sigma=0.0))
    f0 = old.estimate["F"]
    old.update({"length": length(F) + 1e-3})
    assert abs(old.estimate["F"] - f0) > 0.05


# ------------------------------------------------------------------------------ closed loop
def test_mpc_length_outliers(nominal):
    """1 % of the length samples 1 mm off: the MPC within 1.1x its nominal RMSE, the
    outliers counted in the summary and named in a warning, the standard scenario's one load
    step still detected and no other."""
    pl = OutlierSensor(library(), 0.01, 1e-3, seed=1)
    s = run("mpc", pl, duration=NOMINAL_DURATION)
    assert s["status"] == "ok"
    assert nominal["mpc"]["_trace"].F_load[-1] == pytest.approx(1.4715)   # the step is in
    assert s["rmse"] <= 1.1 * nominal["mpc"]["rmse"]
    n = s["estimator"]["outliers_rejected"].get("length", 0)
    assert n >= 0.8 * pl.count
    assert s["estimator"]["load_jumps_detected"] == nominal["mpc"]["estimator"][
        "load_jumps_detected"]
    assert any("outliers rejected" in w and "length" in w for w in s["warnings"])
    # the load estimate after the standard scenario's load step at 120 s: as nominal's but
    # for the single samples of a tentative jump that the next sample undoes
    tr, tn = s["_trace"], nominal["mpc"]["_trace"]
    late = tr.time > 130.0
    off = np.abs(tr.F_est[late] - tr.F_load[late])
    bad = off > np.abs(tn.F_est[late] - tn.F_load[late]).max() + 0.03
    assert bad.sum() <= 0.02 * late.sum()
    assert not np.any(bad[1:] & bad[:-1])          # never two in a row


@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_one_nan_length(nominal, controller):
    """One lost length sample (NaN) at 40 s: the controller skips it; the PID holds its output
    and integrator (RMSE within 1.05x nominal's over the same 60 s) and says so."""
    s = run(controller, DropoutSensor(library(), at=[200]), duration=60.0)
    tr, tn = s["_trace"], nominal[controller]["_trace"]
    assert s["status"] == "ok"
    # the run is the nominal one until the NaN (a run is causal: a shorter one is a longer
    # one's beginning), so nominal's RMSE over the same 60 s is its trace's over them
    np.testing.assert_array_equal(tr.P[:200], tn.P[:200])
    assert prefix_rmse(tn, tn.time.size) == pytest.approx(nominal[controller]["rmse"],
                                                          rel=1e-12)
    assert s["rmse"] <= 1.05 * prefix_rmse(tn, tr.time.size)
    assert np.all(np.isfinite(s["_trace"].P))
    if controller == "pid":
        assert s["samples_held"] == 1
        assert any("not finite" in w for w in s["warnings"])


# ------------------------------------------------------------------------------ untold load
class HeavierLoad:
    """A plant whose hanging load is ``factor`` times the one the loop sets (and tells the
    controller): an untold heavier load."""

    def __init__(self, inner, factor: float):
        self.inner, self.factor = inner, factor

    def set_inputs(self, **values):
        if "F_load" in values:
            values["F_load"] = values["F_load"] * self.factor
        self.inner.set_inputs(**values)

    def step(self, dt):
        return self.inner.step(dt)

    def measure(self):
        return self.inner.measure()

    def read(self, *names):
        return self.inner.read(*names)

    def close(self):
        self.inner.close()


def test_untold_heavier_load_length_only():
    """The load 2.5x the told one, length only, standard scenario without its load step: the
    load prior (the load settled after the jump detected at the start) keeps the estimate
    from drifting along the direction the length cannot see, the MPC is not worse than the
    PID and the summary names the estimated and the told load. The first 80 s: without the
    prior (``load_prior_sigma = 0``) the estimate drifts by 0.07 N in them and the MPC is
    worse than the PID."""
    F = 2.5 * 0.981
    s = {c: run(c, HeavierLoad(library(), 2.5), load_steps=[], duration=80.0)
         for c in ("mpc", "pid")}
    assert s["mpc"]["status"] == "ok" and s["pid"]["status"] == "ok"
    assert s["mpc"]["rmse"] <= s["pid"]["rmse"]
    tr = s["mpc"]["_trace"]
    late = tr.time > 20.0
    assert np.abs(tr.F_est[late] - F).max() < 0.1
    assert np.ptp(tr.F_est[late]) < 0.02                # no drift (it was 2.45 -> 2.73 N)
    assert np.abs(tr.T_est[late] - tr.T[late]).max() < 3.0
    w = [x for x in s["mpc"]["warnings"] if x.startswith("load estimate")]
    assert len(w) == 1 and "told load 0.981 N" in w[0]
    named = float(w[0].split()[2])                     # "load estimate X N ..."
    assert abs(named - F) < 0.1
    assert not any("followed as closely as the limits permit" in x
                   for x in s["mpc"]["warnings"])


# ------------------------------------------------------------------------------ sensor position
T_MAX = 393.15


def two_node_surface_sensor(ratio: float) -> object:
    """A two-node plant whose internal conductance is ``ratio`` times the surface heat loss
    (the controller's one-node heat-loss coefficient kept: the plant's core runs hotter than
    the model's for the same power), the thermometer on the surface; nothing of it told."""
    import dataclasses

    from tcp_muscle.model import thermal
    from tcp_muscle.runtime.sensors import structural_plant

    q = dataclasses.replace(P, thermal_nodes="two", core_fraction=0.5,
                            internal_conductance=ratio * thermal.conductance(P))
    inner = LibraryPlant(q, {"T": T_AMB, "T_amb": T_AMB, "F_load": 0.981},
                         noise={"length": 1e-5, "T": 0.1}, seed=0)
    return structural_plant(inner, T_sensor="surface")


@pytest.mark.parametrize("ratio", [4.0, 10.0])
def test_core_limit_with_an_untold_surface_thermometer(ratio):
    """The thermometer reads the surface, 10-20 K below the core on the unreachable scenario
    (to 5 s after its drop: the hold above reach is the event): the MPC backs off by the
    temperature the length implies, and the core stays within T_max + 2 K."""
    s = run("mpc", two_node_surface_sensor(ratio), scenario="unreachable", duration=45.0,
            use_temperature=True)
    assert s["status"] == "ok"
    assert s["max_temperature"] <= T_MAX + 2.0
    assert s["max_temperature"] > T_MAX - 15.0          # it still heats


@pytest.mark.parametrize("R_ref, alpha_R", [(0.95, 0.8), (1 / 0.95, 1.25)])
def test_core_limit_self_sensing_with_a_wrong_resistance_model(R_ref, alpha_R, monkeypatch):
    """Self-sensing with the plant's R_ref and alpha_R unlike the model's (5 % / 20 %), the
    unreachable scenario to 5 s after its drop: R_ref calibrated at rest (its factor
    measured), the core within T_max + 2 K."""
    import dataclasses

    plant = dataclasses.replace(P, R_ref=P.R_ref * R_ref, alpha_R=P.alpha_R * alpha_R)
    captured = {}
    import tcp_muscle.experiments.loop as loop

    make = loop.make_controller

    def spy(*a, **k):
        captured["c"] = make(*a, **k)
        return captured["c"]

    monkeypatch.setattr(loop, "make_controller", spy)
    s = run("mpc", "library", scenario="unreachable", duration=45.0, plant_params=plant,
            drive="voltage", measure_resistance=True)
    assert s["status"] == "ok"
    assert s["max_temperature"] <= T_MAX + 2.0
    assert captured["c"].estimator.R_calibration == pytest.approx(R_ref, rel=2e-3)


# ------------------------------------------------------------------------------ the bound
#: the standard scenario to 10 s after its load step (the other scenarios are 40-82 s long),
#: but under 2.4525 N whole: the MPC beats the re-planning figure over the full run only
BOUND_CASES = [("standard", ("mpc", "pid"), {"duration": 130.0})] + [
    (sc, ("mpc", "pid"), {}) for sc in ("step", "load_step", "sine", "unreachable")] + [
    ("standard", ("mpc",), {"load": 2.4525})]


@pytest.mark.parametrize("scenario_name, controllers, kw", BOUND_CASES,
                         ids=[f"{sc}-{'+'.join(c)}" + (f"-{kw['load']}N" if "load" in kw else "")
                              for sc, c, kw in BOUND_CASES])
def test_no_controller_beats_the_bound(scenario_name, controllers, kw):
    """Every scenario of the suite with a constant ambient, both controllers, the library
    plant without noise: the RMSE is never below ``rmse_bound`` (the clairvoyant optimum under
    the same limits, strain limit included). Under a 2.4525 N load the causal re-planning
    figure is beaten (a strategy, not a bound; it was reported as the bound), the bound not.
    The bound is the plant's under the scenario and the limits, whichever controller runs:
    computed with the first controller's run, it bounds the others' (same scenario, plant,
    limits)."""
    runs = [run_experiment(TrackingSettings(controller=c, scenario=scenario_name,
                                            plant="library", noise_length=0.0, bound=(i == 0),
                                            **kw), png=False)
            for i, c in enumerate(controllers)]
    b = runs[0]
    assert b["rmse_bound"] is not None and b["rmse_bound"] > 0
    assert b["rmse_bound"] <= b["rmse_replanning"] * (1 + 1e-6)
    for s in runs:
        assert s["status"] == "ok" and s["P_max"] == b["P_max"]
        assert s["duration_s"] == b["duration_s"]
        assert s["rmse"] >= b["rmse_bound"] * (1 - 1e-6)
    if "load" in kw:
        assert b["rmse"] < b["rmse_replanning"]


# ------------------------------------------------------------------------------ track flags
def test_track_gives_the_plant_its_sensor(tmp_path, capsys):
    """``track --plant-length-delay`` delays the simulated plant's length without telling the
    controller (an inconsistency warning on the length); ``--sensor-delay`` as well tells it
    (no such warning, a smaller RMSE)."""
    import json

    from tcp_muscle.cli import main

    out = {}
    for name, extra in (("untold", []), ("told", ["--sensor-delay", "0.4"])):
        rc = main(["track", "--plant", "library", "--scenario", "step", "--duration", "40",
                   "--plant-length-delay", "0.4", *extra, "--out", str(tmp_path / name)])
        assert rc == 0
        out[name] = json.loads(capsys.readouterr().out)
    assert any(w.startswith("estimator inconsistent: the length") for w in
               out["untold"]["warnings"])
    assert not any(w.startswith("estimator inconsistent") for w in out["told"]["warnings"])
    assert out["told"]["rmse"] < out["untold"]["rmse"]


@pytest.mark.parametrize("argv, msg", [
    (["--plant-outliers", "2"], "--plant-outliers/--plant-dropouts: rate = 2.0"),
    (["--plant-length-delay", "-1"], "--plant-length-delay: length_delay = -1.0"),
    (["--measure", "resistance"], "no output R; allowed: drive = 'voltage'"),
])
def test_track_plant_flags_refuse_bad_values(argv, msg, tmp_path, capsys):
    from tcp_muscle.cli import main

    rc = main(["track", *argv, "--duration", "1", "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------ a fan
class Fan:
    """The library plant whose heat-loss coefficient is multiplied by ``factor`` at ``at``
    [s] (a fan switched on), nothing of it told."""

    def __init__(self, inner: LibraryPlant, at: float, factor: float):
        self.inner, self.at, self.factor, self.t = inner, at, factor, 0.0

    def set_inputs(self, **values):
        self.inner.set_inputs(**values)

    def step(self, dt):
        import dataclasses

        self.t += dt
        if abs(self.t - self.at) < dt / 2:
            self.inner.p = dataclasses.replace(self.inner.p,
                                               h_conv=self.factor * self.inner.p.h_conv)
        return self.inner.step(dt)

    def measure(self):
        return self.inner.measure()

    def read(self, *names):
        return self.inner.read(*names)

    def close(self):
        self.inner.close()


@pytest.fixture(scope="module")
def fan_run() -> dict:
    """The length-only PID on the standard scenario, heat loss x2 from 100 s."""
    return run("pid", Fan(library(), 100.0, 2.0), duration=NOMINAL_DURATION)


def test_fan_fails_the_length_only_pid_loudly(nominal, fan_run):
    """Heat loss x2 from 100 s, length only: the PID's strain guard estimates the load at its
    open-loop model temperature, which the fan makes too high; it tracks within 1.5x its
    nominal RMSE or its summary names a heat-loss change as a cause."""
    s = fan_run
    assert s["status"] == "ok"
    named = [w for w in s["warnings"] if "heat loss unlike the model's" in w]
    assert s["rmse"] <= 1.5 * nominal["pid"]["rmse"] or named
    assert not any("followed as closely as the limits permit" in w for w in s["warnings"])


def test_length_only_pid_consistency_names_the_fan(nominal, fan_run, monkeypatch):
    """The length-only PID's own check (its open-loop model's length against the measured,
    the estimator's chi-square test): consistent on the nominal run, whose untold 1.5x load
    step is a step, not an inconsistency; the fan makes the length channel inconsistent from
    shortly after 100 s, and that warning names a heat-loss change. The check only observes:
    the PID's commands are those of a PID without it."""
    from tcp_muscle.controllers.pid import PIDController

    n = nominal["pid"]
    assert n["estimator_consistent"] is True and n["inconsistencies"] == []
    assert n["_trace"].F_load[-1] == pytest.approx(1.4715)       # the load step is in
    s = fan_run
    assert s["estimator_consistent"] is False
    ivs = [iv for iv in s["inconsistencies"] if iv["channel"] == "length"]
    assert ivs and 100.0 <= ivs[0]["start"] <= 110.0
    named = [w for w in s["warnings"]
             if w.startswith("estimator inconsistent: the length") and "heat loss" in w]
    assert len(named) == 1
    # same commands without the check
    orig = PIDController.control

    def unchecked(self, *a, **k):
        self.consistency = None
        return orig(self, *a, **k)

    monkeypatch.setattr(PIDController, "control", unchecked)
    b = run("pid", library(), duration=130.0)                  # the load step inside
    assert "estimator_consistent" not in b
    np.testing.assert_array_equal(b["_trace"].P, n["_trace"].P[:650])


# ------------------------------------------------------------------------------ fractional delay
class _Ramp:
    """A plant whose length is 0.05 + 0.01 t [m] (for the delay wrapper)."""

    def __init__(self):
        self.t = 0.0

    def set_inputs(self, **values):
        pass

    def _v(self):
        return {"length": 0.05 + 0.01 * self.t, "T": T_AMB}

    def step(self, dt):
        self.t += dt
        return self._v()

    def measure(self):
        return self._v()

    def read(self, *names):
        return self._v()

    def close(self):
        pass


def test_delayed_sensor_between_samples():
    """A 0.3 s delay at 0.2 s sampling reads the length of 0.3 s ago (linear in between), not
    that of the sample before it."""
    from tcp_muscle.runtime.sensors import DelayedSensor

    pl = DelayedSensor(_Ramp(), 0.3)
    got = [pl.step(0.2)["length"] for _ in range(6)]
    t = 0.2 * np.arange(1, 7)
    want = 0.05 + 0.01 * np.maximum(t - 0.3, 0.0)
    assert np.allclose(got[2:], want[2:], atol=1e-12)


def test_told_delay_between_samples():
    """A 0.3 s length delay at 0.2 s sampling, told as it is: the estimator keeps its state
    one sample before the length's instant and interpolates the prediction; it stays
    consistent, gates no sample, and tracks better than told 0.2 s, told 0.4 s or untold
    (the standard scenario's first 60 s: its first two steps and holds)."""
    from tcp_muscle.runtime.sensors import DelayedSensor

    s = {d: run("mpc", DelayedSensor(library(), 0.3), sensor_delay=d, duration=60.0)
         for d in (0.0, 0.2, 0.3, 0.4)}
    assert all(x["status"] == "ok" for x in s.values())
    assert s[0.3]["estimator_consistent"]
    assert sum(s[0.3]["estimator"]["outliers_rejected"].values()) == 0
    assert s[0.3]["rmse"] < min(s[d]["rmse"] for d in (0.0, 0.2, 0.4))


# ------------------------------------------------------------------------------ actuator, lag
class _Recorder(_Ramp):
    """Records the heating inputs it is given."""

    def __init__(self):
        super().__init__()
        self.got: list[float] = []

    def set_inputs(self, **values):
        if "P_heat" in values:
            self.got.append(values["P_heat"])


def test_actuator_and_length_lag_wrappers():
    """The actuation delay hands the plant each set-point N set-points later (0 before), the
    supply caps it, the length lag is the closed-form first-order response to a ramp, the
    inner plant's noise added after it."""
    from tcp_muscle.runtime.sensors import ActuationDelay, LaggedLength, SupplyLimit

    rec = _Recorder()
    pl = SupplyLimit(ActuationDelay(rec, 2), 2.5)
    for u in (1.0, 2.0, 3.0, 4.0):
        pl.set_inputs(P_heat=u)
    assert rec.got == [0.0, 0.0, 1.0, 2.0]
    rec2 = _Recorder()
    SupplyLimit(rec2, 2.5).set_inputs(P_heat=3.0)
    assert rec2.got == [2.5]
    ramp = _Ramp()                         # length 0.05 + 0.01 t [m]
    lag = LaggedLength(ramp, 0.5)
    assert lag.measure()["length"] == 0.05
    for _ in range(7):
        y = lag.step(0.2)["length"]
    t, tau, r = 1.4, 0.5, 0.01             # tau y' = u - y from y(0) = u(0)
    assert y == pytest.approx(0.05 + r * t - r * tau + r * tau * math.exp(-t / tau), abs=1e-14)

    class _Noisy(_Ramp):                   # measures 1 mm above what it reads
        def step(self, dt):
            return {**super().step(dt), "length": super()._v()["length"] + 1e-3}

    assert LaggedLength(_Noisy(), 0.5).step(0.2)["length"] == pytest.approx(
        LaggedLength(_Ramp(), 0.5).step(0.2)["length"] + 1e-3, abs=1e-14)


def test_track_actuation_delay_and_supply_limit(tmp_path, capsys):
    """``track --plant-actuation-delay 2`` and ``--plant-supply-limit`` reach the simulated
    plant (the RMSE moves), a bad value is a one-line error naming the flag."""
    import json

    from tcp_muscle.cli import main

    rmse = {}
    for name, extra in (("base", []), ("delay", ["--plant-actuation-delay", "2"]),
                        ("supply", ["--plant-supply-limit", "1.5"])):
        rc = main(["track", "--plant", "library", "--scenario", "step", "--duration", "20",
                   *extra, "--out", str(tmp_path / name)])
        assert rc == 0
        rmse[name] = json.loads(capsys.readouterr().out)["rmse"]
    assert rmse["delay"] > rmse["base"] and rmse["supply"] > rmse["base"]
    rc = main(["track", "--plant-actuation-delay", "-1", "--duration", "1", "--out",
               str(tmp_path / "x")])
    assert rc == 2 and "--plant-actuation-delay" in capsys.readouterr().err


def test_untold_delay_gives_one_length_warning():
    """An untold 0.2 s length delay is one cause: one warning line names the length channel
    (the inconsistency with the gate's rejected samples counted in it), and the summary still
    counts the rejected samples by channel."""
    from tcp_muscle.runtime.sensors import DelayedSensor

    s = run("mpc", DelayedSensor(library(), 0.2), duration=60.0)
    assert s["status"] == "ok"
    length_lines = [w for w in s["warnings"] if "length" in w]
    assert len(length_lines) == 1, s["warnings"]
    n = s["estimator"]["outliers_rejected"].get("length", 0)
    if n:
        assert f"{n} length sample" in length_lines[0]
    assert not s["estimator_consistent"]


# ------------------------------------------------------------------------------ the plant's limits
class _ReportedSupply:
    """A user's plant whose supply takes at most ``supply_limit`` [W], and says so."""

    def __init__(self, inner: LibraryPlant, limit: float):
        self.inner, self.supply_limit = inner, limit

    def set_inputs(self, **values):
        if "P_heat" in values:
            values["P_heat"] = min(values["P_heat"], self.supply_limit)
        self.inner.set_inputs(**values)

    def step(self, dt):
        return self.inner.step(dt)

    def measure(self):
        return self.inner.measure()

    def read(self, *names):
        return self.inner.read(*names)

    def close(self):
        self.inner.close()


def test_reachability_reads_the_plants_supply_limit():
    """A supply of 2 W (the model holds about 360 K with it; the top holds need more), told by
    the plant (a supply-limit wrapper, or a user's plant's ``supply_limit``): the summary
    finds the reference unreachable for the plant's supply, not reachable for the model's
    P_max; a plant that reports nothing has its reachability stated for the model."""
    from tcp_muscle.controllers.prediction import prediction
    from tcp_muscle.runtime.sensors import SupplyLimit

    limit = 2.0
    T_sup = 298.15 + limit / prediction(P).G
    assert T_sup < 393.15 - 20.0                  # the limit is below what the holds need
    for plant in (SupplyLimit(library(), limit), _ReportedSupply(library(), limit)):
        s = run("pid", plant, duration=60.0)
        assert s["P_max_plant"] == limit < s["P_max"]
        assert s["reachability_limits"].startswith("plant: it reports a supply limit of 2 W")
        assert s["reference_reachable"] is False
        assert any(f"the plant's supply limit {limit:.4g} W allows" in w for w in s["warnings"])
    s = run("pid", library(), duration=60.0)
    assert s["reachability_limits"].startswith("model:") and "P_max_plant" not in s


def test_followed_only_where_a_limit_bound_the_run(nominal):
    """The same unreachable reference (above the top contraction from 20 s) in a recorded
    trace: "followed as closely as the limits permit" when the power sat at P_max there, not
    when the muscle stayed cool and the power low (the controller gave up, no limit bound)."""
    import dataclasses

    from tcp_muscle.experiments.loop import FOLLOWED, summarize

    tr = nominal["pid"]["_trace"]
    n = tr.time.size
    k = int(20.0 / 0.2)
    r = tr.reference.copy()
    r[k:k + 50] = 0.9                              # no load lets the muscle contract by 90 %
    P_max = nominal["pid"]["P_max"]
    for P_there, T_there, expect in ((P_max, 393.0, True), (0.1, 310.0, False)):
        Pw, Tw = tr.P.copy(), tr.T.copy()
        Pw[k:k + 50], Tw[k:k + 50] = P_there, T_there
        t2 = dataclasses.replace(tr, reference=r, P=Pw, T=Tw)
        s = summarize(t2, 393.15, P_max, 0.2, P)
        w = [x for x in s["warnings"] if x.startswith("unreachable reference: above")]
        assert w and n > k + 50
        assert (FOLLOWED in w[0]) is expect
