"""The controller as an FMU (``tcp-muscle build-controller-fmu``): the PID in plain C behind the
project's FMI layer, FMI 3.0 and 2.0 Co-Simulation.

The same controller, not a second one: closed loops with the FMU controller equal the Python
PID's sample for sample (the standard scenario against the muscle FMU, and a heavy-load run
with the strain guard binding, power and voltage drive, that checks the C written again from
the Python law). Safe: careless inputs are skipped or refused with a message, random call
sequences never crash or give NaN, a saved state continues bit for bit.
"""

from __future__ import annotations

import json
import math
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave

from tcp_muscle.cli.main import main
from tcp_muscle.controllers.controller_fmu import IDENTIFIER, FMUController
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.experiments.loop import TrackingSettings, make_controller, make_plant, run_loop
from tcp_muscle.model import presets
from tests.fixtures.fmu_builds import built_controller
from tests.fixtures.fork_server import run_path

HERE = Path(__file__).parent
P = presets.paper_3x3()


@pytest.fixture(scope="module")
def fmus() -> dict[tuple[int, str], Path]:
    """Controller FMUs built by the command line: FMI 3.0 and 2.0, power and voltage drive
    (the run's shared builds; tests only read them)."""
    return {(v, drive): built_controller(v, drive) for v in (3, 2)
            for drive in ("power", "voltage")}


def _loop(ctrl, kind: str, steps, drive: str = "power", seed: int = 0, noise: float = 1e-5):
    sc = TrackingSettings(controller="pid").make_scenario()
    pl = make_plant(kind, P, sc.T_amb, sc.T_amb, sc.load, noise, seed, drive=drive)
    try:
        return run_loop(pl, ctrl, sc.reference, sc.duration, 0.2, sc.load,
                        sc.load_steps if steps is None else steps, sc.T_amb,
                        L0=prediction(P).L0)
    finally:
        pl.close()
        if isinstance(ctrl, FMUController):
            ctrl.close()


@pytest.fixture(scope="module")
def runs(fmus):
    """runs(name, *key): a closed loop the tests share, run on first use (the results are
    only read): ``("python pid on the fmu",)`` the Python PID on the standard scenario with the
    muscle FMU as the plant; ``("heavy load", v, drive)`` the FMU controller of that FMI
    version and drive on the heavy-load run (:data:`HEAVY`, the library plant, seed 3)."""
    made: dict = {}

    def get(*key):
        if key not in made:
            if key[0] == "python pid on the fmu":
                made[key] = _loop(make_controller("pid", P), "fmu", None)
            else:
                _, v, drive = key
                made[key] = _loop(FMUController(fmus[v, drive]), "library", HEAVY, drive,
                                  seed=3)
        return made[key]
    return get


#: the heavy-load run: an unannounced 2.0 N load at 60 s, back to 1.2 N at 150 s [(s, N)]
HEAVY = [(60.0, 2.0), (150.0, 1.2)]


@pytest.mark.slow
@pytest.mark.parametrize("v", [3, 2])
def test_closed_loop_with_the_muscle_fmu_equals_the_python_pid(fmus, runs, v):
    """The standard scenario (240 s, the unannounced load step), length noise 1e-5 m, the
    muscle FMU as the plant: every command within 1e-6 W of the Python PID's (they are equal)
    and the same RMSE within 1e-6 relative."""
    a = runs("python pid on the fmu")   # the same run for both versions
    b = _loop(FMUController(fmus[v, "power"]), "fmu", None)
    assert a.status == b.status == "ok" and a.P.size == b.P.size == 1200
    assert np.max(np.abs(a.P - b.P)) <= 1e-6
    ra = math.sqrt(np.mean((a.contraction - a.reference) ** 2))
    rb = math.sqrt(np.mean((b.contraction - b.reference) ** 2))
    assert abs(ra - rb) <= 1e-6 * ra
    assert a.P.max() > 1.0   # it heated


@pytest.mark.parametrize("drive", ["power", "voltage"])
def test_the_c_law_equals_the_python_pid_where_the_strain_guard_binds(runs, drive):
    """A run no other test makes: an unannounced 2.0 N load at 60 s (above the load whose
    strain limit lies below T_max), back to 1.2 N at 150 s, noise seed 3. The strain guard
    caps the reference in the Python PID (its smallest cap is a contraction below the
    reference), and the FMU's commands, model temperature and load estimate are the Python
    controller's to 1e-9."""
    py = make_controller("pid", P, drive=drive)
    a = _loop(py, "library", HEAVY, drive, seed=3)
    b = runs("heavy load", 3, drive)
    assert a.status == b.status == "ok"
    assert py.r_max_min < 0.0   # the guard bound (a cap below any reference)
    assert np.max(np.abs(a.P - b.P)) <= 1e-9
    assert np.max(np.abs(a.F_est - b.F_est)) <= 1e-9
    assert np.max(np.abs(a.T_est - b.T_est)) <= 1e-9
    if drive == "voltage":
        assert a.V is not None and b.V is not None
        assert np.max(np.abs(a.V - b.V)) <= 1e-9 and b.V.max() > 1.0


