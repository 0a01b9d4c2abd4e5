"""The MPC controller as an FMU (``tcp-muscle build-controller-fmu --controller mpc``): the MPC
and its EKF in plain C behind the project's FMI layer, FMI 3.0 and 2.0 Co-Simulation.

The same controller, not a second one: the C written again from the Python controller's own
lines (temperature limits, reference table) equals them on random inputs bit for bit, and
closed loops with the FMU controller equal the Python MPCController that runs the same
generated C (``track --controller mpc --solver c``) at every sample (standard scenario, the
muscle FMU as the plant). Safe: careless inputs are skipped or refused with a message, random
call sequences never crash or give NaN, a saved state continues bit for bit, a step allocates
nothing.
"""

from __future__ import annotations

import ctypes
import json
import math
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from tcp_muscle.cli.main import main
from tcp_muscle.controllers.controller_fmu import (
    IDENTIFIER,
    FMUController,
    build_mpc_fmu,
    preview_table,
)
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.experiments.loop import TrackingSettings, make_controller, make_plant, run_loop
from tcp_muscle.experiments.scenarios import reference_from_points
from tcp_muscle.model import presets
from tests.test_controller_fmu import Slave

HERE = Path(__file__).parent
CORE = HERE.parent / "fmu_build" / "cores" / "controller"
P = presets.paper_3x3()
SC = TrackingSettings(controller="mpc").make_scenario()


TABLE = preview_table(SC.reference, SC.duration + 40.0, 0.2, SC.reference.steps)
REF = reference_from_points(*TABLE, name="standard_table")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[tuple[int, str], Path]:
    """MPC controller FMUs: FMI 3.0 and 2.0 with the standard preview table (power drive),
    FMI 3.0 voltage drive with the table, FMI 3.0 without a table."""
    d = tmp_path_factory.mktemp("mpc_fmus")
    out = {}
    for key, kw in (((3, "power"), {}), ((2, "power"), {}), ((3, "voltage"),
                                                            dict(drive="voltage"))):
        out[key] = build_mpc_fmu(d / f"mpc{key[0]}{key[1]}.fmu", make_controller("mpc", P, **kw),
                                 key[0], reference=TABLE)
    out[3, "hold"] = build_mpc_fmu(d / "hold.fmu", make_controller("mpc", P), 3)
    return out


def _loop(ctrl, kind: str = "fmu", duration: float | None = None, drive: str = "power",
          seed: int = 0, steps=None):
    pl = make_plant(kind, P, SC.T_amb, SC.T_amb, SC.load, 1e-5, seed, drive=drive)
    try:
        return run_loop(pl, ctrl, REF, duration or SC.duration, 0.2, SC.load,
                        SC.load_steps if steps is None else steps, SC.T_amb,
                        L0=prediction(P).L0)
    finally:
        pl.close()
        if isinstance(ctrl, FMUController):
            ctrl.close()


def _rmse(tr) -> float:
    return math.sqrt(float(np.mean((tr.contraction - tr.reference) ** 2)))


#: the variants' loops [s]: the cold start, the reference's step at 5 s (heating at the
#: power limit) and its step at 35 s, each of the variant's own paths (estimator, plan)
#: taken at every sample
VARIANT_DURATION = 40.0


def _heated_for_the_second_step(tr, ctrl) -> bool:
    """The loop heated at the power limit ahead of the reference's step at 35 s (the plan
    sees it coming): the step was in the run."""
    return bool(tr.P[tr.time > 30.0].max() >= ctrl.mpc.s.P_max - 1e-9)


# ------------------------------------------------------------------ the hand C against Python

