"""The MPC controller's estimator in C (``fmu_build/cores/controller/ekf_core.c`` with the
sources :func:`tcp_muscle.controllers.ekf_codegen.write_ekf_sources` writes) gives the Python
EKF's numbers: the same sequences of measurements and applied powers are fed to both (a
closed-loop run of the standard scenario recorded from the Python MPC, then replayed), and
every field of the estimate is compared at every sample. The cases cover what the update does
beyond a plain EKF: length outliers (gate and Huber weight), a lost sample, an untold load step
(a jump detected and confirmed), an outlier that looks like a jump (a tentative jump undone), an
untold delay (the monitor inconsistent, noise adaptation, the wary cross-check), a measured
temperature."""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.controllers import estimator as est_mod
from tcp_muscle.controllers.ekf_codegen import check_ekf_supported, write_ekf_sources
from tcp_muscle.controllers.estimator import EKF
from tcp_muscle.experiments.loop import TrackingSettings, make_controller, run_experiment
from tcp_muscle.fmu_build.host_library import load_host_library
from tcp_muscle.model import presets
from tcp_muscle.runtime.library_plant import LibraryPlant
from tcp_muscle.runtime.sensors import DelayedSensor, OutlierSensor

P = presets.paper_3x3()
T_AMB = 298.15
#: largest relative difference of any estimate field, C against Python
TOL = 1e-9

#: the estimate's scalar fields compared (tcpm_estimate's names = the Python dict's keys)
FIELDS = ("T", "F", "d", "std_T", "std_F", "std_d", "inconsistency", "inconsistency_K",
          "length_temperature_excess")


def estimate_type(nz: int) -> type:
    """tcpm_estimate of a build with ``nz`` thermal nodes (EKF_NZ)."""

    class Estimate(ctypes.Structure):
        _fields_ = [(n, ctypes.c_double) for n in ("T", "F", "d", "std_T", "std_F", "std_d")] + [
            ("z", ctypes.c_double * nz), ("cov_zd", ctypes.c_double * ((nz + 1) ** 2)),
            ("consistent", ctypes.c_int), ("wary", ctypes.c_int),
            ("inconsistency", ctypes.c_double), ("inconsistency_K", ctypes.c_double),
            ("length_temperature_excess", ctypes.c_double),
            ("jumps", ctypes.c_int), ("outliers_length", ctypes.c_int),
            ("outliers_temperature", ctypes.c_int), ("outliers_resistance", ctypes.c_int)]

    return Estimate


Estimate = estimate_type(1)


SHIM = """#include <stddef.h>
#include "ekf_core.h"
size_t ekf_test_state_size(void) { return sizeof(tcpm_ekf); }
size_t ekf_test_estimate_size(void) { return sizeof(tcpm_estimate); }
void ekf_test_set_T_amb(tcpm_ekf *e, double T_amb) { e->T_amb = T_amb; }
"""


class CEKF:
    """The C filter of one EKF object, behind the Python EKF's calls."""

    def __init__(self, ekf: EKF, folder: Path, name: str):
        folder.mkdir(parents=True, exist_ok=True)
        units = write_ekf_sources(ekf, folder)
        (folder / "ekf_test_shim.c").write_text(SHIM, encoding="utf-8")
        lib = load_host_library(name, [*units, folder / "ekf_test_shim.c"], [folder],
                                flags=["-ffp-contract=off"])
        dp, ip = ctypes.c_double, ctypes.c_void_p
        lib.ekf_test_state_size.restype = ctypes.c_size_t
        lib.ekf_test_estimate_size.restype = ctypes.c_size_t
        self.Estimate = estimate_type(ekf.thermal.n_nodes)
        assert lib.ekf_test_estimate_size() == ctypes.sizeof(self.Estimate)
        for fn, args in (("tcpm_ekf_reset", [ip, dp, dp]),
                         ("tcpm_ekf_update", [ip, dp, dp, dp, ip]),
                         ("tcpm_ekf_predict", [ip, dp, dp]),
                         ("tcpm_ekf_estimate", [ip, ip]), ("tcpm_ekf_check", [ip])):
            getattr(lib, fn).argtypes = args
            getattr(lib, fn).restype = ctypes.c_int if fn == "tcpm_ekf_check" else None
        self.lib = lib
        self.state = ctypes.create_string_buffer(lib.ekf_test_state_size())
        self.out = self.Estimate()
        self.T_amb = ekf.s.T_amb

    def reset(self, T0: float, F0: float) -> None:
        self.lib.tcpm_ekf_reset(self.state, T0, F0)

    def update(self, meas: dict):
        def val(k):
            v = meas.get(k)
            return math.nan if v is None else float(v)

        self.lib.tcpm_ekf_update(self.state, val("length"), val("T"), val("R"),
                                 ctypes.byref(self.out))
        return self.out

    def predict(self, power: float, T_amb: float | None = None) -> None:
        self.lib.tcpm_ekf_predict(self.state, float(power),
                                  self.T_amb if T_amb is None else float(T_amb))

    @property
    def estimate(self):
        out = self.Estimate()
        self.lib.tcpm_ekf_estimate(self.state, ctypes.byref(out))
        return out

    def check(self) -> int:
        return int(self.lib.tcpm_ekf_check(self.state))