class Slave:
    """One controller FMU instance through fmpy, FMI 3.0 or 2.0, with its log."""

    def __init__(self, path: Path):
        md = read_model_description(str(path))
        self.v3 = md.fmiVersion.startswith("3")
        self.vr = {x.name: x.valueReference for x in md.modelVariables}
        self.dt = float(md.defaultExperiment.stepSize)
        self.log: list[str] = []
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=extract(str(path)),
                       modelIdentifier=IDENTIFIER, instanceName="c")
        if self.v3:
            self.fmu.instantiate(logMessage=lambda env, st, cat, msg:
                                 self.log.append(msg.decode()))
        else:
            self.fmu.instantiate()
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, **values):
        (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(
            [self.vr[k] for k in values], [float(x) for x in values.values()])

    def get(self, *names):
        return list((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(
            [self.vr[k] for k in names]))

    def get_int(self, name):
        return (self.fmu.getInt32 if self.v3 else self.fmu.getInteger)([self.vr[name]])[0]

    def step(self):
        self.fmu.doStep(self.t, self.dt)
        self.t += self.dt


OUT = ("P_heat", "T_est", "F_est", "contraction_measured", "contraction_ref_used")


@pytest.mark.parametrize("v", [3, 2])
def test_a_step_other_than_the_sample_time_is_refused_and_the_fmu_goes_on(fmus, v):
    s = Slave(fmus[v, "power"])
    s.set(length=0.0995, contraction_ref=0.02)
    with pytest.raises(FMICallException):
        s.fmu.doStep(0.0, 0.1)
    if v == 3:
        assert any("communicationStepSize = 0.10000000000000001 s is not the controller's "
                   "sample time dt = 0.20000000000000001 s" in m for m in s.log), s.log
    assert s.get("P_heat", "T_est") == [0.0, 298.15]   # nothing changed
    s.step()
    assert s.get("P_heat")[0] > 0.0


@pytest.mark.parametrize("v", [3, 2])
def test_model_exchange_is_refused(fmus, v):
    path = fmus[v, "power"]
    md = read_model_description(str(path))
    assert md.modelExchange is None and md.coSimulation is not None
    cls = FMU3Model if v == 3 else FMU2Model
    m = cls(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=IDENTIFIER,
            instanceName="me")
    with pytest.raises(Exception, match="nstantiate"):   # fmpy: 'Failed to instantiate'
        m.instantiate()


@pytest.mark.parametrize("v", [3, 2])
def test_unusable_measurements_are_skipped_holding_command_integrator_and_load(fmus, v):
    s = Slave(fmus[v, "power"])
    L0 = prediction(P).L0
    for k in range(5):
        s.set(length=L0 * (1 - 0.004 * k), contraction_ref=0.03)
        s.step()
    held = s.get(*OUT)
    for n, bad in enumerate([math.nan, math.inf, -math.inf, -1e-3, 0.0, 1.0], start=1):
        s.set(length=bad)
        s.step()
        now = s.get(*OUT)
        assert s.get_int("status") == 1 and s.get_int("n_skipped") == n
        assert now[0] == held[0] and now[2] == held[2]   # command and load estimate held
        assert now[1] > held[1]                          # the model heats with the held power
        assert all(math.isfinite(x) for x in now)
    # the integrator was held: the next usable sample acts as if the skipped ones were not
    # there, except for the model temperature they heated; the command is finite and positive
    s.set(length=L0 * 0.984)
    s.step()
    assert s.get_int("status") == 0 and math.isfinite(s.get("P_heat")[0])


@pytest.mark.parametrize("v", [3, 2])
def test_careless_settings_are_refused_naming_the_variable_and_range(fmus, v):
    s = Slave(fmus[v, "power"])
    for name, x in (("Kp", -1.0), ("Ti", 0.0), ("P_max", math.inf), ("T_amb", 1000.0),
                    ("contraction_ref", math.nan), ("dt", 0.1)):
        with pytest.raises(FMICallException):
            s.set(**{name: x})
    if v == 3:
        text = "\n".join(s.log)
        assert "parameter Kp = -1 is out of range; allowed: (0, inf) W" in text
        assert "input T_amb = 1000 is out of range; allowed: [233.15, 453.15] K" in text
        assert "dt = 0.20000000000000001 is compiled into this controller FMU" in text
    s.set(Kp=2.0 * s.get("Kp")[0])   # a valid tunable value is taken
    s.set(length=0.0995, contraction_ref=0.02)
    s.step()
    assert s.get("P_heat")[0] > 0


@pytest.mark.parametrize("v", [3, 2])
def test_a_saved_state_continues_bit_for_bit(fmus, v):
    s = Slave(fmus[v, "voltage"])
    rng = np.random.default_rng(5)
    lengths = 0.1 * (1 - np.cumsum(rng.uniform(0, 0.002, 60)))
    lengths[25] = math.nan
    refs = np.linspace(0.0, 0.06, 60)

    def run(k0, k1):
        rows = []
        for k in range(k0, k1):
            s.set(length=lengths[k], contraction_ref=refs[k])
            s.step()
            rows.append(s.get("V", "P_heat_planned", "T_est", "F_est", "contraction_cap"))
        return np.array(rows)

    run(0, 20)
    t20 = s.t
    state = s.fmu.getFMUState() if s.v3 else s.fmu.getFMUstate()
    blob = bytes(s.fmu.serializeFMUState(state) if s.v3 else s.fmu.serializeFMUstate(state))
    first = run(20, 60)
    restored = (s.fmu.deserializeFMUState if s.v3 else s.fmu.deSerializeFMUstate)(blob)
    (s.fmu.setFMUState if s.v3 else s.fmu.setFMUstate)(restored)
    s.t = t20
    again = run(20, 60)
    assert np.array_equal(first, again) and first[:, 0].max() > 0
    bad = bytearray(blob)
    bad[len(bad) // 2] ^= 4
    with pytest.raises(FMICallException):
        (s.fmu.deserializeFMUState if s.v3 else s.fmu.deSerializeFMUstate)(bytes(bad))


@pytest.mark.slow
@pytest.mark.parametrize("v", [3, 2])
def test_random_call_sequences_never_crash_nor_give_nan(fmus, v):
    for seed in (1, 2, 3):
        # each in a process of its own: a child of the warm parent (fork_server.py)
        r = run_path(HERE / "fixtures" / "controller_calls.py", str(fmus[v, "power"]),
                     str(seed), "400", timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        res = json.loads(r.stdout.split("RESULT ", 1)[1])
        assert res["counts"]["ok"] > 50 and res["counts"]["error"] > 50, res["counts"]
        assert res["read"] and not any(math.isnan(x) for x in res["read"])


@pytest.mark.parametrize("v", [3, 2])
def test_every_variable_is_documented_with_its_unit_and_sources_ship(fmus, v):
    path = fmus[v, "voltage"]
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert "sources/ctrl_core.c" in names and "sources/ctrl_gen.c" in names
    assert "sources/tcpm_core.c" not in names   # the muscle cores' access is not in it
    assert ("sources/buildDescription.xml" in names) == (v == 3)
    md = read_model_description(str(path))
    by = {x.name: x for x in md.modelVariables}
    for name in ("length", "contraction_ref", "T_amb"):
        assert by[name].causality == "input"
    for name in ("V", "P_heat_planned", "T_est", "F_est", "status", "guard_active"):
        assert by[name].causality == "output"
    for name in ("Kp", "Ti", "P_max", "V_max", "T_margin"):
        assert by[name].causality == "parameter" and by[name].variability == "tunable"
    assert by["dt"].variability == "constant" and float(by["dt"].start) == 0.2
    for x in md.modelVariables:
        assert x.description, x.name
        if x.type in ("Float64", "Real") and x.name != "time":
            assert x.unit, x.name
    assert root.find("ModelExchange") is None


def test_the_command_line_refuses_what_is_not_built_yet(capsys):
    for args, word in ((["--measure", "resistance"], "allowed: length"),
                       (["--measure", "temperature"], "allowed: length"),
                       (["--sensor-delay", "0.2"], "allowed: 0"),
                       (["--dt", "0.5"], "dt = 0.5 s is out of range"),
                       (["--load", "1e9"], "beyond the muscle's capacity"),
                       (["--controller", "mpc", "--load", "1e9"],
                        "beyond the muscle's capacity")):
        assert main(["build-controller-fmu", *args]) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1, err


def test_track_runs_a_controller_fmu_and_checks_it_against_the_loop(fmus, tmp_path, capsys):
    path = fmus[3, "power"]
    assert main(["track", "--controller", f"fmu:{path}", "--plant", "library", "--duration",
                 "20", "--out", str(tmp_path / "a")]) == 0
    fmu = json.loads(capsys.readouterr().out)
    assert main(["track", "--controller", "pid", "--plant", "library", "--duration", "20",
                 "--out", str(tmp_path / "b")]) == 0
    pid = json.loads(capsys.readouterr().out)
    assert fmu["rmse"] == pid["rmse"] and fmu["controller"] == f"fmu:{path}"
    assert main(["track", "--controller", f"fmu:{path}", "--plant", "library", "--dt", "0.1",
                 "--out", str(tmp_path / "c")]) == 2
    assert "its sample time is 0.2 s, the loop's dt = 0.1 s" in capsys.readouterr().err


def test_the_docs_variable_table_is_the_generated_one():
    from tcp_muscle.controllers.controller_fmu import markdown_table

    doc = (HERE.parent / "docs" / "controller-fmu.md").read_text()
    assert markdown_table(make_controller("pid", P, drive="voltage")) in doc


@pytest.mark.slow
def test_a_step_allocates_nothing_valgrind(fmus, tmp_path):
    """The C driver (``tests/c_host/controller_driver.c``) under valgrind: the heap
    allocations of 100 and of 2000 samples are the same count (instantiation only), and
    valgrind finds no memory error."""
    import re
    import shutil

    from tcp_muscle.fmu_build.core_build import fmi_headers

    valgrind = shutil.which("valgrind")
    assert valgrind, "valgrind is needed (Debian: apt-get install valgrind)"
    path = fmus[3, "power"]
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
    for n in (100, 2000):
        r = subprocess.run([valgrind, "--error-exitcode=9", str(exe), str(lib), md.guid,
                            str(vr["length"]), str(vr["contraction_ref"]), str(vr["P_heat"]),
                            str(n)], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0 and f"STEPS {n}" in r.stdout, r.stderr[-2000:]
        m = re.search(r"total heap usage: ([\d,]+) allocs", r.stderr)
        assert m, r.stderr[-2000:]
        allocs[n] = int(m.group(1).replace(",", ""))
    assert allocs[100] == allocs[2000], allocs


@pytest.mark.slow
@pytest.mark.parametrize("v", [3, 2])
def test_the_sources_alone_compile_to_the_same_controller(fmus, runs, tmp_path, v):
    """``sources/`` with its build description (FMI 3.0 ``buildDescription.xml``, FMI 2.0
    ``<SourceFiles>``) compiled as C99 by the system compiler, in place of the shipped
    binary: the same commands on the heavy-load run."""
    import shutil

    from tcp_muscle.fmu_build.core_build import fmi_headers

    x = tmp_path / "x"
    with zipfile.ZipFile(fmus[v, "power"]) as z:
        z.extractall(x)
    md = read_model_description(str(x))
    (bc,) = md.buildConfigurations
    (fs,) = bc.sourceFileSets
    src = x / "sources"
    shutil.rmtree(x / "binaries")
    lib = x / "binaries" / ("x86_64-linux" if v == 3 else "linux64") / f"{IDENTIFIER}.so"
    lib.parent.mkdir(parents=True)
    r = subprocess.run(["cc", "-std=c99", "-O2", "-fPIC", "-shared", f"-I{src}",
                        f"-I{fmi_headers()}", *[str(src / f) for f in fs.sourceFiles], "-o",
                        str(lib), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as z:
        for f in sorted(x.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(x).as_posix())
    a = runs("heavy load", v, "power")   # the shipped binary's run
    b = _loop(FMUController(rebuilt), "library", HEAVY, seed=3)
    assert np.array_equal(a.P, b.P) and a.P.max() > 1.0


@pytest.mark.parametrize("options", [dict(heat_loss_model="natural"),
                                     dict(thermal_nodes="two")])
def test_other_thermal_models_give_the_python_pid_commands(tmp_path, options):
    """The controller's model with the natural heat loss (its thermal step a Runge-Kutta step
    of the nonlinear loss) or two thermal nodes (the lumped step): the generated C gives the
    Python PID's commands on 60 s of the standard scenario."""
    from tcp_muscle.controllers.controller_fmu import build_pid_fmu

    p = P.replace(**options)
    sc = TrackingSettings(controller="pid", params=p).make_scenario()
    path = build_pid_fmu(tmp_path / "c.fmu", make_controller("pid", p))

    def run(c):
        pl = make_plant("library", p, sc.T_amb, sc.T_amb, sc.load, 1e-5, 0)
        try:
            return run_loop(pl, c, sc.reference, 60.0, 0.2, sc.load, [], sc.T_amb,
                            L0=prediction(p).L0)
        finally:
            pl.close()

    a = run(make_controller("pid", p))
    c = FMUController(path)
    b = run(c)
    c.close()
    assert a.status == b.status == "ok" and a.P.max() > 1.0
    assert np.max(np.abs(a.P - b.P)) <= 1e-9