@pytest.fixture(scope="module")
def host():
    from tcp_muscle.fmu_build.host_library import load_host_library

    return load_host_library("mpcctl_test", [HERE / "c_host" / "mpcctl_limits_host.c"], [CORE])


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def test_the_c_temperature_limits_are_the_python_methods_bit_for_bit(host):
    """MPCController.temperature_limits against mpcctl_limits.h on 1500 random estimates
    (covariances over five decades, loads where the strain limit binds and where it does not,
    consistent or not, wary or not), with and without the strain table: the same doubles."""
    ctrl = make_controller("mpc", P)
    mpc = ctrl.mpc
    f = host.tcpm_test_temperature_limits
    f.restype = ctypes.c_double
    D = ctypes.c_double
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (
        mpc.node_times, mpc.dT_dz0, mpc.dT_dd,
        [mpc.s.T_max, mpc.s.T_margin, ctrl.k_sigma, ctrl.backoff_horizon, ctrl.widen_max,
         ctrl.inconsistent_margin, ctrl.inconsistent_max, ctrl.length_excess_max])]
    strain = ctrl.strain
    tables = [np.ascontiguousarray(x, dtype=float) for x in (
        strain.loads, strain.temperatures, strain.curvature_drops)]
    rng = np.random.default_rng(7)
    binding = 0
    for _ in range(1500):
        A = rng.normal(size=(2, 2)) * rng.choice([1e-3, 1e-2, 0.1, 1.0, 3.0])
        est = dict(cov_zd=A @ A.T, F=float(rng.choice([rng.uniform(-0.5, 4.0), 0.981, 2.2])),
                   std_F=abs(float(rng.normal())) * 0.1, consistent=bool(rng.random() < 0.6),
                   wary=bool(rng.random() < 0.3), inconsistency=float(rng.uniform(0, 20)),
                   inconsistency_K=float(rng.uniform(0, 15)),
                   length_temperature_excess=float(rng.uniform(-5, 60)), T=330.0)
        cov = np.ascontiguousarray(est["cov_zd"])
        for with_strain in (True, False):
            ctrl.strain = strain if with_strain else None
            want, T_strain = ctrl.temperature_limits(est)
            got = np.zeros(mpc.N)
            got_strain = f(mpc.N, mpc.nz, *[_ptr(a) for a in arrays[:3]], _ptr(arrays[3]),
                           _ptr(cov), D(est["F"]), D(est["std_F"]), int(est["consistent"]),
                           int(est["wary"]), D(est["inconsistency"]),
                           D(est["inconsistency_K"]), D(est["length_temperature_excess"]),
                           len(strain.loads) if with_strain else 0,
                           *[_ptr(a) for a in tables], D(strain.T_low), _ptr(got))
            assert np.array_equal(want, got), (est, want - got)
            assert got_strain == T_strain
            binding += with_strain and T_strain < mpc.s.T_max
    ctrl.strain = strain
    assert binding > 100    # the strain limit bound in many of them


def test_the_c_preview_interpolation_is_reference_from_points(host):
    """ctrl_shared.h's table_reference against reference_from_points: at the table's own
    times (steps: the later row), between them, before the first and after the last row."""
    t, y = (np.asarray(v, dtype=float) for v in TABLE)
    ref = reference_from_points(t, y)
    rng = np.random.default_rng(3)
    tq = np.concatenate([t, t + 1e-12, t - 1e-12, rng.uniform(-5.0, t[-1] + 5.0, 5000),
                         0.2 * np.arange(1, 1500) + 0.2 * 7])
    out = np.zeros_like(tq)
    f = host.tcpm_test_table_reference
    f.restype = None
    f(_ptr(t), _ptr(y), len(t), _ptr(tq), len(tq), _ptr(out))
    assert np.array_equal(out, ref(tq))
    one = np.zeros(3)
    f(_ptr(t[:1]), _ptr(y[:1]), 1, _ptr(tq[:3]), 3, _ptr(one))
    assert np.all(one == y[0])


# ------------------------------------------------------------------ the closed loop

@pytest.fixture(scope="module")
def standard_python():
    """``track --controller mpc --solver c``'s loop of the standard scenario (240 s), the
    muscle FMU as the plant: recorded once, the FMI 3.0 and 2.0 loops compared with it."""
    return _loop(make_controller("mpc", P, solver="c"))


#: the FMI 3.0 loop runs the whole scenario; the 2.0 one (the same C core behind the other
#: FMI layer) the first 100 s: both steps up, the power limit, the cooling step at 65 s
#: (zero power) and the settling after it
STANDARD_DURATION = {3: SC.duration, 2: 100.0}


@pytest.mark.parametrize("v", [3, 2])
def test_closed_loop_with_the_muscle_fmu_equals_the_python_mpc(fmus, standard_python, v):
    """The standard scenario (240 s for FMI 3.0, its first 100 s for 2.0; reference as the
    preview table, the unannounced load step at 120 s), length noise 1e-5 m, the muscle FMU
    as the plant: the FMU's commands within 1e-6 W of ``track --controller mpc --solver c``'s
    at every sample (they are equal), its estimates equal, and the same RMSE within 1e-6
    relative."""
    duration = STANDARD_DURATION[v]
    n = round(duration / 0.2)
    b = _loop(FMUController(fmus[v, "power"]), duration=duration)
    a = standard_python
    assert a.status == b.status == "ok" and a.P.size == 1200 and b.P.size == n
    a_P = a.P[:n]
    assert np.max(np.abs(a_P - b.P)) <= 1e-6
    for k in ("T_est", "F_est", "d_est"):
        assert np.max(np.abs(getattr(a, k)[:n] - getattr(b, k))) <= 1e-9, k
    rmse_a = math.sqrt(float(np.mean((a.contraction[:n] - a.reference[:n]) ** 2)))
    assert abs(rmse_a - _rmse(b)) <= 1e-6 * rmse_a
    assert b.P.max() > 4.0 and b.P.min() == 0.0   # it saturated both ways
    if v == 3:    # the whole scenario: the load step at 120 s was in the loop
        assert b.time[-1] > SC.load_steps[0][0]


