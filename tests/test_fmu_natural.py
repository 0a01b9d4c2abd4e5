"""The natural-convection heat loss in the FMU: both cores (native, Python) and
every FMI version against the library (model/thermal.py), Model Exchange, Co-Simulation and the
directional derivatives of der(T) and heat_loss.

Each FMU run happens in a subprocess (a crash is a failed assertion, not a dead runner).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.model import presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_code

ROOT = Path(__file__).resolve().parents[1]
P = presets.paper_3x3(heat_loss_model="natural", orientation="horizontal", emissivity=0.8)
T_AMB = 298.15
KINDS = [("native", 3), ("native", 2), ("python", 3), ("python", 2)]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[tuple[str, int], Path]:
    d = tmp_path_factory.mktemp("natural")
    out = {}
    for core, v in KINDS:
        path = d / f"{core}{v}" / "TCPMuscle.fmu"
        out[(core, v)] = built(core, path.name, P, fmi_version=v)
    return out


RUN = """
import json, sys
import numpy as np
from fmpy import simulate_fmu
fmu, kind = sys.argv[1], sys.argv[2]
sig = np.array([(0.0, 3.0), (40.0, 3.0), (40.0, 0.0), (80.0, 0.0)],
               dtype=[("time", np.float64), ("P_heat", np.float64)])
r = simulate_fmu(fmu, fmi_type=kind, stop_time=80.0, output_interval=1.0, input=sig,
                 start_values={"T_amb": 298.15, "T": 298.15}, output=["T", "heat_loss"],
                 relative_tolerance=1e-10)
print(json.dumps({k: r[k].tolist() for k in ["time", "T", "heat_loss"]}))
"""

PARTIALS = """
import ctypes, json, sys
sys.path.insert(0, sys.argv[2])
from tests.fixtures.native_compare import open_fmu, start
f, vr = open_fmu(sys.argv[1], "me")
start(f, "me")
out = []
for T, Pw, Ta in ((380.0, 1.0, 300.0), (298.15, 0.0, 298.15), (420.0, 2.5, 290.0)):
    f.setFloat64([vr["P_heat"], vr["T_amb"]], [Pw, Ta])
    f.setContinuousStates((ctypes.c_double * 1)(T), 1)
    U = [vr["der(T)"], vr["heat_loss"]]
    cols = [list(f.getDirectionalDerivative(U, [vr[k]], [1.0])) for k in ("T", "P_heat", "T_amb")]
    out.append(dict(point=[T, Pw, Ta], cols=cols))
print(json.dumps(out))
"""


def _run(script: str, *args: str) -> str:
    # its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_code(script, *args, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.splitlines()[-1]


def _reference(times: np.ndarray) -> np.ndarray:
    T, out = T_AMB, [T_AMB]
    for k in range(1, len(times)):
        T = thermal.advance(P, T, 3.0 if times[k] <= 40.0 else 0.0, T_AMB,
                            times[k] - times[k - 1])
        out.append(T)
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["CoSimulation", "ModelExchange"])
@pytest.mark.parametrize("core,version", KINDS)
def test_natural_heat_loss_runs_like_the_library(fmus, core, version, kind):
    """Heated at 3 W for 40 s, then cooled, 1 s steps: T within 1e-5 K of the library's
    adaptive solution for the native Co-Simulation step (extrapolated exponential Euler) and
    ME (CVode at 1e-10), 1e-7 K for the Python cores' Co-Simulation (integrated to 1e-12);
    heat_loss equal to the library's at the FMU's T."""
    d = json.loads(_run(RUN, str(fmus[(core, version)]), kind))
    t = np.array(d["time"])
    keep = np.r_[True, np.diff(t) > 0]          # ME reports the input event twice
    t, T, q = t[keep], np.array(d["T"])[keep], np.array(d["heat_loss"])[keep]
    assert T.max() > 360.0                       # the run reaches the regime that matters
    tol = 1e-5 if (core == "native" or kind == "ModelExchange") else 1e-7
    np.testing.assert_allclose(T, _reference(t), rtol=0, atol=tol)
    np.testing.assert_allclose(q, thermal.heat_loss(P, T, T_AMB), rtol=1e-12, atol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("core,version", KINDS)
def test_natural_directional_derivatives(fmus, core, version):
    """d(der(T), heat_loss)/d(T, P_heat, T_amb) from the FMU equal the library's partials
    (complex step), also at T = T_amb where the smooth |dT| keeps them finite."""
    for row in json.loads(_run(PARTIALS, str(fmus[(core, version)]), str(ROOT))):
        T, Pw, Ta = row["point"]
        d_T, d_P, d_Ta = thermal.rhs_partials(P, T, Pw, Ta)
        q_T, q_Ta = thermal.heat_loss_partials(P, T, Ta)
        want = [[d_T, q_T], [d_P, 0.0], [d_Ta, q_Ta]]
        np.testing.assert_allclose(row["cols"], want, rtol=1e-9, atol=1e-15)


SET_TWO = """
import sys
sys.path.insert(0, sys.argv[2])
from fmpy.fmi1 import FMICallException
from tests.fixtures.native_compare import open_fmu
f, vr = open_fmu(sys.argv[1], "me")
try:
    f.setString([vr["thermal_nodes"]], ["two"])
    f.enterInitializationMode()
    f.exitInitializationMode()
    print("accepted")
except FMICallException as e:
    print("refused", int(e.status))
"""


@pytest.mark.slow
@pytest.mark.parametrize("core,v", [("python", 3), ("python", 2)])
def test_two_nodes_set_at_instantiation_are_refused(fmus, core, v):
    """The Python-backed FMUs take fixed parameters before initialisation: thermal_nodes =
    'two' is refused there with an error, not run as a one-node model."""
    out = _run(SET_TWO, str(fmus[(core, v)]), str(ROOT))
    assert out.startswith("refused"), out
