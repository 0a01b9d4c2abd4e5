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


def library(load: float = 0.981, seed: int = 0) -> LibraryPlant:
    return LibraryPlant(P, {"T": T_AMB, "T_amb": T_AMB, "F_load": load},
                        noise={"length": 1e-5}, seed=seed)


def run(controller: str, plant, **kw) -> dict:
    return run_experiment(TrackingSettings(controller=controller, plant=plant, **kw), png=False,
                          return_trace=True)


@pytest.fixture(scope="module")
def nominal() -> dict:
    return {c: run(c, library()) for c in ("mpc", "pid")}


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
    s = run("mpc", pl)
    assert s["status"] == "ok"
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
    and integrator (RMSE within 1.05x nominal) and says so."""
    s = run(controller, DropoutSensor(library(), at=[200]))
    assert s["status"] == "ok"
    assert s["rmse"] <= 1.05 * nominal[controller]["rmse"]
    assert np.all(np.isfinite(s["_trace"].P))
    if controller == "pid":
        assert s["samples_held"] == 1
        assert any("not finite" in w for w in s["warnings"])