def test_the_voltage_drive_gives_the_python_mpcs_voltages(fmus):
    """Voltage drive (the plan capped by V_max^2 / R at the predicted temperatures, the first
    move converted at the sample's mid-point resistance), library plant, 80 s with a 2.0 N
    load from 40 s (the strain limit binds): voltages and heating powers equal."""
    steps = [(40.0, 2.0)]
    py = make_controller("mpc", P, drive="voltage", solver="c")
    a = _loop(py, "library", 80.0, "voltage", seed=3, steps=steps)
    b = _loop(FMUController(fmus[3, "voltage"]), "library", 80.0, "voltage", seed=3,
              steps=steps)
    assert a.status == b.status == "ok"
    assert a.V is not None and b.V is not None and b.V.max() > 1.0
    assert np.max(np.abs(a.V - b.V)) <= 1e-9 and np.max(np.abs(a.P - b.P)) <= 1e-9
    assert min(e["T_strain"] for e in py.log) < 393.15   # the strain limit was active


def test_measuring_the_temperature_too_gives_the_python_mpcs_commands(tmp_path):
    """``--measure temperature``: the FMU's input T (the plant's core temperature) goes into
    the EKF as the Python controller's does; 40 s, library plant."""
    ctrl = make_controller("mpc", P, use_temperature=True)
    path = build_mpc_fmu(tmp_path / "t.fmu", ctrl, 3, reference=TABLE)
    md = read_model_description(str(path))
    assert any(x.name == "T" and x.causality == "input" for x in md.modelVariables)
    py = make_controller("mpc", P, use_temperature=True, solver="c")
    a = _loop(py, "library", VARIANT_DURATION)
    b = _loop(FMUController(path), "library", VARIANT_DURATION)
    assert a.status == b.status == "ok" and _heated_for_the_second_step(a, py)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9 and np.max(np.abs(a.T_est - b.T_est)) <= 1e-9


def test_self_sensing_gives_the_python_mpcs_commands(tmp_path):
    """``--measure resistance``: the FMU's input R (the plant's heater resistance, noise 2e-3
    Ohm) goes into the EKF, the model's R_ref calibrated by the first one, as the Python
    controller's does; 40 s, library plant."""
    ctrl = make_controller("mpc", P, use_resistance=True)
    path = build_mpc_fmu(tmp_path / "r.fmu", ctrl, 3, reference=TABLE)
    md = read_model_description(str(path))
    assert any(x.name == "R" and x.causality == "input" and x.unit == "Ohm"
               for x in md.modelVariables)

    def run(c):
        pl = make_plant("library", P, SC.T_amb, SC.T_amb, SC.load, 1e-5, 0,
                        measure_resistance=True, noise_resistance=2e-3)
        try:
            return run_loop(pl, c, REF, VARIANT_DURATION, 0.2, SC.load, [], SC.T_amb,
                            L0=prediction(P).L0)
        finally:
            pl.close()
            if isinstance(c, FMUController):
                c.close()

    py = make_controller("mpc", P, use_resistance=True, solver="c")
    a = run(py)
    b = run(FMUController(path))
    assert a.status == b.status == "ok" and a.P.max() > 1.0
    assert _heated_for_the_second_step(a, py)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9 and np.max(np.abs(a.T_est - b.T_est)) <= 1e-9


def test_a_told_sensor_delay_gives_the_python_mpcs_commands(tmp_path):
    """``--sensor-delay 0.3`` (a fractional number of samples: the estimator compares the
    length with its interpolated prediction and brings the estimate forward), the plant's
    length 0.3 s late: 40 s, library plant, the Python controller's commands."""
    path = build_mpc_fmu(tmp_path / "d.fmu", make_controller("mpc", P, sensor_delay=0.3), 3,
                         reference=TABLE)

    from tcp_muscle.runtime.sensors import rig_plant

    def run(c):
        pl = rig_plant(make_plant("library", P, SC.T_amb, SC.T_amb, SC.load, 1e-5, 0),
                       length_delay=0.3, seed=0)
        try:
            return run_loop(pl, c, REF, VARIANT_DURATION, 0.2, SC.load, [], SC.T_amb,
                            L0=prediction(P).L0)
        finally:
            pl.close()
            if isinstance(c, FMUController):
                c.close()

    py = make_controller("mpc", P, sensor_delay=0.3, solver="c")
    a = run(py)
    b = run(FMUController(path))
    assert a.status == b.status == "ok" and a.P.max() > 1.0
    assert _heated_for_the_second_step(a, py)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9 and np.max(np.abs(a.T_est - b.T_est)) <= 1e-9