def standard_ekf(**estimator) -> EKF:
    """The EKF of ``track --controller mpc`` (``make_controller("mpc", ...)``; the MPC's
    solver does not enter the estimator: the Python one, which builds nothing)."""
    return make_controller("mpc", P, solver="gn", estimator=estimator or None).estimator


#: the recorded runs [s]: the standard scenario's first 100 s (its reference steps at 5, 35,
#: 65 and 95 s: heating at the power limit, cooling at zero power), 500 samples; the runs
#: about the untold load step (at 120 s) keep it (STANDARD_RUN)
RUN = 100.0
STANDARD_RUN = 160.0


def record(plant=None, duration: float = RUN, **kw) -> tuple[list, EKF]:
    """A closed-loop run of the Python MPC over ``duration`` [s] of the standard scenario:
    the estimator's calls in order, ``("u", meas)`` and ``("p", power, T_amb)``, and the
    run's EKF."""
    calls: list = []
    seen: list[EKF] = []
    update, predict, reset = EKF.update, EKF.predict, EKF.reset

    def rec_reset(self, T0, F0, d0=0.0):
        if not seen or seen[-1] is not self:
            seen.append(self)
        assert d0 == 0.0
        calls.append(("r", float(T0), float(F0)))
        return reset(self, T0, F0, d0)

    def rec_update(self, meas):
        if not seen or seen[-1] is not self:
            seen.append(self)
        calls.append(("u", dict(meas)))
        return update(self, meas)

    def rec_predict(self, power, T_amb=None):
        calls.append(("p", float(power), T_amb))
        return predict(self, power, T_amb)

    mp = pytest.MonkeyPatch()
    mp.setattr(est_mod.EKF, "update", rec_update)
    mp.setattr(est_mod.EKF, "predict", rec_predict)
    mp.setattr(est_mod.EKF, "reset", rec_reset)
    try:
        plant = plant if plant is not None else library()
        # the Python MPC (its solve does not enter the estimator's inputs but the powers)
        run_experiment(TrackingSettings(controller="mpc", plant=plant, duration=duration,
                                        **{"solver": "gn", **kw}), png=False)
    finally:
        mp.undo()
    assert len(seen) == 1, "one estimator in the run"
    return calls, seen[0]


def library(load: float = 0.981, seed: int = 0) -> LibraryPlant:
    return LibraryPlant(P, {"T": T_AMB, "T_amb": T_AMB, "F_load": load},
                        noise={"length": 1e-5}, seed=seed)


def py_fields(e: dict, ekf: EKF) -> dict:
    out = {k: float(e[k]) for k in FIELDS}
    out["cov_zd"] = np.asarray(e["cov_zd"], dtype=float).ravel()
    out["z"] = np.asarray(e["z"], dtype=float).ravel()
    out["consistent"] = bool(e["consistent"])
    out["wary"] = bool(e["wary"])
    out["jumps"] = len(ekf.jumps)
    out["outliers_length"] = ekf.outliers.get("length", 0)
    out["outliers_temperature"] = ekf.outliers.get("temperature", 0)
    out["outliers_resistance"] = ekf.outliers.get("resistance", 0)
    return out


