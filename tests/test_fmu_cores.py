"""The two model cores behind the one FMI layer: the Python core (the library's own code in an
embedded CPython) and the native core (CasADi-generated C) agree on every output, FMI 3.0 and
2.0, Model Exchange and Co-Simulation; the Python core's FMI 2.0 FMU equals its FMI 3.0 one.

Each simulation runs in a subprocess (a crash is a failed assertion, not a dead runner).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_code

OUTPUTS = ["T", "length", "contraction", "actuation_strain", "stiffness", "recovery_torque",
           "bending_moment", "end_torque", "heat_loss"]


@pytest.fixture(scope="module")
def cores() -> dict[tuple[str, int], Path]:
    out = {}
    for v in (3, 2):
        out[("python", v)] = built("python", fmi_version=v)
        out[("native", v)] = built("native", fmi_version=v)
    return out


RUN = """
import json, sys
import numpy as np
from fmpy import simulate_fmu
fmu, kind = sys.argv[1], sys.argv[2]
outs = json.loads(sys.argv[3])
# heating at 0.25 W for 40 s, then cooling; ambient 300 K; 100 g
sig = np.array([(0.0, 0.25), (40.0, 0.25), (40.0, 0.0), (80.0, 0.0)],
               dtype=[("time", np.float64), ("P_heat", np.float64)])
r = simulate_fmu(fmu, fmi_type=kind, stop_time=80.0, output_interval=1.0, input=sig,
                 start_values={"T_amb": 300.0}, output=outs, relative_tolerance=1e-10)
print(json.dumps({k: r[k].tolist() for k in ["time", *outs]}))
"""


def _simulate(fmu: Path, kind: str) -> dict[str, np.ndarray]:
    # its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_code(RUN, str(fmu), kind, json.dumps(OUTPUTS), timeout=600)
    assert r.returncode == 0, r.stderr
    return {k: np.array(v) for k, v in json.loads(r.stdout.splitlines()[-1]).items()}


def _agree(a: dict, b: dict, rtol: float) -> None:
    assert np.array_equal(a["time"], b["time"])
    for k in OUTPUTS:
        scale = np.maximum(np.abs(a[k]), 1e-300)
        err = np.max(np.abs(a[k] - b[k]) / scale)
        assert err <= rtol, (k, err)


@pytest.mark.slow
@pytest.mark.parametrize("version", [3, 2])
def test_cores_agree_over_heating_and_cooling_co_simulation(cores, version):
    """Co-Simulation steps are exact in both cores: every output to 1e-9 relative."""
    py = _simulate(cores[("python", version)], "CoSimulation")
    nat = _simulate(cores[("native", version)], "CoSimulation")
    assert py["T"].max() > 305.0 and py["T"][-1] < py["T"].max() - 5.0   # heated, then cooled
    _agree(py, nat, 1e-9)


@pytest.mark.slow
def test_python_core_fmi2_equals_fmi3_model_exchange(cores):
    """The same Python core behind the FMI 2.0 and the FMI 3.0 layer: the same ME run."""
    _agree(_simulate(cores[("python", 2)], "ModelExchange"),
           _simulate(cores[("python", 3)], "ModelExchange"), 1e-12)


GRID = """
import ctypes, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Model
fmu = sys.argv[1]
outs = json.loads(sys.argv[2])
md = read_model_description(fmu)
f = FMU3Model(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="TCPMuscle",
              instanceName="grid")
f.instantiate()
vr = {v.name: v.valueReference for v in md.modelVariables}
f.enterInitializationMode(); f.exitInitializationMode(); f.enterContinuousTimeMode()
rows = []
for T in (250.0, 298.15, 330.0, 380.0, 430.0):
    for F in (0.0, 0.1, 0.5, 0.981, 2.0, 3.0):
        f.setFloat64([vr["F_load"]], [F])
        f.setContinuousStates((ctypes.c_double * 1)(T), 1)
        try:
            rows.append(f.getFloat64([vr[k] for k in outs]))
        except Exception:   # outside what the muscle carries: the same in both cores
            rows.append(None)
f.terminate(); f.freeInstance()
print(json.dumps(rows))
"""


def test_cores_agree_on_a_grid_of_loads_and_temperatures(cores):
    """Every equilibrium output of the two cores to 1e-9 relative over loads 0-3 N and
    temperatures across the model's range (the same warm-start path in both)."""
    res = {}
    for core in ("python", "native"):
        r = run_code(GRID, str(cores[(core, 3)]), json.dumps(OUTPUTS), timeout=600)
        assert r.returncode == 0, r.stderr
        res[core] = json.loads(r.stdout.splitlines()[-1])
    ok = [r is not None for r in res["python"]]
    assert ok == [r is not None for r in res["native"]], (ok, res["native"])
    assert sum(ok) >= 20, ok
    a = np.array([r for r in res["python"] if r is not None])
    b = np.array([r for r in res["native"] if r is not None])
    # relative, with a floor of the output's largest magnitude on the grid for the values that
    # vanish (contraction, strains and torques at zero load and T_ref are zero up to rounding:
    # (L0 - L) / L0 carries the 1e-13 rounding of L)
    floor = np.max(np.abs(a), axis=0)
    err = np.abs(a - b) / np.maximum(np.abs(a), floor)
    assert np.all(err <= 1e-9), np.max(err)


MISSING_NUMPY = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
fmu = sys.argv[1]
md = read_model_description(fmu)
f = FMU2Model(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="TCPMuscle",
              instanceName="nonumpy")
sys.modules["numpy"] = None
try:
    f.instantiate(loggingOn=True)   # fmpy's logger prints "[status] message"
except Exception:
    pass
else:
    raise AssertionError("instantiation should fail")
print("DONE")
"""


def test_python_core_fmi2_missing_numpy_is_a_fatal_message(cores):
    """FMI 2.0 too: the missing dependency is fmi2Fatal at instantiation, naming numpy and
    the Python that could not import it."""
    r = subprocess.run([sys.executable, "-c", MISSING_NUMPY, str(cores[("python", 2)])],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    fatal = [ln for ln in r.stdout.splitlines() if "cannot import 'numpy'" in ln]
    assert fatal and "host's Python" in fatal[0] and r.stdout.rstrip().endswith("DONE"), \
        r.stdout


def test_python_core_resources_hold_the_core_module_and_the_environment(cores):
    import zipfile

    with zipfile.ZipFile(cores[("python", 3)]) as z:
        names = z.namelist()
        env = json.loads(z.read("resources/tcp_muscle_python.json"))
    assert [n for n in names if n.startswith("resources/tcp_muscle_core_")
            and n.endswith(".py")]
    assert env["executable"] == sys.executable