def test_without_a_table_the_reference_is_held_over_the_horizon(fmus):
    """The FMU built without a preview table plans for contraction_ref held: the Python
    controller with a reference that holds r(t) over its horizon gives the same commands."""
    py = make_controller("mpc", P, solver="c")
    inner = py.control

    def control(t, meas, reference, T_amb=None):
        r = float(reference(np.array([t]))[0])
        return inner(t, meas, lambda tt: np.full(np.shape(tt), r), T_amb)

    py.control = control
    a = _loop(py, "library", VARIANT_DURATION)
    b = _loop(FMUController(fmus[3, "hold"]), "library", VARIANT_DURATION)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9 and a.P.max() > 1.0
    assert a.P[a.time > 35.0].max() >= py.mpc.s.P_max - 1e-9   # the step, not foreseen


# ------------------------------------------------------------------ safe by construction

@pytest.mark.parametrize("v", [3, 2])
def test_a_saved_state_continues_bit_for_bit(fmus, v):
    """getFMUState / setFMUState and the serialized form mid-run (after a skipped sample and
    the QP's warm starts): the continuation is the same doubles; a corrupted byte is
    refused."""
    s = Slave(fmus[v, "power"])
    rng = np.random.default_rng(5)
    L0 = prediction(P).L0
    # a cold muscle (contraction -0.09) warming towards the table's -0.02
    lengths = L0 * (1.0 + np.concatenate([np.linspace(0.09, 0.05, 40),
                                          np.full(40, 0.04)]) + rng.normal(0, 1e-4, 80))
    lengths[25] = math.nan
    names = ("P_heat", "T_est", "F_est", "d_est", "std_T", "T_limit", "contraction_planned")

    def run(k0, k1):
        rows = []
        for k in range(k0, k1):
            s.set(length=lengths[k])
            s.step()
            rows.append(s.get(*names) + [s.get_int("status")])
        return np.array(rows)

    run(0, 30)
    t30 = s.t
    state = s.fmu.getFMUState() if s.v3 else s.fmu.getFMUstate()
    blob = bytes(s.fmu.serializeFMUState(state) if s.v3 else s.fmu.serializeFMUstate(state))
    first = run(30, 80)
    (s.fmu.setFMUState if s.v3 else s.fmu.setFMUstate)(state)
    s.t = t30
    again = run(30, 80)
    restored = (s.fmu.deserializeFMUState if s.v3 else s.fmu.deSerializeFMUstate)(blob)
    (s.fmu.setFMUState if s.v3 else s.fmu.setFMUstate)(restored)
    s.t = t30
    third = run(30, 80)
    assert np.array_equal(first, again) and np.array_equal(first, third)
    assert first[:, 0].max() > 1.0 and np.all(np.isfinite(first))
    bad = bytearray(blob)
    bad[len(bad) // 2] ^= 4
    with pytest.raises(FMICallException):
        (s.fmu.deserializeFMUState if s.v3 else s.fmu.deSerializeFMUstate)(bytes(bad))


def test_two_instances_in_one_process_do_not_share_state(fmus):
    """Two instances of one FMU binary (one library in the process: no static mutable data,
    each its own QP workspace) stepped in turn with different measurements give what each
    gives alone."""
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave

    path = fmus[3, "power"]
    md = read_model_description(str(path))
    vr = {x.name: x.valueReference for x in md.modelVariables}
    d = extract(str(path))
    L0 = prediction(P).L0
    runs = {"a": L0 * np.linspace(1.09, 1.03, 40), "b": L0 * np.linspace(1.02, 1.06, 40)}

    def make(name):
        f = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=IDENTIFIER,
                      instanceName=name)
        f.instantiate()
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        return f

    def step(f, k, length):
        f.setFloat64([vr["length"]], [float(length)])
        f.doStep(0.2 * k, 0.2)
        return f.getFloat64([vr["P_heat"], vr["T_est"], vr["F_est"]])

    alone = {}
    for name, lengths in runs.items():
        f = make(name)
        alone[name] = [step(f, k, x) for k, x in enumerate(lengths)]
        f.terminate()
        f.freeInstance()
    fa, fb = make("a"), make("b")
    both: dict[str, list] = {"a": [], "b": []}
    for k in range(40):
        both["a"].append(step(fa, k, runs["a"][k]))
        both["b"].append(step(fb, k, runs["b"][k]))
    for f in (fa, fb):
        f.terminate()
        f.freeInstance()
    shutil.rmtree(d, ignore_errors=True)
    assert np.array_equal(np.array(both["a"]), np.array(alone["a"]))
    assert np.array_equal(np.array(both["b"]), np.array(alone["b"]))
    assert not np.array_equal(np.array(alone["a"]), np.array(alone["b"]))