def c_fields(e) -> dict:
    out = {k: float(getattr(e, k)) for k in FIELDS}
    out["cov_zd"] = np.array(list(e.cov_zd))
    out["z"] = np.array(list(e.z))
    out["consistent"] = bool(e.consistent)
    out["wary"] = bool(e.wary)
    out["jumps"] = e.jumps
    out["outliers_length"] = e.outliers_length
    out["outliers_temperature"] = e.outliers_temperature
    out["outliers_resistance"] = e.outliers_resistance
    return out


def replay(calls: list, ekf: EKF, cekf: CEKF) -> dict:
    """Feed ``calls`` to a reset Python EKF and the C one; compare every estimate after every
    update and predict. Returns the largest relative difference per field (the denominator
    floored at 1e-3 of the field's largest magnitude in the run: d and the length-implied
    temperature excess pass through zero, and the excess is a difference of two temperatures),
    the largest absolute difference per field (``_abs``) and the Python estimates' counts."""
    pys, cs = [], []
    assert calls[0][0] == "r"
    for c in calls:
        if c[0] == "r":
            ekf.reset(c[1], c[2])
            cekf.reset(c[1], c[2])
            continue
        if c[0] == "u":
            pe = ekf.update(c[1])
            ce = cekf.update(c[1])
        else:
            ekf.predict(c[1], c[2])
            cekf.predict(c[1], c[2])
            pe, ce = ekf.estimate, cekf.estimate
        pys.append(py_fields(pe, ekf))
        cs.append(c_fields(ce))
    worst: dict[str, float] = {}
    absd: dict[str, float] = {}
    for k in (*FIELDS, "cov_zd", "z"):
        a = np.array([np.atleast_1d(p[k]) for p in pys])
        b = np.array([np.atleast_1d(q[k]) for q in cs])
        assert np.all(np.isfinite(a) == np.isfinite(b)), k
        scale = 1e-3 * max(float(np.nanmax(np.abs(a))), 1e-300)
        den = np.maximum(np.maximum(np.abs(a), np.abs(b)), scale)
        d = np.where(np.isfinite(a), np.abs(a - b) / den, 0.0)
        worst[k] = float(d.max())
        absd[k] = float(np.where(np.isfinite(a), np.abs(a - b), 0.0).max())
    for k in ("consistent", "wary", "jumps", "outliers_length", "outliers_temperature",
              "outliers_resistance"):
        bad = [i for i, (p, q) in enumerate(zip(pys, cs, strict=True)) if p[k] != q[k]]
        assert not bad, f"{k} differs first at call {bad[0]}: {pys[bad[0]][k]} vs {cs[bad[0]][k]}"
    worst["_max"] = max(worst.values())
    worst["_abs"] = absd
    worst["_last"] = pys[-1]
    worst["_jumps"] = [p["jumps"] for p in pys]
    worst["_inconsistent"] = sum(not p["consistent"] for p in pys)
    worst["_wary"] = any(p["wary"] for p in pys)
    return worst


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("ekf_c")


@pytest.fixture(scope="module")
def standard(folder) -> tuple[EKF, CEKF]:
    ekf = standard_ekf()
    return ekf, CEKF(ekf, folder / "standard", "ekf_test_standard")


def _check(worst: dict) -> None:
    print("relative", {k: f"{v:.2e}" for k, v in worst.items() if not k.startswith("_")})
    print("absolute", {k: f"{v:.2e}" for k, v in worst["_abs"].items()})
    assert worst["_max"] <= TOL, worst


@pytest.fixture(scope="module")
def standard_run() -> tuple[list, EKF]:
    return record(duration=STANDARD_RUN)


# ------------------------------------------------------------------------------ the cases
def test_standard_closed_loop_replay(folder, standard_run):
    """The standard scenario as ``track --controller mpc`` runs it, its first 160 s (its
    untold load step at 120 s included: a jump detected and confirmed)."""
    calls, live = standard_run
    worst = replay(calls, live, CEKF(live, folder / "live", "ekf_test_live"))
    _check(worst)
    assert worst["_last"]["jumps"] >= 1            # the scenario's load step was seen
    assert live._F_ref_measured                    # and the load prior row was used after it


