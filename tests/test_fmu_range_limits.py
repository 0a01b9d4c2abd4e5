"""The limits of the model's range in Model Exchange: event indicators at the temperature range
of the Table 1 CTE law end the simulation at the crossing, the FMI way (terminateSimulation
with a message naming the limit), in fmpy (CVode locating the event) and in a C host (explicit
Euler, CompletedIntegratorStep), for the native and the Python core, FMI 3.0 and 2.0. The start
value of T is checked against its range before the simulation starts.
"""

from __future__ import annotations

import math
import os
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from tcp_muscle.fmu_build.core_build import fmi_headers
from tcp_muscle.model import OverloadError, coil_equilibrium, presets, thermal
from tcp_muscle.model import coil as coil_module
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_code

HERE = Path(__file__).parent
KINDS = [("native", 3), ("native", 2), ("python", 3), ("python", 2)]
P_HOT = 20.0   # W: far beyond what the range allows in steady state
T_MAX = coil_module.T_MAX


def crossing_time(P: float) -> float:
    """When T reaches T_max from T_amb under P (closed form of the lumped thermal ODE) [s]."""
    p = presets.paper_3x3()
    tau, G = thermal.time_constant(p), thermal.conductance(p)
    return -tau * math.log(1.0 - (T_MAX - 298.15) * G / P)


@pytest.fixture(scope="module")
def fmus():
    """The four default FMUs, the run's shared builds (tests only read them)."""
    return {(core, v): built(core, fmi_version=v) for core, v in KINDS}


SIMULATE = """
import sys
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1], fmi_type="ModelExchange", stop_time=60.0, output_interval=0.01,
                 start_values={"P_heat": float(sys.argv[2]), "F_load": float(sys.argv[3])},
                 output=["T"])
print("END", repr(float(r["time"][-1])), repr(float(r["T"][-1])), repr(float(max(r["T"]))))
"""
#: a load under which the paper muscle's mechanics stay in range up to T_max
F_MID = 0.6


def simulate(fmu: Path, P: float, F: float) -> tuple[float, float, float, str]:
    # its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_code(SIMULATE, str(fmu), repr(P), repr(F), timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    t_end, T_end, T_top = map(float, r.stdout.split("END ")[1].split())
    return t_end, T_end, T_top, r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("core,v", KINDS)
def test_fmpy_model_exchange_ends_at_the_upper_temperature_limit(fmus, core, v):
    t_end, T_end, T_top, out = simulate(fmus[core, v], P_HOT, F_MID)
    t_star = crossing_time(P_HOT)
    assert 1.0 < t_star < 10.0
    # the run stops at the crossing (the last output point before it), never beyond the range
    assert t_star - 0.011 <= t_end <= t_star, (t_end, t_star)
    assert T_top <= T_MAX and T_end <= T_MAX
    assert f"reached the upper limit T_max = {T_MAX:g} K" in out, out
    assert "the simulation ends" in out


@pytest.mark.slow
@pytest.mark.parametrize("core,v", KINDS)
def test_fmpy_model_exchange_ends_where_the_load_can_no_longer_be_carried(fmus, core, v):
    """Under 100 g the rope's surface strain reaches strain_limit below T_max: the run ends
    there, at the temperature where the library's own equilibrium starts to refuse."""
    F = 0.981
    t_end, T_end, T_top, out = simulate(fmus[core, v], P_HOT, F)
    assert "the coil equilibrium left the model's range" in out, out
    assert "exceeds strain_limit" in out and "the simulation ends" in out
    T_event = float(out.split("left the model's range: temperature = ")[1].split()[0])
    p = presets.paper_3x3()
    coil_equilibrium(p, T_event - 0.05, F)              # inside: an equilibrium
    with pytest.raises(OverloadError, match="strain_limit"):
        coil_equilibrium(p, T_event + 0.05, F)          # beyond: none
    assert T_top < T_event < T_MAX and t_end < crossing_time(P_HOT)


@pytest.mark.slow
@pytest.mark.parametrize("core,v", KINDS)
def test_c_host_model_exchange_terminates_at_the_limit(fmus, tmp_path, core, v):
    exe = tmp_path / "host"
    subprocess.run(["cc", "-std=gnu11", "-O1", "-Wall", "-Werror", f"-I{fmi_headers()}",
                    str(HERE / "c_host" / "portable_host.c"), "-o", str(exe), "-ldl", "-lm"],
                   check=True, capture_output=True)
    x = tmp_path / "x"
    with zipfile.ZipFile(fmus[core, v]) as z:
        z.extractall(x)
    md = read_model_description(str(fmus[core, v]))
    vr = {m.name: m.valueReference for m in md.modelVariables}
    lib = next((x / "binaries").glob("*/*.so"))
    env = dict(os.environ, VR_P=str(vr["P_heat"]), VR_F=str(vr["F_load"]), VR_T=str(vr["T"]),
               VR_L=str(vr["length"]),
               FMU_RESOURCES=str(x / "resources") + "/" if v == 3 else (x / "resources").as_uri())
    dt = 1e-3
    r = subprocess.run([str(exe), str(lib), md.guid, str(v), "me", "60", repr(dt), "60",
                        repr(P_HOT), repr(F_MID)], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0 and "DONE ok" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
    t_end = float(r.stdout.split("TERMINATED ")[1].split()[0])
    # explicit Euler overshoots by at most one step; its first-order error shifts the crossing
    assert abs(t_end - crossing_time(P_HOT)) < 0.02, (t_end, crossing_time(P_HOT))
    assert "reached the upper limit T_max" in r.stdout


START = """
import sys
from fmpy import read_model_description, extract
from fmpy.fmi3 import FMU3Model
from fmpy.fmi2 import FMU2Model
path, T = sys.argv[1], float(sys.argv[2])
md = read_model_description(path)
cls = FMU3Model if md.fmiVersion.startswith("3") else FMU2Model
f = cls(guid=md.guid, unzipDirectory=extract(path),
        modelIdentifier=md.modelExchange.modelIdentifier)
f.instantiate()   # fmpy's own logger prints the FMU's messages
vr = {v.name: v.valueReference for v in md.modelVariables}
try:
    f.setReal([vr["T"]], [T]) if not md.fmiVersion.startswith("3") else f.setFloat64([vr["T"]], [T])
    print("SET OK")
except Exception as e:
    print("SET REFUSED", e)
"""


@pytest.mark.parametrize("core,v", [("native", 3), ("native", 2), ("python", 3)])
@pytest.mark.parametrize("T", [-1.0, 500.0, float("nan")])
def test_start_value_of_T_out_of_range_is_refused(fmus, core, v, T):
    r = run_code(START, str(fmus[core, v]), repr(T), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "SET REFUSED" in r.stdout, r.stdout
    assert "start value T" in r.stdout + r.stderr and "allowed: [233.15, 453.15] K" in \
        r.stdout + r.stderr, r.stdout + r.stderr


def test_event_indicators_are_the_distances_to_the_limits(fmus):
    md = read_model_description(str(fmus["native", 3]))
    assert md.numberOfEventIndicators == 3
    names = {v.valueReference: v.name for v in md.modelVariables}
    with zipfile.ZipFile(fmus["native", 3]) as z:
        xml = z.read("modelDescription.xml").decode()
    assert [names[int(s.split('"')[1])] for s in xml.split("<EventIndicator ")[1:]] == \
        ["T_min_margin", "T_max_margin", "equilibrium_indicator"]
    md2 = read_model_description(str(fmus["native", 2]))
    assert md2.numberOfEventIndicators == 3