@pytest.mark.parametrize("v", [3, 2])
def test_unusable_measurements_are_skipped_and_careless_settings_refused(fmus, v):
    s = Slave(fmus[v, "power"])
    L0 = prediction(P).L0
    for k in range(5):
        s.set(length=L0 * (1 + 0.09 - 0.004 * k))
        s.step()
        assert s.get_int("status") == 0
    for n, bad in enumerate([math.nan, math.inf, -math.inf, -1e-3, 0.0, 1.0], start=1):
        s.set(length=bad)
        s.step()
        assert s.get_int("status") == 1 and s.get_int("n_skipped") == n
        out = s.get("P_heat", "T_est", "F_est", "d_est", "std_T", "T_limit")
        assert all(math.isfinite(x) for x in out) and 0.0 <= out[0] <= s.get("P_max")[0]
    s.set(length=L0 * 1.05)
    s.step()
    assert s.get_int("status") == 0
    with pytest.raises(FMICallException):
        s.fmu.doStep(s.t, 0.1)                       # another step size
    with pytest.raises(FMICallException):
        s.fmu.doStep(s.t + 1.0, 0.2)                 # another communication point
    for name, x in (("k_sigma", -1.0), ("widen_max", 0.5), ("T_margin", math.nan),
                    ("T_amb", 1000.0), ("contraction_ref", math.inf), ("P_max", 3.0),
                    ("dt", 0.1)):
        with pytest.raises(FMICallException):
            s.set(**{name: x})
    if v == 3:
        text = "\n".join(s.log)
        assert "communicationStepSize = 0.10000000000000001 s is not the controller's" in text
        assert "parameter k_sigma = -1 is out of range; allowed: [0, 100] 1" in text
        assert "P_max = 4.5577" in text and "is compiled into this controller FMU" in text
    s.set(k_sigma=3.0)       # a valid tunable value is taken
    s.step()
    assert s.get_int("status") == 0 and math.isfinite(s.get("P_heat")[0])


@pytest.mark.slow
@pytest.mark.parametrize("v", [3, 2])
def test_random_call_sequences_never_crash_nor_give_nan(fmus, v):
    for seed in (1, 2):
        r = subprocess.run([sys.executable, str(HERE / "fixtures" / "controller_calls.py"),
                            str(fmus[v, "power"]), str(seed), "300"], capture_output=True,
                           text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-2000:]
        res = json.loads(r.stdout.split("RESULT ", 1)[1])
        assert res["counts"]["ok"] > 50 and res["counts"]["error"] > 50, res["counts"]
        assert res["read"] and not any(math.isnan(x) for x in res["read"])


@pytest.mark.slow
def test_a_step_allocates_nothing_valgrind(fmus, tmp_path):
    """The C driver (``tests/c_host/controller_driver.c``) under valgrind: the heap
    allocations of 50 and of 200 samples are the same count (instantiation only: the QP
    workspace), and valgrind finds no memory error."""
    from tcp_muscle.fmu_build.core_build import fmi_headers

    valgrind = shutil.which("valgrind")
    assert valgrind, "valgrind is needed (Debian: apt-get install valgrind)"
    path = fmus[3, "hold"]
    x = tmp_path / "x"
    with zipfile.ZipFile(path) as z:
        z.extractall(x)
    exe = tmp_path / "driver"
    subprocess.run(["cc", "-O1", f"-I{fmi_headers()}", str(HERE / "c_host" /
                    "controller_driver.c"), "-o", str(exe), "-ldl", "-lm"], check=True)
    md = read_model_description(str(path))
    vr = {m.name: m.valueReference for m in md.modelVariables}
    lib = x / "binaries" / "x86_64-linux" / f"{IDENTIFIER}.so"
    allocs = {}
    for n in (50, 200):
        r = subprocess.run([valgrind, "--error-exitcode=9", str(exe), str(lib), md.guid,
                            str(vr["length"]), str(vr["contraction_ref"]), str(vr["P_heat"]),
                            str(n)], capture_output=True, text=True, timeout=900)
        assert r.returncode == 0 and f"STEPS {n}" in r.stdout, r.stderr[-2000:]
        m = re.search(r"total heap usage: ([\d,]+) allocs", r.stderr)
        assert m, r.stderr[-2000:]
        allocs[n] = int(m.group(1).replace(",", ""))
    assert allocs[50] == allocs[200], allocs