@pytest.mark.slow
def test_outliers_and_a_lost_sample(folder):
    """1 % of the lengths 1 mm off (gated, Huber-weighted) and a NaN sample."""
    calls, live = record(plant=OutlierSensor(library(), 0.01, 1e-3, seed=3))
    n_up = [i for i, c in enumerate(calls) if c[0] == "u"]
    # a lost sample: no length (the Python filter would fall back to a "contraction" entry,
    # which the C filter does not take)
    calls[n_up[200]] = ("u", {**calls[n_up[200]][1], "length": math.nan, "contraction": None})
    calls[n_up[300]] = ("u", {**calls[n_up[300]][1], "length": math.inf, "contraction": None})
    worst = replay(calls, live, CEKF(live, folder / "live", "ekf_test_live"))
    _check(worst)
    assert worst["_last"]["outliers_length"] >= 3


def test_an_outlier_that_looks_like_a_jump_is_undone(standard):
    """At a steady state one sample 1 mm off passes the jump test; the next sample undoes the
    tentative jump (counted as an outlier); a real step of the same size is kept."""
    ekf, cekf = standard
    pr = ekf.pred
    T, F = 340.0, 0.981

    def length(F_):
        return pr.L0 * (1.0 - float(pr.contraction(T, F_)))

    P_hold = pr.power_for_temperature(T, T_AMB)
    calls: list = [("r", T, F)]
    for k in range(400):
        y = length(F if k < 300 else 1.3)
        if k == 150:
            y += 1e-3
        calls += [("u", {"length": y}), ("p", P_hold, None)]
    worst = replay(calls, ekf, cekf)
    _check(worst)
    last = worst["_last"]
    assert last["jumps"] >= 1 and last["outliers_length"] >= 1
    # the jump-like outlier (update 151, call 300) was taken as a jump and undone by the next
    # sample (as an outlier); the real step kept
    jumps = worst["_jumps"]
    assert jumps[300] == 1 and jumps[301] == 1 and jumps[302] == 0, jumps[298:304]
    assert all(k > 300 for k in ekf.jumps), ekf.jumps


@pytest.mark.slow
def test_untold_delay_monitor_adaptation_and_wary(folder):
    """An untold 0.2 s length delay: the monitor flags the length, its noise is rescaled and
    the filter turns wary (the length-implied temperature reported)."""
    calls, live = record(plant=DelayedSensor(library(), 0.2))
    worst = replay(calls, live, CEKF(live, folder / "live", "ekf_test_live"))
    _check(worst)
    assert worst["_inconsistent"] > 0 and worst["_wary"]


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.2, 0.3])
def test_told_delay(folder, delay):
    """A told length delay, a whole number of samples (0.2 s) and not (0.3 s: the length's
    prediction interpolated), with the measured temperature held back by as much."""
    calls, live = record(plant=DelayedSensor(library(), delay, names=("length", "T")),
                         sensor_delay=delay, use_temperature=True)
    assert live.delay_samples == round(delay / 0.2 + 0.49)
    assert (live.delay_fraction > 0) == (delay == 0.3)
    worst = replay(calls, live, CEKF(live, folder / f"delay_{delay}", "ekf_test_delay"))
    _check(worst)


