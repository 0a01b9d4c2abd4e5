"""The antagonistic pair as an SSP: ``tcp-muscle build-pair-ssp`` writes two muscle FMUs, two
PID controller FMUs and the pulley joint FMU with their connections and parameter values (the
SSP 1.0 schema checked); ecos runs it.

ecos is a Jacobi master (every FMU steps, then the connections are exchanged: a one-sample
delay on each connection); the project runtime's pair with that coupling order
(``antagonistic.run_pair_jacobi``: the Python joint of ``model.pulley``, integrated by scipy)
gives ecos's joint angle within 1e-9 rad at every sample (measured 7e-15 rad), its commands
within 1e-9 W. The joint FMU alone is the closed-form damped oscillator with both tendons taut,
and refuses bad parameters by name when they are set, before the first step."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from tcp_muscle.cli.main import main
from tcp_muscle.experiments.antagonistic import example_references, run_pair_jacobi
from tcp_muscle.experiments.pair_ssp import run_ecos_pair
from tcp_muscle.experiments.ssp import SSD, validate_ssd
from tcp_muscle.fmu_build.joint_fmu import build_joint_fmu
from tcp_muscle.model import pulley as pl

JOINT = pl.Pulley(r=0.01, J=2e-4, b=2e-3, k=40.0, F_pre=1.0, L_ref=(0.11, 0.11))
DURATION = 60.0          # the example's first step (20 s) and its settling


@pytest.fixture(scope="module")
def ssps(tmp_path_factory) -> dict[int, Path]:
    d = tmp_path_factory.mktemp("pair_ssp")
    out = {}
    for v in (3, 2):
        out[v] = d / f"pair{v}.ssp"
        assert main(["build-pair-ssp", "--fmi-version", str(v), "--out", str(out[v])]) == 0
    return out


@pytest.fixture(scope="module")
def ecos_runs(ssps) -> dict[int, dict[str, np.ndarray]]:
    return {v: run_ecos_pair(ssps[v], DURATION, 0.2, example_references()) for v in (3, 2)}


@pytest.fixture(scope="module")
def joints(tmp_path_factory) -> dict[int, Path]:
    d = tmp_path_factory.mktemp("joint")
    return {v: build_joint_fmu(d / f"joint{v}.fmu", JOINT, v, k_max=90.0) for v in (3, 2)}


def test_the_archive_holds_five_components_and_validates_against_the_ssp_schema(ssps,
                                                                                  tmp_path):
    with zipfile.ZipFile(ssps[3]) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/controller.fmu",
                                        "resources/joint.fmu", "resources/muscle.fmu"]
        z.extractall(tmp_path)
    ssd = tmp_path / "SystemStructure.ssd"
    validate_ssd(ssd)
    root = ET.parse(ssd).getroot()
    comps = {c.get("name"): c.get("source") for c in root.iter(f"{{{SSD}}}Component")}
    assert comps == {"muscle_1": "resources/muscle.fmu", "muscle_2": "resources/muscle.fmu",
                     "controller_1": "resources/controller.fmu",
                     "controller_2": "resources/controller.fmu",
                     "joint": "resources/joint.fmu"}
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in root.iter(f"{{{SSD}}}Connection")}
    want = set()
    for i in (1, 2):
        m, c = f"muscle_{i}", f"controller_{i}"
        want |= {(m, "length", c, "length"), (c, "P_heat", m, "P_heat"),
                 (m, "length", "joint", f"L_{i}"), ("joint", f"F_{i}", m, "F_load")}
    assert conns == want
    md = read_model_description(str(tmp_path / "resources" / "joint.fmu"))
    assert md.modelExchange is None and md.coSimulation is not None
    for v in md.modelVariables:                  # every variable documented, reals with units
        assert v.description, v.name
        if v.type == "Float64" and v.name != "rtol":
            assert v.unit, v.name


@pytest.mark.slow
@pytest.mark.parametrize("v", [3, 2])
def test_ecos_runs_the_pair_as_the_runtime_does_in_the_same_coupling_order(ecos_runs, v,
                                                                          tmp_path):
    a = ecos_runs[v]
    b = run_pair_jacobi(DURATION, example_references(), fmi_version=v, workdir=tmp_path)
    assert np.allclose(a["time"], b["time"], rtol=0, atol=1e-9)
    assert np.max(np.abs(a["theta"] - b["theta"])) <= 1e-9          # [rad], every sample
    assert np.max(np.abs(a["omega"] - b["omega"])) <= 1e-8          # [rad/s]
    for key in ("P1", "P2"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-9, key         # [W]
    for key in ("T1", "T2"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-9, key         # [K]
    for key in ("F1", "F2", "L1", "L2"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-9, key
    # the run does something: muscle 1 shortened after 20 s winds the joint to a positive
    # angle, and at the end of the plateau the tendons' torques balance
    assert a["theta"][-1] > 0.4 and abs(a["F1"][-1] - a["F2"][-1]) < 1e-3


@pytest.mark.slow
def test_the_fmi2_pair_is_the_fmi3_pair(ecos_runs):
    a, b = ecos_runs[3], ecos_runs[2]
    for key in ("theta", "omega", "F1", "F2", "P1", "P2", "T1", "T2"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-12, key


class Joint:
    """One joint FMU instance through fmpy, FMI 3.0 or 2.0, with its log."""

    def __init__(self, path: Path, start: bool = True):
        md = read_model_description(str(path))
        self.v3 = md.fmiVersion.startswith("3")
        self.vr = {x.name: x.valueReference for x in md.modelVariables}
        self.log: list[str] = []
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=extract(str(path)),
                       modelIdentifier=md.coSimulation.modelIdentifier, instanceName="j")
        if self.v3:
            self.fmu.instantiate(logMessage=lambda env, st, cat, msg:
                                 self.log.append(msg.decode()))
            self.fmu.enterInitializationMode(startTime=0.0)
        else:   # callbacks of its own, not fmpy's process-wide logger proxy
            from tcp_muscle.runtime.plant import fmi2_callbacks

            cb = fmi2_callbacks(lambda env, name, st, cat, msg: self.log.append(msg.decode()))
            self._callbacks = cb
            self.fmu.instantiate(callbacks=cb)
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.t = 0.0
        if start:
            self.fmu.exitInitializationMode()

    def set(self, **values):
        if values:
            (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(
                [self.vr[k] for k in values], [float(x) for x in values.values()])

    def get(self, *names):
        return list((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(
            [self.vr[k] for k in names]))

    def step(self, h):
        self.fmu.doStep(self.t, h)
        self.t += h


@pytest.mark.parametrize("v", [3, 2])
def test_the_joint_fmu_with_held_lengths_is_the_damped_oscillator(joints, v):
    """Both tendons taut, the lengths held: J th'' + b th' + 2 k r^2 th = r k (s1 - s2), s_i
    the muscles' shortenings; the closed-form underdamped response from rest after one step
    of h, and the torque balance at rest."""
    L = (0.108, 0.1105)
    wn2 = 2 * JOINT.k * JOINT.r**2 / JOINT.J
    th_inf = JOINT.r * JOINT.k * ((JOINT.L_ref[0] - L[0]) - (JOINT.L_ref[1] - L[1])) \
        / (JOINT.J * wn2)
    a = JOINT.b / (2 * JOINT.J)
    wd = math.sqrt(wn2 - a * a)
    for h in (0.05, 0.2, 1.0):
        j = Joint(joints[v])
        j.set(L_1=L[0], L_2=L[1])
        j.step(h)
        th, om = j.get("theta", "omega")
        e = math.exp(-a * h)
        assert th == pytest.approx(th_inf * (1 - e * (math.cos(wd * h) + a / wd
                                                      * math.sin(wd * h))), rel=1e-8,
                                   abs=1e-12)
        assert om == pytest.approx(th_inf * e * (wn2 / wd) * math.sin(wd * h), rel=1e-7,
                                   abs=1e-10)
    j = Joint(joints[v])
    j.set(L_1=L[0], L_2=L[1])
    for _ in range(60):                               # 12 s: ~60 time constants 1/a
        j.step(0.2)
    th, F1, F2 = j.get("theta", "F_1", "F_2")
    assert th == pytest.approx(th_inf, rel=1e-9)
    assert F1 == pytest.approx(F2, rel=1e-9) and F1 > 0


@pytest.mark.parametrize("v", [3, 2])
def test_a_slack_tendon_pulls_nothing_and_the_fmu_integrates_as_the_runtime(joints, v):
    """Muscle 1 lengthened beyond the tendon's pretension stretch: tendon 1 slack (0 N), the
    joint pulled by tendon 2 alone; the FMU's steps are scipy's RK45 of model.pulley.step."""
    L = (0.11 + 3 * JOINT.F_pre / JOINT.k, 0.11)
    j = Joint(joints[v])
    j.set(L_1=L[0], L_2=L[1])
    assert j.get("F_1", "F_2") == [0.0, JOINT.F_pre]
    x = np.zeros(2)
    for _ in range(10):
        j.step(0.2)
        x = pl.step(JOINT, x, L, 0.2)
        th, om = j.get("theta", "omega")
        assert abs(th - x[0]) <= 1e-12 and abs(om - x[1]) <= 1e-11
    assert x[0] < -0.1                                # wound towards muscle 2


@pytest.mark.parametrize("v", [3, 2])
def test_a_serialized_state_continues_the_joint_bit_for_bit(joints, v):
    j = Joint(joints[v])
    j.set(L_1=0.108, L_2=0.1105)
    for _ in range(3):
        j.step(0.2)
    f = j.fmu
    state = f.getFMUState() if v == 3 else f.getFMUstate()
    blob = f.serializeFMUState(state) if v == 3 else f.serializeFMUstate(state)
    t = j.t
    first = []
    for _ in range(3):
        j.step(0.2)
        first.append(j.get("theta", "omega", "F_1", "F_2"))
    state2 = f.deserializeFMUState(blob) if v == 3 else f.deSerializeFMUstate(blob)
    (f.setFMUState if v == 3 else f.setFMUstate)(state2)
    j.t = t
    again = []
    for _ in range(3):
        j.step(0.2)
        again.append(j.get("theta", "omega", "F_1", "F_2"))
    assert again == first and first[0][0] != first[-1][0]


@pytest.mark.parametrize("v", [3, 2])
def test_careless_inputs_are_refused_by_name_and_the_joint_goes_on(joints, v):
    j = Joint(joints[v])
    for value in (math.nan, math.inf, 0.0, -0.1):
        with pytest.raises(FMICallException):
            j.set(L_1=value)
        assert any(re.search(r"input L_1 = .* is (not finite|out of range); allowed: "
                             r"\(0, inf\) m", m) for m in j.log), j.log
    with pytest.raises(FMICallException):
        j.set(r=0.02)                                   # fixed after initialization
    with pytest.raises(FMICallException):
        j.fmu.doStep(0.0, 0.0)                          # no step of 0 s
    assert j.get("L_1", "theta", "r") == [0.11, 0.0, 0.01]   # nothing changed
    j.set(L_1=0.108)
    j.step(0.2)
    assert j.get("theta")[0] > 0.0


BAD = [("r", 0.0, r"\(0, inf\) m"), ("J", -1.0, r"\(0, inf\) kg.m2"),
       ("b", math.nan, r"\[0, inf\) N.m.s/rad"), ("k", 90.0, r"\(0, 90\) N/m \(below the "
                                                        "muscle's stiffness"),
       ("F_pre", math.inf, r"\[0, inf\) N"), ("L_ref_1", 0.0, r"\(0, inf\) m")]


@pytest.mark.parametrize("v", [3, 2])
@pytest.mark.parametrize("name, value, allowed", BAD)
def test_bad_joint_parameters_are_refused_by_name_at_instantiation(joints, v, name, value,
                                                                   allowed):
    """Set in initialization mode (as a master applies an SSP's parameter values): refused
    with the parameter's name, value and range; the instance goes on with a good value."""
    j = Joint(joints[v], start=False)
    with pytest.raises(FMICallException):
        j.set(**{name: value})
    assert any(re.search(f"parameter {name} = .* is out of range; allowed: {allowed}", m)
               for m in j.log), j.log
    j.set(**{name: 0.11 if name == "L_ref_1" else getattr(JOINT, name)})
    j.fmu.exitInitializationMode()
    j.set(L_1=0.11, L_2=0.11)
    j.step(0.2)
    assert j.get("theta") == [0.0]                     # at rest: nothing moves


@pytest.mark.slow
def test_a_value_the_fmu_refuses_in_the_archive_stops_the_ecos_run(ssps, tmp_path):
    """ecos goes on with the FMU's start value when a parameter value of the SSD is refused;
    run_ecos_pair reads every bound value back after initialization and names the one."""
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(ssps[3]) as z, zipfile.ZipFile(bad, "w") as o:
        for n in z.namelist():
            data = z.read(n)
            if n == "SystemStructure.ssd":
                root = ET.fromstring(data)
                comp = next(c for c in root.iter(f"{{{SSD}}}Component")
                            if c.get("name") == "joint")
                par = next(p for p in comp.iter() if p.get("name") == "k")
                next(iter(par)).set("value", "90.0")
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            o.writestr(n, data)
    with pytest.raises(ValueError, match=r"bad.ssp: joint.k = 90.0 was refused by the FMU "
                       r"\(it holds 40.0\); the FMU's range: \[.*, 81.7"):
        run_ecos_pair(bad, 1.0, 0.2, example_references())


def test_a_stiff_tendon_or_a_bad_joint_is_refused_before_anything_is_built(capsys, tmp_path):
    for argv, msg in ((["--tendon-stiffness", "500"], "tendon stiffness k = 500.0 N/m: "
                       "allowed: (0, "), (["--damping", "-1"], "pulley b = -1.0: allowed"),
                      (["--out", str(tmp_path / "pair.zip")], "must end in .ssp")):
        out = [] if "--out" in argv else ["--out", str(tmp_path / "p.ssp")]
        assert main(["build-pair-ssp", *argv, *out]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "p.ssp").exists()
    with pytest.raises(ValueError, match=r"parameter k = 95.0 is out of range; allowed: "
                       r"\(0, 90\) N/m \(below the muscle's stiffness"):
        build_joint_fmu(tmp_path / "j.fmu", pl.Pulley(r=0.01, J=2e-4, b=2e-3, k=95.0,
                                                       F_pre=1.0, L_ref=(0.11, 0.11)),
                        k_max=90.0)


def test_model_exchange_is_refused_with_the_joints_own_reason(joints):
    # the FMI layer's text for a Co-Simulation-only core comes from the core's builder
    from fmpy.fmi3 import FMU3Model

    path = joints[3]
    md = read_model_description(str(path))
    log: list[str] = []
    m = FMU3Model(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="j")
    with pytest.raises(Exception, match="nstantiate"):
        m.instantiate(logMessage=lambda env, st, cat, msg: log.append(msg.decode()))
    assert any("Co-Simulation only (the joint's state is integrated inside each step)" in x
               for x in log), log
    assert not any("controller" in x for x in log), log