# ------------------------------------------------------------------ description, CLI, docs

@pytest.mark.parametrize("v", [3, 2])
def test_every_variable_is_documented_and_the_sources_ship(fmus, v):
    path = fmus[v, "power"]
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        table = z.read("resources/reference.csv").decode()
    for f in ("mpcctl_core.c", "mpc_core.c", "ekf_core.c", "mpc_gen.c", "ekf_gen.c", "daqp.c",
              "DAQP_LICENSE", "tcpm_model.h"):
        assert f"sources/{f}" in names, f
    assert "sources/ctrl_core.c" not in names and "sources/tcpm_core.c" not in names
    assert table.splitlines()[0] == "time,contraction"
    assert len(table.splitlines()) == len(TABLE[0]) + 1
    md = read_model_description(str(path))
    by = {x.name: x for x in md.modelVariables}
    for name in ("length", "contraction_ref", "T_amb"):
        assert by[name].causality == "input"
    for name in ("P_heat", "T_est", "F_est", "d_est", "std_T", "T_limit", "contraction_planned",
                 "consistent", "status", "n_qp_failed"):
        assert by[name].causality == "output", name
    for name in ("k_sigma", "backoff_horizon", "T_margin"):
        assert by[name].variability == "tunable"
    assert by["dt"].variability == "constant" and float(by["dt"].start) == 0.2
    for x in md.modelVariables:
        assert x.description, x.name
        if x.type in ("Float64", "Real") and x.name != "time":
            assert x.unit, x.name
    assert md.modelExchange is None


def test_settings_the_c_core_lacks_are_refused_naming_them(tmp_path):
    """A lagging length sensor (told to the Python EKF) and a slew limit are refused at build
    time with a message naming the setting; nothing is written."""
    ctrl = make_controller("mpc", P)
    ctrl.estimator.s.length_sensor_lag = 0.5      # (the field, where the EKF has it)
    with pytest.raises(ValueError, match=r"length_sensor_lag = 0.5 s.*allowed: 0"):
        build_mpc_fmu(tmp_path / "x.fmu", ctrl, 3)
    with pytest.raises(ValueError, match="slew = 2.0 W/s"):
        build_mpc_fmu(tmp_path / "y.fmu", make_controller("mpc", P, slew=2.0), 3)
    assert not (tmp_path / "x.fmu").exists() and not (tmp_path / "y.fmu").exists()