@pytest.mark.slow
def test_measured_temperature(folder, temperature_run):
    """use_temperature: two channels (2x2 innovation covariance), a temperature outlier."""
    calls, live = temperature_run
    calls = list(calls)     # (the run is shared: the outliers go into a copy)
    cekf = CEKF(live, folder / "temperature", "ekf_test_temperature")
    n_up = [i for i, c in enumerate(calls) if c[0] == "u"]
    for j, k in enumerate(n_up[100::97]):
        m = dict(calls[k][1])
        m["T"] = m["T"] + (8.0 if j % 2 else -8.0)
        calls[k] = ("u", m)
    k = n_up[400]
    calls[k] = ("u", {**calls[k][1], "T": math.nan})
    worst = replay(calls, live, cekf)
    _check(worst)
    assert worst["_last"]["outliers_temperature"] >= 1


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["natural_heat_loss", "two_states", "switches_off"])
def test_other_builds_on_the_standard_sequence(folder, standard_run, variant):
    """The natural heat loss (the thermal step a Runge-Kutta step, not affine), the two-state
    filter (no heat disturbance) and the filter with the monitor, noise adaptation,
    cross-check, gate, jump test and load prior off, on the standard run's measurements and
    powers."""
    calls, _ = standard_run
    if variant == "natural_heat_loss":
        ekf = make_controller("mpc", P.replace(heat_loss_model="natural"),
                              solver="gn").estimator
    elif variant == "two_states":
        ekf = standard_ekf(heat_disturbance=False)
        assert ekf.n == 2
    else:       # every optional part of the update off (no jump can pass 1e6 sigma)
        ekf = standard_ekf(monitor=False, adapt_noise=False, cross_check=False, gate_sigma=0.0,
                           jump_sigma=1e6, load_prior_sigma=0.0, iterations=1)
    worst = replay(calls, ekf, CEKF(ekf, folder / variant, f"ekf_test_{variant}"))
    _check(worst)


@pytest.mark.slow
def test_measured_resistance_with_calibration(folder):
    """Self-sensing (``measure_resistance``: the resistance channel, R_ref calibrated from the
    first resistance), with resistance outliers and a lost resistance sample."""
    calls, live = record(plant="library", measure_resistance=True, drive="voltage")
    assert live.s.use_resistance and live.s.calibrate_R_ref
    n_up = [i for i, c in enumerate(calls) if c[0] == "u"]
    for j, k in enumerate(n_up[120::131]):
        m = dict(calls[k][1])
        m["R"] = m["R"] * (1.05 if j % 2 else 0.95)
        calls[k] = ("u", m)
    k = n_up[333]
    calls[k] = ("u", {**calls[k][1], "R": math.nan})
    worst = replay(calls, live, CEKF(live, folder / "resistance", "ekf_test_resistance"))
    _check(worst)
    assert live.R_calibration is not None
    assert worst["_last"]["outliers_resistance"] >= 1


def test_ambient_set_at_run_time(folder):
    """The believed ambient (the jump test's cooling bound) set in the state after reset gives
    the filter built for that ambient: a length step at a steady state that the jump test
    takes for a possible load jump under a 298.15 K ambient and not under 288.15 K."""
    kw = dict(heat_disturbance=True, q_F=3e-4, q_d=0.02, q_T_rel=0.5)
    cold = EKF(P, T0=288.15, F0=0.981, T_amb=288.15, **kw)
    warm = EKF(P, T0=288.15, F0=0.981, T_amb=298.15, **kw)
    cekf = CEKF(warm, folder / "ambient", "ekf_test_ambient")
    cekf.lib.ekf_test_set_T_amb.argtypes = [ctypes.c_void_p, ctypes.c_double]
    pr = cold.pred
    T = 340.0
    P_hold = pr.power_for_temperature(T, 288.15)
    y = pr.L0 * (1.0 - float(pr.contraction(T, 0.981)))
    calls: list = [("r", T, 0.981)]
    for k in range(260):
        calls += [("u", {"length": y - (0.00457 * pr.L0 if k == 200 else 0.0)}),
                  ("p", P_hold, 288.15)]
    assert replay(calls, warm, cekf)["_last"]["outliers_length"] == 1   # jump taken, undone
    ekf_reset = cekf.reset

    def reset(T0, F0):
        ekf_reset(T0, F0)
        cekf.lib.ekf_test_set_T_amb(cekf.state, 288.15)

    cekf.reset = reset
    worst = replay(calls, cold, cekf)
    _check(worst)
    assert max(worst["_jumps"]) == 0        # no jump considered at the colder ambient


@pytest.fixture(scope="module")
def temperature_run() -> tuple[list, EKF]:
    return record(use_temperature=True)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["lag", "two_nodes_surface", "two_nodes_lag",
                                     "natural_lag"])
