"""The native FMU backend, FMI 2.0 variant: fmpy validation and runs, the Python-backed FMU's
values and errors, derivatives against finite differences, FMU state, dependencies, and a run
in an FMI 2.0 C host with an empty environment (subprocesses, as in test_native_fmu.py)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from tcp_muscle.fmu_build.core_build import fmi_headers
from tcp_muscle.model import coil_equilibrium, presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_path

HERE = Path(__file__).parent
COMPARE = HERE / "fixtures" / "native_compare.py"
OUTPUTS = ["T", "length", "contraction", "actuation_strain", "stiffness", "recovery_torque",
           "bending_moment", "end_torque", "heat_loss", "der(T)"]
STEEP = dict(coil_angle=math.radians(10.0))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("native2")
    py = built("python")
    n2 = built("native", "TCPMuscleNative2.fmu", fmi_version=2)
    steep = built("native", "TCPMuscleNative2.fmu", presets.paper_3x3(**STEEP), fmi_version=2)
    n3 = built("native", "TCPMuscleNative3.fmu", fmi_version=3)
    return dict(native=n2, steep=steep, native3=n3, python=py, dir=d)


def run(mode: str, fmu: Path, args: dict | None = None):
    # its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_path(COMPARE, mode, str(fmu), json.dumps(args or {}), timeout=900)
    assert r.returncode == 0, f"{mode} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[7:])


def test_validate_clean_fmi2_and_dependencies(fmus):
    assert validate_fmu(str(fmus["native"])) == []
    md = read_model_description(str(fmus["native"]))
    assert md.fmiVersion == "2.0" and md.modelExchange and md.coSimulation
    assert md.modelExchange.providesDirectionalDerivative
    v = {x.name: x for x in md.modelVariables}
    assert (v["E1"].causality, v["E1"].variability) == ("local", "constant")
    assert (v["h_conv"].causality, v["h_conv"].variability) == ("parameter", "tunable")
    m3 = read_model_description(str(fmus["native3"]))
    # FMI 3.0's variables and value references, without the implicit independent variable
    assert [(x.name, x.valueReference, x.unit) for x in md.modelVariables] == \
        [(x.name, x.valueReference, x.unit) for x in m3.modelVariables if x.name != "time"]
    with zipfile.ZipFile(fmus["native"]) as z:
        so = fmus["dir"] / "TCPMuscle2.so"
        so.write_bytes(z.read("binaries/linux64/TCPMuscle.so"))
    readelf = shutil.which("readelf")
    assert readelf, "readelf (binutils) is needed for this test"
    out = subprocess.run([readelf, "-d", str(so)], capture_output=True, text=True,
                         check=True).stdout
    needed = sorted(x.split("[")[1].rstrip("]") for x in out.splitlines() if "(NEEDED)" in x)
    assert needed == ["libc.so.6", "libm.so.6"], needed


def test_fmi2_in_fmpy_equals_fmi3_and_the_library(fmus):
    sig = np.array([(0.0, 3.0), (40.0, 3.0), (40.0, 0.0), (80.0, 0.0)],
                   dtype=[("time", float), ("P_heat", float)])
    kw = dict(stop_time=80.0, output_interval=0.5, input=sig, output=OUTPUTS[:-1])
    p = presets.paper_3x3()
    for kind in ("ModelExchange", "CoSimulation"):
        a = simulate_fmu(str(fmus["native"]), fmi_type=kind, **kw)
        b = simulate_fmu(str(fmus["native3"]), fmi_type=kind, **kw)
        assert a["T"].max() > 370.0
        for name in OUTPUTS[:-1]:
            assert np.array_equal(a[name], b[name]), (kind, name)   # the same core
        for row in a[::20]:
            s = coil_equilibrium(p, float(row["T"]), 0.981)
            assert abs(row["length"] - s.length) <= 1e-9 * s.length


def test_fmi2_equals_python_backed_on_a_grid(fmus):
    args = dict(temperatures=[250.0, 330.0, 420.0, 460.0], loads=[0.0, 0.5, 1.5, 3.0, 20.0],
                ambients=[250.0, 400.0])
    a, b = run("grid", fmus["native"], args), run("grid", fmus["python"], args)
    scale = {n: max(abs(r["out"][n][1]) for r in b if r["out"][n][0] == 0) for n in OUTPUTS}
    n_err = 0
    for ra, rb in zip(a, b, strict=True):
        for name in OUTPUTS:
            (sa, va), (sb, vb) = ra["out"][name], rb["out"][name]
            assert sa == sb, (name, ra["T"], ra["F"], sa, sb)
            n_err += sa != 0
            if sa == 0:
                assert abs(va - vb) <= 1e-9 * max(abs(vb), 1e-4 * scale[name]), (name, ra, vb)
    assert n_err > 10


def test_fmi2_errors(fmus):
    cases = [dict(name="overload", set={"F_load": 50.0}), dict(name="P<0", set={"P_heat": -1.0}),
             dict(name="T out", T=460.0),
             dict(name="overload cs", kind="cs", set={"F_load": 50.0}, h=0.1)]
    a = run("errors", fmus["native"], dict(cases=cases))
    for c in cases:
        assert a[c["name"]][0] == 3 and a[c["name"]][1], (c, a[c["name"]])
    assert "cannot carry" in a["overload"][1]
    p = presets.paper_3x3(**STEEP)
    cases = [dict(name="contact", T=400.0), dict(name="no convergence", T=450.0),
             dict(name="cs", kind="cs", h=300.0, retry=1.0,
                  set={"P_heat": thermal.power_for_temperature(p, 450.0, 298.15)})]
    a = run("errors", fmus["steep"], dict(cases=cases))
    assert a["contact"][0] == 3 and "adjacent coil turns touch" in a["contact"][1]
    assert a["no convergence"][0] == 3 and "did not converge" in a["no convergence"][1]
    assert a["cs"][0] == 2 and "discarded" in a["cs"][1]   # fmi2Discard, rolled back
    # rolled back; the FMU is then in StepFailed, where fmi2DoStep is forbidden (FMI 2.0 state
    # table: the master restores a state or resets first)
    assert a["cs:rollback"] == [True, True, 3]


def test_fmi2_directional_derivatives_and_state(fmus):
    d = run("derivatives", fmus["native"], dict(
        T=360.0, F=0.8, P=1.0, T_amb=300.0, h=dict(T=1e-3, F_load=1e-4, P_heat=1e-3,
                                                    T_amb=1e-3)))
    for k in d["knowns"]:
        for i, u in enumerate(d["unknowns"]):
            fd, dd = d["fd"][k][i], d["dd"][k][i]
            assert abs(dd - fd) <= 1e-5 * max(abs(fd), 1e-12) + 1e-9, (u, k, dd, fd)
    r = run("states", fmus["native"])
    assert r["first"] == r["again"] == r["other"]
    assert r["foreign"] == [3, True]


@pytest.mark.parametrize("kind", ["me", "cs"])
def test_fmi2_c_host_with_empty_environment(fmus, kind):
    exe = fmus["dir"] / "host2"
    if not exe.exists():
        subprocess.run(["cc", "-Wall", "-Werror", "-O1", f"-I{fmi_headers()}",
                        str(HERE / "c_host" / "host2.c"), "-o", str(exe), "-ldl", "-lm"],
                       check=True)
    d = fmus["dir"] / "x2"
    if not d.exists():
        with zipfile.ZipFile(fmus["native"]) as z:
            z.extractall(d)
    md = read_model_description(str(fmus["native"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    P, F, t_end = 2.0, 0.981, 20.0
    cmd = ["env", "-i", str(exe), str(d), "TCPMuscle", md.guid, kind, str(t_end), "0.01",
           str(vr["P_heat"]), str(P), str(vr["F_load"]), str(F), str(vr["T"]),
           str(vr["length"])]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0 and "DONE ok" in r.stdout, r.stdout + r.stderr
    assert "fmuGUID" in r.stdout
    res = dict(x.split("=") for x in r.stdout.split("RESULT ")[1].splitlines()[0].split())
    T = float(res[f"vr{vr['T']}"])
    p = presets.paper_3x3()
    tau, G = thermal.time_constant(p), thermal.conductance(p)
    T_exact = 298.15 + P / G * (1 - math.exp(-t_end / tau))
    assert abs(T - T_exact) < (1e-9 if kind == "cs" else 0.05), (T, T_exact)
    assert abs(float(res[f"vr{vr['length']}"]) - coil_equilibrium(p, T, F).length) < 1e-12


def test_cli_native_with_params_compiles_them_in(tmp_path):
    pfile = tmp_path / "p.json"
    presets.paper_3x3(coil_length=0.12, h_conv=30.0).to_json(str(pfile))
    out = tmp_path / "M2.fmu"
    r = subprocess.run([sys.executable, "-m", "tcp_muscle.cli", "build-fmu", "--backend",
                        "native", "--fmi-version", "2", "--params", str(pfile), "--out",
                        str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "FMI 2.0" in r.stdout
    v = {x.name: x for x in read_model_description(str(out)).modelVariables}
    assert float(v["coil_length"].start) == 0.12 and v["coil_length"].variability == "constant"
    assert float(v["h_conv"].start) == 30.0
    res = simulate_fmu(str(out), fmi_type="CoSimulation", stop_time=1.0, output_interval=0.5,
                       output=["length"])
    p = presets.paper_3x3(coil_length=0.12, h_conv=30.0)
    L = coil_equilibrium(p, 298.15, 0.981).length
    assert abs(res["length"][-1] - L) <= 1e-9 * L