def test_the_command_line_builds_the_mpc_and_refuses_what_it_cannot(tmp_path, capsys):
    ref = tmp_path / "ref.csv"
    ref.write_text("time,contraction\n0,-0.09\n5,-0.09\n5,-0.02\n60,-0.02\n")
    out = tmp_path / "c.fmu"
    assert main(["build-controller-fmu", "--controller", "mpc", "--reference", str(ref),
                 "--fmi-version", "2", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "MPC + EKF, reference from the preview table ref.csv" in said and out.is_file()
    assert read_model_description(str(out)).fmiVersion == "2.0"
    for args, word in ((["--sensor-lag", "1.0"], "allowed with --controller mpc --measure "
                        "temperature"),
                       (["--sensor-delay", "-0.2"], "allowed: [0, 10] s"),
                       (["--reference", str(tmp_path / "none.csv")], "no such file"),
                       (["--platforms", "x86_64-plan9"], "x86_64-plan9")):
        assert main(["build-controller-fmu", "--controller", "mpc", *args,
                     "--out", str(tmp_path / "x.fmu")]) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1, err


def test_track_runs_an_mpc_controller_fmu(fmus, tmp_path, capsys):
    """``track --controller fmu:MPC.fmu`` with the standard table as the reference equals
    ``track --controller mpc --solver c`` (library plant, 30 s)."""
    ref = tmp_path / "ref.csv"
    ref.write_text("time,contraction\n" + "".join(f"{t!r},{y!r}\n" for t, y in
                                                 zip(*TABLE, strict=True)))
    common = ["--plant", "library", "--duration", "30", "--reference", str(ref)]
    assert main(["track", "--controller", f"fmu:{fmus[3, 'power']}", *common, "--out",
                 str(tmp_path / "a")]) == 0
    fmu = json.loads(capsys.readouterr().out)
    assert main(["track", "--controller", "mpc", "--solver", "c", *common, "--out",
                 str(tmp_path / "b")]) == 0
    py = json.loads(capsys.readouterr().out)
    assert fmu["rmse"] == py["rmse"]


def test_the_docs_variable_table_is_the_generated_one():
    from tcp_muscle.controllers.controller_fmu import markdown_table

    doc = (HERE.parent / "docs" / "controller-fmu.md").read_text()
    assert markdown_table(make_controller("mpc", P, drive="voltage"), preview=True) in doc


# ------------------------------------------------------------ other models, masters, platforms

@pytest.mark.slow
def test_the_natural_heat_loss_gives_the_python_mpcs_commands(tmp_path):
    """The controller's model with the natural heat loss (the MPC linearises the temperature
    rows along the plan, the non-affine path of the generated C): 40 s, library plant, the
    same commands as the Python controller with solver c."""
    p = P.replace(heat_loss_model="natural")
    sc = TrackingSettings(controller="mpc", params=p).make_scenario()
    table = preview_table(sc.reference, sc.duration + 40.0, 0.2, sc.reference.steps)
    ref = reference_from_points(*table)
    path = build_mpc_fmu(tmp_path / "nat.fmu", make_controller("mpc", p), 3, reference=table)

    def run(c):
        pl = make_plant("library", p, sc.T_amb, sc.T_amb, sc.load, 1e-5, 0)
        try:
            return run_loop(pl, c, ref, VARIANT_DURATION, 0.2, sc.load, [], sc.T_amb,
                            L0=prediction(p).L0)
        finally:
            pl.close()
            if isinstance(c, FMUController):
                c.close()

    py = make_controller("mpc", p, solver="c")
    a = run(py)
    b = run(FMUController(path))
    assert a.status == b.status == "ok" and a.P.max() > 1.0
    assert _heated_for_the_second_step(a, py)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("model, kw", [(dict(thermal_nodes="two"), {}),
                                       ({}, dict(use_temperature=True, T_sensor_lag=1.0))])
def test_two_nodes_and_a_lagging_thermometer_give_the_python_mpcs_commands(tmp_path, model,
                                                                          kw):
    """Two thermal nodes (the MPC predicts from both, the EKF estimates the surface node) and
    a thermometer with a told 1 s lag (the EKF's extra state): 40 s, library plant, the
    Python controller's commands within 1e-9 W (the estimator's matrix exponential agrees to
    rounding, ~5e-12 W)."""
    p = P.replace(**model)
    sc = TrackingSettings(controller="mpc", params=p).make_scenario()
    table = preview_table(sc.reference, sc.duration + 40.0, 0.2, sc.reference.steps)
    ref = reference_from_points(*table)
    path = build_mpc_fmu(tmp_path / "m.fmu", make_controller("mpc", p, **kw), 3,
                         reference=table)

    def run(c):
        pl = make_plant("library", p, sc.T_amb, sc.T_amb, sc.load, 1e-5, 0)
        try:
            return run_loop(pl, c, ref, VARIANT_DURATION, 0.2, sc.load, [], sc.T_amb,
                            L0=prediction(p).L0)
        finally:
            pl.close()
            if isinstance(c, FMUController):
                c.close()

    py = make_controller("mpc", p, solver="c", **kw)
    a = run(py)
    b = run(FMUController(path))
    assert a.status == b.status == "ok" and a.P.max() > 1.0
    assert _heated_for_the_second_step(a, py)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9 and np.max(np.abs(a.T_est - b.T_est)) <= 1e-9


@pytest.mark.slow
def test_ecos_runs_the_mpc_loop_as_the_runtime_does(tmp_path):
    """``build-ssp --controller mpc --reference``: ecos (a Jacobi master) runs the archive as
    the project's runtime runs the same algorithm (run_jacobi), within 1e-9, 60 s with the
    standard reference (its first two steps, the power limit)."""
    from tcp_muscle.experiments.ssp import run_ecos, run_jacobi

    ref_csv = tmp_path / "ref.csv"
    ref_csv.write_text("time,contraction\n" + "".join(
        f"{t!r},{y!r}\n" for t, y in zip(*TABLE, strict=True)))
    ssp = tmp_path / "loop.ssp"
    assert main(["build-ssp", "--controller", "mpc", "--reference", str(ref_csv), "--out",
                 str(ssp)]) == 0
    a = run_ecos(ssp, 60.0, 0.2, REF, [])
    b = run_jacobi(ssp, 60.0, 0.2, REF, [])
    for k in ("length", "T", "u"):
        assert np.max(np.abs(a[k] - b[k])) <= 1e-9, k
    assert a["u"].max() > 4.0


@pytest.mark.slow
def test_libcosim_runs_the_fmi2_mpc_loop_as_the_runtime_does(tmp_path):
    """The FMI 2.0 archive in libcosim (its step an integer of nanoseconds: 0.2 s comes back
    as a double within 1e-9 of the sample time, which the FMU accepts): the runtime's Jacobi
    loop within 1e-9 over 40 s (the reference's first two steps, the power limit)."""
    from tcp_muscle.experiments.ssp import build_ssp, run_jacobi, run_libcosim

    ssp = build_ssp(tmp_path / "loop2.ssp", P, fmi_version=2, controller="mpc",
                    reference=TABLE)
    a = run_libcosim(ssp, 40.0, 0.2, REF, [])
    b = run_jacobi(ssp, 40.0, 0.2, REF, [])
    for k in ("length", "T", "u"):
        assert np.max(np.abs(a[k] - b[k])) <= 1e-9, k
    assert a["u"].max() > 4.0


PLATFORM_NAMES = ("x86_64-linux", "aarch64-linux", "x86_64-windows")


@pytest.mark.slow
@pytest.mark.long
def test_every_platform_gives_the_same_commands(tmp_path):
    """``--platforms all`` (zig): the aarch64 binary under qemu-aarch64 and the Windows one
    under wine, driven by the same C host as the host's (tests/c_host/portable_host.c: a held
    reference 0.03 for 3 s then 0, a held measured length), give the host's commands and
    estimates: aarch64 bit for bit, Windows within 1e-9 (its libm; FMI 3.0)."""
    from tcp_muscle.fmu_build.core_build import fmi_headers
    from tcp_muscle.fmu_build.platforms import PLATFORMS, zig_cc

    fmu = tmp_path / "all.fmu"
    assert main(["build-controller-fmu", "--controller", "mpc", "--platforms", "all",
                 "--out", str(fmu)]) == 0
    x = tmp_path / "x"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(x)
        assert len([n for n in z.namelist() if n.startswith("binaries/")]) == 5
    md = read_model_description(str(fmu))
    vr = {m.name: m.valueReference for m in md.modelVariables}
    env = dict(__import__("os").environ, VR_P=str(vr["contraction_ref"]),
               VR_F=str(vr["length"]), VR_T=str(vr["P_heat"]), VR_L=str(vr["T_est"]))
    rows = {}
    for name in PLATFORM_NAMES:
        exe = tmp_path / f"host-{name}{'.exe' if name.endswith('windows') else ''}"
        cc = ["cc"] if name == "x86_64-linux" else [*zig_cc(), "-target",
                                                    PLATFORMS[name].zig_target]
        libs = [] if name.endswith("windows") else ["-ldl"]
        subprocess.run([*cc, "-std=gnu11", "-O1", f"-I{fmi_headers()}",
                        str(HERE / "c_host" / "portable_host.c"), "-o", str(exe), *libs, "-lm"],
                       check=True, capture_output=True, timeout=900)
        pl = PLATFORMS[name]
        lib = x / "binaries" / pl.folder(3) / f"{IDENTIFIER}{pl.suffix}"
        args = [md.guid, "3", "cs", "6.0", "0.2", "3.0", "0.03", "0.0995"]
        run_env = dict(env)
        if name == "aarch64-linux":
            qemu = shutil.which("qemu-aarch64")
            assert qemu, "qemu-aarch64 is needed (Debian: apt-get install qemu-user)"
            cmd = [qemu, "-L", "/usr/aarch64-linux-gnu", str(exe), str(lib), *args]
        elif name == "x86_64-windows":
            wine = shutil.which("wine64") or shutil.which("wine")
            assert wine, "wine64 is needed (Debian: apt-get install wine64)"
            run_env.update(WINEPREFIX=str(tmp_path / "wine"), WINEDEBUG="-all",
                           WINEDLLOVERRIDES="mscoree,mshtml=")
            cmd = [wine, str(exe), "Z:" + str(lib).replace("/", "\\"), *args]
        else:
            cmd = [str(exe), str(lib), *args]
        r = subprocess.run(cmd, capture_output=True, text=True, env=run_env, timeout=900)
        assert r.returncode == 0 and "DONE ok" in r.stdout, (name, r.stdout[-2000:],
                                                              r.stderr[-2000:])
        rows[name] = [ln for ln in r.stdout.splitlines() if ln.startswith("ROW ")]
    assert len(rows["x86_64-linux"]) == 30
    assert max(float(r.split()[2]) for r in rows["x86_64-linux"]) > 1.0   # it heated
    # aarch64 (glibc's libm, no fused multiply-add: -ffp-contract=off): bit for bit
    assert rows["aarch64-linux"] == rows["x86_64-linux"]
    # Windows: its C library's elementary functions (the equilibrium's exp, log, pow, trig)
    # differ from glibc's in the last bit, and the plan moves by ~1e-12 W
    host = np.array([[float(v) for v in r.split()[1:]] for r in rows["x86_64-linux"]])
    win = np.array([[float(v) for v in r.split()[1:]] for r in rows["x86_64-windows"]])
    assert np.max(np.abs(win - host)) <= 1e-9, np.max(np.abs(win - host), axis=0)