def test_thermal_extras(folder, temperature_run, variant):
    """A thermometer lag (the lagged reading a state) and a two-node model (the surface node
    a state, the thermometer on it): the exponential-Euler step of the thermal states by the
    matrix exponential (scipy's expm in Python, a degree-13 Pade in C: equal to rounding), on
    the measurements and powers of a temperature-measuring run."""
    calls, _ = temperature_run
    two = P.replace(thermal_nodes="two")
    params, kw = {"lag": (P, {"T_sensor_lag": 1.0}),
                  "two_nodes_surface": (two, {"T_sensor_at": "surface"}),
                  "two_nodes_lag": (two, {"T_sensor_lag": 0.5}),
                  "natural_lag": (P.replace(heat_loss_model="natural"),
                                  {"T_sensor_lag": 1.0})}[variant]
    ekf = make_controller("mpc", params, solver="gn", use_temperature=True,
                          **kw).estimator
    assert ekf.thermal.n_extra >= 1
    worst = replay(calls, ekf, CEKF(ekf, folder / variant, f"ekf_test_{variant}"))
    _check(worst)


# ------------------------------------------------------------------------------ safety
def test_state_is_plain_data_save_restore_and_two_instances(standard_run, standard):
    """A copy of the state continues bit for bit (an FMU state is a memcpy); two instances in
    one process do not share anything."""
    calls, _ = standard_run
    _, a = standard
    b = CEKF.__new__(CEKF)
    b.__dict__.update(a.__dict__)
    b.state = ctypes.create_string_buffer(len(a.state.raw))
    b.out = Estimate()

    def run(c, part):
        seq = []
        for cl in part:
            if cl[0] == "r":
                c.reset(cl[1], cl[2])
            elif cl[0] == "u":
                seq.append(c_fields(c.update(cl[1])))
            else:
                c.predict(cl[1], cl[2])
        return seq

    half = len(calls) // 2
    run(a, calls[:half])
    saved = a.state.raw
    assert a.check() == 0
    first = run(a, calls[half:])
    b.state = ctypes.create_string_buffer(saved, len(saved))
    assert b.check() == 0
    # interleaved with another instance running from the start: no shared state
    again = run(b, calls[half:])
    run(a, calls[:half])
    assert len(first) == len(again) > 100
    for p, q in zip(first, again, strict=True):
        assert all(np.array_equal(np.atleast_1d(p[k]), np.atleast_1d(q[k])) for k in p)
    # a state that no run can hold is refused
    bad = bytearray(saved)
    bad[0:8] = np.array([math.nan]).tobytes()
    b.state = ctypes.create_string_buffer(bytes(bad), len(bad))
    assert b.check() != 0


def test_non_finite_measurements_never_give_a_nan_state_and_reset_reproduces(standard):
    ekf, cekf = standard
    rng = np.random.default_rng(5)
    pr = ekf.pred
    cekf.reset(T_AMB, 0.981)
    first = []
    for k in range(300):
        y = pr.L0 * (1.0 - float(pr.contraction(330.0, 0.981))) + 1e-5 * rng.standard_normal()
        y = [math.nan, math.inf, -math.inf, y, y, y][k % 6] if k > 50 else y
        e = cekf.update({"length": y})
        first.append(c_fields(e)["T"])
        assert all(math.isfinite(getattr(e, f)) for f in FIELDS[:6])
        assert cekf.check() == 0
        cekf.predict(0.5)
    end = c_fields(cekf.estimate)
    # reset reproduces the run bit for bit
    rng = np.random.default_rng(5)
    cekf.reset(T_AMB, 0.981)
    for k in range(300):
        y = pr.L0 * (1.0 - float(pr.contraction(330.0, 0.981))) + 1e-5 * rng.standard_normal()
        y = [math.nan, math.inf, -math.inf, y, y, y][k % 6] if k > 50 else y
        assert c_fields(cekf.update({"length": y}))["T"] == first[k]
        cekf.predict(0.5)
    again = c_fields(cekf.estimate)
    assert all(np.array_equal(np.atleast_1d(end[k]), np.atleast_1d(again[k])) for k in end)


def test_careless_inputs_match_python(folder):
    """Random sequences with careless measurements (NaN, inf, zero, negative, far off) and
    powers from 0 to 10 W: the C filter follows the Python one, and no non-finite length or
    temperature makes the state non-finite."""
    ekf = make_controller("mpc", P, solver="gn", use_temperature=True).estimator
    cekf = CEKF(ekf, folder / "careless", "ekf_test_careless")
    rng = np.random.default_rng(11)
    pr = ekf.pred
    junk = [math.nan, math.inf, -math.inf, 0.0, -0.05, 1.0, 1e3]
    calls: list = [("r", T_AMB, 0.981)]
    T = T_AMB
    for k in range(600):
        T = T + 0.05 * rng.normal() + (0.3 if (k // 100) % 2 == 0 else -0.3)
        length = pr.L0 * (1.0 - float(pr.contraction(T, 0.981 + 0.5 * (k > 300))))
        meas = {"length": length + 1e-5 * rng.normal(), "T": T + 0.1 * rng.normal()}
        if rng.random() < 0.15:
            meas["length"] = junk[rng.integers(len(junk))]
        if rng.random() < 0.15:
            meas["T"] = junk[rng.integers(len(junk))]
        calls += [("u", meas), ("p", float(rng.uniform(0.0, 10.0)), T_AMB)]
    worst = replay(calls, ekf, cekf)
    _check(worst)
    est = cekf.estimate
    assert all(math.isfinite(getattr(est, f)) for f in FIELDS[:6]) and cekf.check() == 0


def test_generated_functions_are_the_pythons(standard, folder):
    """ekf_h, ekf_f and ekf_gate in C give the Python Functions' values bit for bit."""
    ekf, cekf = standard
    lib = cekf.lib
    fs = ekf.functions()
    rng = np.random.default_rng(0)
    for name, gen in (
            ("h", lambda: (rng.uniform(290, 420), rng.uniform(0, 3))),
            ("f", lambda: (rng.uniform(290, 420), rng.uniform(-1, 6), rng.uniform(280, 310))),
            ("gate", lambda: (rng.choice([rng.normal() * 1e-4, rng.normal() * 1e-2, math.nan,
                                          math.inf, -math.inf]), rng.uniform(1e-9, 1e-4),
                              float(rng.integers(-3, 4)), 5.0, 3.0, 3.0))):
        fn = getattr(lib, f"ekf_{name}")
        fn.restype = ctypes.c_int
        for _ in range(200):
            args = gen()
            want = np.concatenate([np.asarray(v, dtype=float).ravel(order="F")
                                   for v in fs[name](*args)])
            ins = [ctypes.c_double(a) for a in args]
            arg = (ctypes.POINTER(ctypes.c_double) * 8)(*[ctypes.pointer(v) for v in ins])
            outs = (ctypes.c_double * 8)()
            sizes = [fs[name].nnz_out(i) for i in range(fs[name].n_out())]
            offs = np.cumsum([0, *sizes])
            res = (ctypes.POINTER(ctypes.c_double) * 8)(
                *[ctypes.cast(ctypes.byref(outs, 8 * int(o)), ctypes.POINTER(ctypes.c_double))
                  for o in offs[:-1]])
            iw = (ctypes.c_longlong * 64)()
            w = (ctypes.c_double * 512)()
            assert fn(arg, res, iw, w, 0) == 0
            got = np.array(outs[:int(offs[-1])])
            assert np.array_equal(got, want), (name, args, got, want)


def test_unsupported_settings_are_refused_by_name(tmp_path):
    """Each setting the C filter does not provide is named, with what is supported."""
    check_ekf_supported(standard_ekf())
    for p, kw, word in ((P, {"use_resistance": True, "use_temperature": True},
                         r"use_temperature = True with use_resistance = True"),):
        e = EKF(p, T0=T_AMB, F0=0.981, heat_disturbance=True, **kw)
        with pytest.raises(ValueError, match=word):
            check_ekf_supported(e)
        with pytest.raises(ValueError, match=word):
            write_ekf_sources(e, tmp_path)
        assert not list(tmp_path.iterdir())      # refused before anything is written
