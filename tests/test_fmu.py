"""The FMI 3.0 FMU: build, modelDescription, outputs vs the library, ME vs CS,
error paths (each in a subprocess, so a crash is a failure), FMU state, two instances,
the isometric variant.

The FMUs are built once per session (session fixture ``fmus``).
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from tcp_muscle.cli.main import main
from tcp_muscle.fmu_build.variables import variable_table
from tcp_muscle.model import (
    OverloadError,
    coil_equilibrium,
    coil_isometric,
    parameter_table,
    presets,
    thermal,
)
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_code

OUTPUTS = ["length", "contraction", "actuation_strain", "stiffness", "recovery_torque",
           "bending_moment", "end_torque", "heat_loss"]
ISO_PARAMS = dict(coil_length=0.12, h_conv=30.0)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory, tcp_fmu):
    d = tmp_path_factory.mktemp("fmu")
    pfile = d / "iso_params.json"
    presets.paper_3x3(**ISO_PARAMS).to_json(str(pfile))

    def iso():   # through the command line's entry point (in this process), with --params
        out = d / "TCPMuscleIsometric.fmu"
        said = io.StringIO()
        with contextlib.redirect_stdout(said):
            rc = main(["build-fmu", "--params", str(pfile), "--causality", "isometric",
                       "--out", str(out)])
        assert rc == 0, said.getvalue()
        assert "Python core, FMI 3.0" in said.getvalue()
        return out

    return dict(isotonic=tcp_fmu, isometric=iso(), dir=d)


#: the isotonic builds the core-independent tests run on: (model core, FMI version)
BUILDS = [("python", 3), ("python", 2), ("native", 3), ("native", 2)]


@pytest.fixture(scope="session")
def build(tmp_path_factory, tcp_fmu):
    """build(core, version, causality="isotonic"): the FMU, built once per session."""

    d = tmp_path_factory.mktemp("builds")
    made = {("python", 3, "isotonic"): tcp_fmu}

    def get(core: str, version: int, causality: str = "isotonic") -> Path:
        key = (core, version, causality)
        if key not in made:
            out = d / f"{core}{version}{causality}" / "TCPMuscle.fmu"
            made[key] = built(core, out.name, causality=causality, fmi_version=version)
        return made[key]

    return get


def _md_root(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# ------------------------------------------------------------------------- build / XML


def test_validate_clean(fmus):
    assert validate_fmu(str(fmus["isotonic"])) == []
    assert validate_fmu(str(fmus["isometric"])) == []


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    # the command line's entry point in this process (``python -m tcp_muscle.cli`` is
    # ``sys.exit(main())``): an uncaught exception would fail the test as a traceback would
    assert main(["build-fmu", "--out", str(tmp_path / "x.zip")]) == 2
    err = capsys.readouterr().err
    assert "must end in .fmu" in err
    assert len(err.strip().splitlines()) == 1
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**presets.paper_3x3().to_dict(), "strain_limit": 3.0}))
    assert main(["build-fmu", "--params", str(bad), "--out", str(tmp_path / "b.fmu")]) == 2
    err = capsys.readouterr().err
    assert "strain_limit" in err and len(err.strip().splitlines()) == 1


def test_model_description_variables(fmus):
    root = _md_root(fmus["isotonic"])
    vars_ = {v.get("name"): v for v in root.find("ModelVariables")}
    for name in ("P_heat", "F_load", "T_amb"):
        assert vars_[name].get("causality") == "input"
    assert "length_set" not in vars_ and "force" not in vars_
    assert float(vars_["P_heat"].get("min")) == 0 and float(vars_["F_load"].get("min")) == 0
    assert vars_["T"].get("unit") == "K" and vars_["T"].get("displayUnit") == "degC"
    assert float(vars_["T"].get("nominal")) == 300.0
    assert vars_["der(T)"].get("derivative") == vars_["T"].get("valueReference")
    for name in OUTPUTS:
        assert vars_[name].get("causality") == "output", name
    assert vars_["time"].get("causality") == "independent"
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    # every model parameter with unit, description, variability and range
    for row in parameter_table():
        v = vars_[row["name"]]
        assert v.get("causality") == "parameter"
        assert row["description"] in v.get("description")
        want = "fixed" if row["kind"] == "structural" else None
        if want:
            assert v.get("variability") == "fixed", row["name"]
        if v.tag == "Float64":
            assert v.get("unit") == row["unit"] and v.get("unit") in units
            lo, hi = float(v.get("min")), float(v.get("max"))
            # FMI min/max are inclusive: the library's bound, or the next double inside it
            # where the library's interval is open
            assert lo == (np.nextafter(row["lo"], np.inf) if row["lo_open"] else row["lo"])
            assert hi == (np.nextafter(row["hi"], -np.inf) if row["hi_open"] else row["hi"])
            assert float(v.get("start")) == row["default"] or row["name"] == "coil_radius"
    assert float(vars_["coil_radius"].get("start")) == presets.paper_3x3().coil_radius
    assert vars_["h_conv"].get("variability") == "tunable"
    assert vars_["coil_length"].get("variability") == "fixed"
    assert vars_["structure"].tag == "String" and vars_["symmetrize_rope"].tag == "Boolean"
    assert vars_["n_bundles"].tag == "Int32"
    # every unit used is defined
    used = {v.get("unit") for v in vars_.values() if v.get("unit")}
    assert used <= units


def test_declared_min_and_start_values_are_accepted(fmus):
    """An engine may initialise a variable with its start or min: the model accepts the start
    values together and the isometric ``length_set`` at its min (which was 0, refused); the
    default experiment spans five thermal time constants. (Parameter min/max are the
    library's per-parameter ranges, closed: see test_model_description_variables; coupled
    constraints such as a non-degenerate section are checked at initialisation.)"""
    for causality in ("isotonic", "isometric"):
        root = _md_root(fmus[causality])
        vars_ = {v.get("name"): v for v in root.find("ModelVariables")}
        given = {}
        for name, v in vars_.items():
            if v.get("causality") == "parameter" and v.tag == "Float64":
                given[name] = float(v.get("start"))
        p = presets.paper_3x3(**given)   # all start values at once
        assert p.coil_length == given["coil_length"]
    iso = {v.get("name"): v for v in _md_root(fmus["isometric"]).find("ModelVariables")}
    p = presets.paper_3x3(**ISO_PARAMS)
    lo, hi = float(iso["length_set"].get("min")), float(iso["length_set"].get("max"))
    assert 0.0 < lo < float(iso["length_set"].get("start")) < hi
    assert coil_isometric(p, p.T_ref, lo).load < 0     # accepted (the coil is pushed)
    with pytest.raises(OverloadError, match="not below the rope length"):
        coil_isometric(p, p.T_ref, np.nextafter(hi, np.inf))   # max: the last length below
    root = _md_root(fmus["isotonic"])
    exp = root.find("DefaultExperiment")
    tau = thermal.time_constant(presets.paper_3x3())
    assert 5 * tau <= float(exp.get("stopTime")) < 5 * tau + 1
    assert float(exp.get("stepSize")) <= tau / 20


def test_model_structure_and_requirements(fmus, tmp_path):
    root = _md_root(fmus["isotonic"])
    vr = {v.get("name"): v.get("valueReference") for v in root.find("ModelVariables")}
    ms = root.find("ModelStructure")
    outs = [e.get("valueReference") for e in ms.findall("Output")]
    assert outs == [vr[n] for n in ["T", *OUTPUTS]]     # T (the state) is an output too
    assert ms.find("Output").get("dependencies") == vr["T"]
    der = ms.findall("ContinuousStateDerivative")
    assert [e.get("valueReference") for e in der] == [vr["der(T)"]]
    assert set(der[0].get("dependencies").split()) == {vr["T"], vr["P_heat"], vr["T_amb"]}
    init = {e.get("valueReference") for e in ms.findall("InitialUnknown")}
    assert init == set(outs) - {vr["T"]} | {vr["der(T)"]}   # T is initial = exact: known
    for tag in ("ModelExchange", "CoSimulation"):
        assert root.find(tag).get("providesDirectionalDerivatives") == "true"
        assert root.find(tag).get("providesAdjointDerivatives") == "true"
    # only the platform with the patched binary is carried
    with zipfile.ZipFile(fmus["isotonic"]) as z:
        platforms = {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/")}
    assert platforms == {"x86_64-linux"}
    # the description names the host's third-party packages with versions
    import numpy

    desc = root.get("description")
    assert f"numpy=={numpy.__version__}" in desc
    assert f"CPython {sys.version_info.major}.{sys.version_info.minor}" in desc
    with zipfile.ZipFile(fmus["isotonic"]) as z:
        names = z.namelist()
        req = z.read("resources/requirements.txt").decode()
        so = z.read("binaries/x86_64-linux/TCPMuscle.so")
    import scipy

    # what the bundled model and the core import by name (scipy: the core's expm, solve_ivp)
    assert req.splitlines() == [f"numpy=={numpy.__version__}", f"scipy=={scipy.__version__}"]
    bundled = [n for n in names if n.startswith("resources/tcp_muscle_")
               and n.endswith("/model/coil.py")]
    assert len(bundled) == 1
    # the binary embeds the build's shared libpython (and needs nothing else of Python)
    so_file = tmp_path / "TCPMuscle.so"
    so_file.write_bytes(so)
    ldd = subprocess.run(["ldd", str(so_file)], capture_output=True, text=True).stdout
    assert "libpython3" in ldd and "not found" not in ldd, ldd


def test_params_json_sets_start_values(fmus):
    root = _md_root(fmus["isometric"])
    vars_ = {v.get("name"): v for v in root.find("ModelVariables")}
    assert float(vars_["coil_length"].get("start")) == ISO_PARAMS["coil_length"]
    assert float(vars_["h_conv"].get("start")) == ISO_PARAMS["h_conv"]
    p = presets.paper_3x3(**ISO_PARAMS)
    L = coil_equilibrium(p, p.T_ref, 0.981).length
    assert float(vars_["length_set"].get("start")) == pytest.approx(L, rel=1e-15)
    assert vars_["force"].get("causality") == "output"
    assert "F_load" not in vars_


def test_variable_table_rejects_unknown_causality():
    with pytest.raises(ValueError, match="causality"):
        variable_table(presets.paper_3x3(), "isobaric")


# ------------------------------------------------------------------------- numerics

PROFILE = np.array([(0.0, 3.0, 0.981), (40.0, 3.0, 0.981), (40.0, 0.0, 1.5), (80.0, 0.0, 1.5)],
                   dtype=[("time", float), ("P_heat", float), ("F_load", float)])


def _rel_err(a, b, scale):
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-6 * scale)


@pytest.fixture(scope="module")
def me_runs(build):
    """me_runs(core, version): the Model Exchange run of :data:`PROFILE` (80 s, CVode at
    rtol 1e-8, rows every 0.25 s) of that build, simulated once and read by the two tests
    below (the outputs against the library at the run's own T, and ME against CS)."""
    made: dict = {}

    def get(core: str, version: int):
        if (core, version) not in made:
            made[core, version] = simulate_fmu(
                str(build(core, version)), fmi_type="ModelExchange", stop_time=80.0,
                output_interval=0.25, relative_tolerance=1e-8, input=PROFILE,
                output=["T", "F_load", *OUTPUTS])
        return made[core, version]
    return get


@pytest.mark.parametrize("core,version", BUILDS)
def test_outputs_equal_library_along_heating_and_cooling(me_runs, core, version):
    p = presets.paper_3x3()
    r = me_runs(core, version)
    assert r["T"].max() > 380.0 and r["T"][-1] < 310.0   # heated, then cooled
    ref = {k: [] for k in OUTPUTS}
    for T, F in zip(r["T"], r["F_load"], strict=True):
        s = coil_equilibrium(p, float(T), float(F))
        for k in OUTPUTS[:-1]:
            ref[k].append(getattr(s, k))
        ref["heat_loss"].append(thermal.heat_loss(p, float(T), p.T_ref))
    worst = 0.0
    for k in OUTPUTS:
        b = np.array(ref[k])
        e = _rel_err(r[k], b, np.abs(b).max())
        worst = max(worst, e.max())
        assert e.max() <= 1e-6, (k, e.max())
    print(f"max relative error vs library: {worst:.2e}")


@pytest.mark.parametrize("core,version", BUILDS)
def test_model_exchange_and_co_simulation_agree(build, me_runs, core, version):
    me = me_runs(core, version)   # rows every 0.25 s: every CS sample time is among them
    cs = simulate_fmu(str(build(core, version)), fmi_type="CoSimulation", stop_time=80.0,
                      output_interval=0.5, input=PROFILE, output=["T", *OUTPUTS])
    assert cs["time"].size == 161
    # ME adds an after-event row at the input jump; CS samples before applying the new input
    idx = [int(np.flatnonzero(np.isclose(me["time"], t))[0]) for t in cs["time"]]
    dT = np.abs(me["T"][idx] - cs["T"])
    assert dT.max() < 1e-4, dT.max()        # rtol 1e-8 * nominal 300 K = 3e-6 K per step
    dL = np.abs(me["length"][idx] - cs["length"])
    assert dL.max() < 1e-7
    print(f"ME vs CS: max |dT| = {dT.max():.2e} K, max |dL| = {dL.max():.2e} m")


def test_isometric_force_equals_coil_isometric(fmus):
    p = presets.paper_3x3(**ISO_PARAMS)
    L0 = coil_equilibrium(p, p.T_ref, 0.981).length
    sig = np.array([(0.0, 1.0), (30.0, 1.0), (30.0, 0.0), (60.0, 0.0)],
                   dtype=[("time", float), ("P_heat", float)])
    r = simulate_fmu(str(fmus["isometric"]), fmi_type="ModelExchange", stop_time=60.0,
                     output_interval=0.5, input=sig, output=["T", "force", "length", "stiffness"])
    assert r["force"][0] == pytest.approx(0.981, rel=1e-9)
    assert r["force"].max() > 1.1      # heating at fixed length raises the force
    for T, F, L, k in zip(r["T"], r["force"], r["length"], r["stiffness"],
                          strict=True):
        s = coil_isometric(p, float(T), L0)
        assert L == L0
        assert F == pytest.approx(s.load, rel=1e-6)
        assert k == pytest.approx(s.stiffness, rel=1e-6)


# ------------------------------------------------------------------------- subprocess harness

PRELUDE = r'''
import json, math, sys
from fmpy import read_model_description, extract
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.fmi1 import FMICallException
LOG = []
def _logger(env, status, category, message):
    LOG.append((int(status), message.decode("utf-8", "replace")))
def open_fmu(path, kind="me", instance="i"):
    md = read_model_description(path)
    d = extract(path)
    cls = FMU3Model if kind == "me" else FMU3Slave
    f = cls(guid=md.guid, unzipDirectory=d, modelIdentifier=md.modelExchange.modelIdentifier,
            instanceName=instance)
    f.instantiate(loggingOn=True, logMessage=_logger)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, f, vr
def status(fn, *args):
    try:
        fn(*args)
        return 0
    except FMICallException as e:
        return e.status
def logged(*words):
    return any(all(w in m for w in words) for _, m in LOG)
def start(f, kind="me"):
    if kind == "me":
        f.enterInitializationMode(); f.exitInitializationMode(); f.enterContinuousTimeMode()
    else:
        f.enterInitializationMode(); f.exitInitializationMode()
def healthy(path, kind="me"):
    """A new instance in the same process works after the failure."""
    md, g, vr = open_fmu(path, kind, "fresh")
    start(g, kind)
    if kind == "me":
        g.setFloat64([vr["P_heat"]], [2.0])
        import ctypes
        dx = (ctypes.c_double * 1)()
        g.getContinuousStateDerivatives(dx, 1)
        assert dx[0] > 0, dx[0]
    else:
        g.setFloat64([vr["P_heat"]], [2.0]); g.doStep(0.0, 1.0)
    L = g.getFloat64([vr["length"]])[0]
    assert math.isfinite(L) and L > 0
    g.terminate(); g.freeInstance()
    print("HEALTHY")
    if not CLEAN_EXIT:
        # skip the binary's exit-time destructors (see test_clean_process_exit_after_fmu_use)
        sys.stdout.flush(); sys.stderr.flush()
        import os
        os._exit(0)
def pytest_approx(x, rel=1e-9):
    class _A:
        def __eq__(self, y):
            return abs(y - x) <= rel * abs(x)
        def __repr__(self):
            return f"{x!r} +- {rel:g}"
    return _A()
FMU = sys.argv[1]
CLEAN_EXIT = len(sys.argv) > 2 and sys.argv[2] == "clean-exit"
'''


def _run(fmu: Path, body: str, clean_exit: bool = False):
    """``body`` after :data:`PRELUDE` in a process of its own: a child of the warm parent
    (tests/fixtures/fork_server.py: fmpy, numpy, scipy imported, no FMU loaded), or with
    ``clean_exit`` a fresh interpreter, since that test is about the interpreter's own exit
    (a forked child leaves through ``os._exit``)."""
    code = PRELUDE + textwrap.dedent(body)
    if clean_exit:
        r = subprocess.run([sys.executable, "-c", code, str(fmu), "clean-exit"],
                           capture_output=True, text=True)
    else:
        r = run_code(code, str(fmu))
    assert r.returncode == 0, f"subprocess failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    assert "HEALTHY" in r.stdout, r.stdout
    return r


@pytest.mark.parametrize("name,value,words", [
    ("P_heat", -1.0, ["P_heat", "-1.0", "out of range"]),
    ("F_load", -0.5, ["F_load", "-0.5", "out of range"]),
    ("P_heat", float("nan"), ["P_heat", "nan", "not finite"]),
    ("F_load", float("inf"), ["F_load", "inf", "not finite"]),
    ("T_amb", float("nan"), ["T_amb", "nan", "not finite"]),
    ("T_amb", -5.0, ["T_amb", "-5.0", "out of range"]),
])
def test_invalid_input_is_error_from_setter(fmus, name, value, words):
    _run(fmus["isotonic"], f"""
        md, f, vr = open_fmu(FMU)
        start(f)
        st = status(f.setFloat64, [vr[{name!r}]], [float({str(value)!r})])
        assert st == 3, st
        assert logged(*{words!r}), LOG
        # the rejected value was not applied
        assert f.getFloat64([vr[{name!r}]])[0] == float(md.modelVariables[vr[{name!r}]].start)
        f.freeInstance()
        healthy(FMU)
    """)


def test_nan_state_is_error(fmus):
    _run(fmus["isotonic"], """
        import ctypes
        md, f, vr = open_fmu(FMU)
        start(f)
        x = (ctypes.c_double * 1)(float("nan"))
        assert status(f.setContinuousStates, x, 1) == 3
        assert logged("T", "nan")
        f.freeInstance()
        healthy(FMU)
    """)


def test_overload_is_error_with_message(fmus):
    _run(fmus["isotonic"], """
        md, f, vr = open_fmu(FMU)
        start(f)
        f.setFloat64([vr["F_load"]], [50.0])           # accepted: >= 0
        assert status(f.getFloat64, [vr["length"]]) == 3
        assert logged("cannot carry"), LOG
        f.setFloat64([vr["F_load"]], [0.981])          # the instance recovers
        assert f.getFloat64([vr["length"]])[0] > 0
        f.freeInstance()
        healthy(FMU)
    """)


def test_coil_contact_is_error_with_message(fmus):
    _run(fmus["isotonic"], """
        import ctypes
        md, f, vr = open_fmu(FMU)
        f.setFloat64([vr["coil_angle"]], [math.radians(10.0)])
        start(f)
        f.setContinuousStates((ctypes.c_double * 1)(400.0), 1)
        assert status(f.getFloat64, [vr["length"]]) == 3
        assert logged("adjacent coil turns touch"), LOG
        f.freeInstance()
        healthy(FMU)
    """)


def test_non_convergence_model_exchange_is_error_never_nan(fmus):
    _run(fmus["isotonic"], """
        import ctypes
        md, f, vr = open_fmu(FMU)
        f.setFloat64([vr["coil_angle"]], [math.radians(10.0)])
        start(f)
        f.setContinuousStates((ctypes.c_double * 1)(450.0), 1)
        assert status(f.getFloat64, [vr["contraction"]]) == 3
        assert logged("did not converge"), LOG
        f.freeInstance()
        healthy(FMU)
    """)


def test_non_convergence_co_simulation_is_discard(fmus):
    _run(fmus["isotonic"], """
        from tcp_muscle.model import presets, thermal
        p = presets.paper_3x3(coil_angle=math.radians(10.0))
        md, f, vr = open_fmu(FMU, "cs")
        f.setFloat64([vr["coil_angle"]], [p.coil_angle])
        start(f, "cs")
        L0 = f.getFloat64([vr["length"]])[0]
        f.setFloat64([vr["P_heat"]], [thermal.power_for_temperature(p, 450.0, 298.15)])
        assert status(f.doStep, 0.0, 300.0) == 2            # discard
        assert logged("discarded", "did not converge"), LOG
        assert f.getFloat64([vr["T"]])[0] == 298.15         # rolled back to the step start
        assert f.getFloat64([vr["length"]])[0] == L0        # last valid outputs, not NaN
        assert status(f.doStep, 0.0, 1.0) == 0               # a smaller step succeeds
        f.freeInstance()
        healthy(FMU, "cs")
    """)


def test_step_leaving_temperature_range_is_discard(fmus):
    """A CS step that would take T past the model's range is fmi3Discard (the master may retry
    with a smaller step), the state is unchanged, lastSuccessfulTime is the step start; the
    retried smaller step succeeds."""
    _run(fmus["isotonic"], """
        import ctypes
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64
        from tcp_muscle.model import presets, thermal
        p = presets.paper_3x3()
        md, f, vr = open_fmu(FMU, "cs")
        start(f, "cs")
        f.setFloat64([vr["P_heat"]], [thermal.power_for_temperature(p, 600.0, 298.15)])
        f.doStep(0.0, 1.0)
        before = f.getFloat64([vr["time"], vr["T"], vr["length"]])
        flags = [fmi3Boolean(True) for _ in range(3)]
        last = fmi3Float64(-1.0)
        st = status(f.fmi3DoStep, f.component, 1.0, 100.0, fmi3Boolean(True),
                    *map(ctypes.byref, flags), ctypes.byref(last))
        assert st == 2, st                                   # fmi3Discard
        assert last.value == 1.0 and not any(b.value for b in flags), (last, flags)
        assert logged("discarded", "outside the model's range", "smaller step"), LOG
        assert f.getFloat64([vr["time"], vr["T"], vr["length"]]) == before
        # the retry: a step that the closed form says ends at 420 K succeeds
        T_inf = thermal.steady_temperature(p, f.getFloat64([vr["P_heat"]])[0], 298.15)
        h = thermal.time_constant(p) * math.log((T_inf - before[1]) / (T_inf - 420.0))
        assert status(f.doStep, 1.0, h) == 0
        assert f.getFloat64([vr["T"]])[0] == pytest_approx(420.0)
        assert f.getFloat64([vr["time"]])[0] == 1.0 + h
        assert status(f.doStep, 1.0 + h, 100.0) == 2         # and past T_MAX it is discarded
        assert f.getFloat64([vr["T"]])[0] == pytest_approx(420.0)
        f.freeInstance()
        healthy(FMU, "cs")
    """)


def _doc_block(begin: str, end: str) -> str:
    text = (Path(__file__).resolve().parents[1] / "docs" / "fmu.md").read_text("utf-8")
    block = text.split(begin, 1)[1].split(end, 1)[0]
    return block.split("```python\n", 1)[1].rsplit("```", 1)[0]


@pytest.mark.parametrize("h", [0.01, 0.1])
def test_coupling_example_of_the_docs(fmus, h):
    """The docs' master loop (a mass on the isometric muscle) is stable at 10 and 100 ms steps
    and settles on the isotonic equilibrium at the final temperature; the zero-order-hold
    coupling it warns about diverges at the same step."""
    code = _doc_block("<!-- BEGIN COUPLING EXAMPLE -->", "<!-- END COUPLING EXAMPLE -->")
    r = _run(fmus["isometric"], code + textwrap.dedent(f"""
        from tcp_muscle.model import coil_equilibrium, presets
        p = presets.paper_3x3(**{ISO_PARAMS!r})
        m, g = 0.1, 9.81
        rows = hang_mass(FMU, mass=m, h={h}, t_end=30.0)
        t, L, F, T = rows[-1]
        assert t == 30.0 and T > 300.0, rows[-1]
        assert abs(F - m * g) < 1e-3 * m * g, (F, m * g)   # settled (lags the heating by ~h)
        L_iso = coil_equilibrium(p, T, m * g).length
        assert abs(L - L_iso) < 1e-4 * L_iso, (L, L_iso)
        assert all(abs(r[2] - m * g) < 2 * m * g for r in rows)   # no wild swing on the way
        # zero-order hold: the force error grows until the model refuses the state
        try:
            zoh = hang_mass(FMU, mass=m, h={h}, t_end=30.0, linearised=False)
            err = [abs(r[2] - m * g) for r in zoh]
            assert max(err[-10:]) > 10 * max(err[:10]), (err[:10], err[-10:])
            print("ZOH grew")
        except FMICallException as e:
            assert e.status >= 2, e
            print("ZOH failed", e.status)
        healthy(FMU, "cs")
    """))
    assert "ZOH" in r.stdout, r.stdout


@pytest.mark.parametrize("core,causality", [("python", "isotonic"), ("native", "isotonic"),
                                            ("python", "isometric"), ("native", "isometric")])
def test_directional_and_adjoint_derivatives_match_finite_differences(fmus, build, core,
                                                                      causality):
    """fmi3GetDirectionalDerivative: the Jacobian of every output and der(T) with respect to the
    inputs and T, against central differences of the FMU's own outputs, at several
    temperatures and loads (lengths); zero where the ModelStructure declares no dependency;
    fmi3GetAdjointDerivative is seed^T J."""
    fmu = fmus["isometric"] if (core, causality) == ("python", "isometric") else \
        build(core, 3, causality)
    r = _run(fmu, """
        import ctypes
        import numpy as np
        md, f, vr = open_fmu(FMU)
        f.enterInitializationMode(); f.exitInitializationMode(); f.enterContinuousTimeMode()
        names = {v.valueReference: v.name for v in md.modelVariables}
        unknowns = [v.name for v in md.modelVariables if v.causality == "output"] + ["der(T)"]
        knowns = [v.name for v in md.modelVariables if v.causality == "input"] + ["T"]
        deps = {}
        for u in md.outputs + md.derivatives:
            deps[u.variable.name] = {d.name for d in u.dependencies}
        step = {"T": 1e-2, "P_heat": 1e-3, "T_amb": 1e-2, "F_load": 1e-4, "length_set": 1e-6}
        U = [vr[n] for n in unknowns]
        is_iso = "length_set" in vr
        L_start = f.getFloat64([vr["length_set"]])[0] if is_iso else None
        loads = [0.97 * L_start, L_start, 1.02 * L_start] if is_iso else [0.3, 0.981, 1.5]
        rng = np.random.default_rng(7)
        worst = 0.0
        for T in (270.0, 300.0, 340.0):
            for load in loads:
                point = {"T": T, "P_heat": 0.8, "T_amb": 295.0,
                         ("length_set" if is_iso else "F_load"): load}
                def put(values):
                    f.setFloat64([vr[k] for k in knowns if k != "T"],
                                 [values[k] for k in knowns if k != "T"])
                    f.setContinuousStates((ctypes.c_double * 1)(values["T"]), 1)
                    return np.array(f.getFloat64(U[:-1]) + [derivative()])
                def derivative():
                    dx = (ctypes.c_double * 1)()
                    f.getContinuousStateDerivatives(dx, 1)
                    return dx[0]
                put(point)
                J = np.array([f.getDirectionalDerivative(U, [vr[k]], [1.0]) for k in knowns]).T
                seed = rng.normal(size=len(U))
                adj = f.getAdjointDerivative(U, [vr[k] for k in knowns], list(seed),
                                             nSensitivity=len(knowns))
                assert np.allclose(adj, seed @ J, rtol=1e-12,
                                   atol=1e-14 * np.abs(seed) @ np.abs(J)), (adj, seed @ J)
                FD = np.empty_like(J)
                for j, k in enumerate(knowns):
                    hi = dict(point); hi[k] += step[k]
                    lo = dict(point); lo[k] -= step[k]
                    FD[:, j] = (put(hi) - put(lo)) / (2 * step[k])
                put(point)
                for i, u in enumerate(unknowns):
                    scale = np.max(np.abs(FD[i])) + 1e-300
                    err = np.abs(J[i] - FD[i]) / scale
                    worst = max(worst, float(err.max()))
                    assert err.max() < 1e-4, (u, T, load, J[i], FD[i])
                    for j, k in enumerate(knowns):
                        if k not in deps[u]:
                            assert J[i, j] == 0.0, (u, k, J[i, j])
        print("WORST", worst)
        f.freeInstance()
        healthy(FMU)
    """)
    assert "WORST" in r.stdout, r.stdout
    print(causality, [ln for ln in r.stdout.splitlines() if ln.startswith("WORST")])


def test_overload_co_simulation_is_error(fmus):
    _run(fmus["isotonic"], """
        md, f, vr = open_fmu(FMU, "cs")
        start(f, "cs")
        f.setFloat64([vr["F_load"]], [50.0])
        assert status(f.doStep, 0.0, 0.1) == 3
        assert logged("cannot carry"), LOG
        f.freeInstance()
        healthy(FMU, "cs")
    """)


def test_clean_process_exit_after_fmu_use(fmus):
    """The host process exits normally (exit handlers run) after using the FMU: the Python core
    leaves nothing for the interpreter's shutdown to release twice."""
    for _ in range(3):
        _run(fmus["isotonic"], """
            md, f, vr = open_fmu(FMU, "cs")
            start(f, "cs")
            f.setFloat64([vr["F_load"]], [50.0])
            assert status(f.doStep, 0.0, 0.1) == 3
            f.freeInstance()
            healthy(FMU, "cs")
        """, clean_exit=True)


def test_invalid_parameter_is_error_at_initialisation(fmus):
    """A value the parameter cannot take is refused when it is set; a combination of valid
    values that is not a muscle when initialization ends."""
    _run(fmus["isotonic"], """
        md, f, vr = open_fmu(FMU)
        assert status(f.setFloat64, [vr["strain_limit"]], [2.0]) == 3
        assert logged("strain_limit", "2.0", "allowed", "(0, 1)"), LOG
        assert f.getFloat64([vr["strain_limit"]])[0] == 0.1   # not applied
        # a valid value that makes the set invalid: a monofilament of 3 x 3 filaments
        f.setString([vr["structure"]], ["monofilament"])
        f.enterInitializationMode()
        st = status(f.exitInitializationMode)
        assert st in (3, 4), st
        assert logged("fmi3ExitInitializationMode", "n_bundles", "allowed"), LOG
        f.freeInstance()
        healthy(FMU)
    """)


def test_parameter_changes_after_initialisation(fmus):
    _run(fmus["isotonic"], """
        import ctypes
        md, f, vr = open_fmu(FMU)
        start(f)
        # FMI 3.0: tunable parameters are set in Event Mode, not in Continuous-Time Mode
        assert status(f.setFloat64, [vr["specific_heat"]], [3400.0]) == 3
        assert logged("specific_heat", "cannot be set in this state"), LOG
        f.enterEventMode()
        assert status(f.setFloat64, [vr["nu12"]], [0.9]) == 3     # tunable, out of range
        assert logged("nu12", "0.9", "allowed"), LOG
        assert status(f.setFloat64, [vr["coil_length"]], [0.2]) == 3   # fixed
        assert logged("coil_length", "fixed"), LOG
        assert status(f.setInt32, [vr["n_bundles"]], [4]) == 3
        # a valid tunable change takes effect
        dx = (ctypes.c_double * 1)()
        f.setFloat64([vr["P_heat"]], [1.0]); f.getContinuousStateDerivatives(dx, 1)
        d1 = dx[0]
        f.setFloat64([vr["specific_heat"]], [3400.0]); f.getContinuousStateDerivatives(dx, 1)
        assert abs(dx[0] - d1 / 2) < 1e-12 * abs(d1), (d1, dx[0])
        f.enterContinuousTimeMode(); f.getContinuousStateDerivatives(dx, 1)
        assert abs(dx[0] - d1 / 2) < 1e-12 * abs(d1), (d1, dx[0])
        f.freeInstance()
        healthy(FMU)
    """)


def test_python_exception_in_derivative_is_error_not_crash(fmus):
    _run(fmus["isotonic"], """
        import ctypes
        md, f, vr = open_fmu(FMU)
        start(f)
        pkg = [m for m in sys.modules if m.startswith("tcp_muscle_") and m.endswith(".thermal")]
        thermal = sys.modules[pkg[0]]
        orig = thermal.thermal_rhs
        def boom(*a):
            raise RuntimeError("injected failure in thermal_rhs")
        thermal.thermal_rhs = boom
        dx = (ctypes.c_double * 1)()
        st = status(f.getContinuousStateDerivatives, dx, 1)
        assert st in (3, 4), st
        assert logged("injected failure"), LOG
        thermal.thermal_rhs = orig
        f.freeInstance()
        healthy(FMU)
    """)


def test_missing_dependency_is_readable_failure_at_instantiation(fmus):
    _run(fmus["isotonic"], """
        md = read_model_description(FMU)
        d = extract(FMU)
        f = FMU3Model(guid=md.guid, unzipDirectory=d, modelIdentifier="TCPMuscle",
                      instanceName="nonumpy")
        saved = sys.modules["numpy"]
        sys.modules["numpy"] = None          # the host environment lacks numpy
        try:
            f.instantiate(loggingOn=True, logMessage=_logger)
        except Exception as e:
            assert "Failed to instantiate" in str(e), e
        else:
            raise AssertionError("instantiation should fail")
        assert logged("numpy"), LOG
        assert any(s == 4 for s, m in LOG if "numpy" in m), LOG
        sys.modules["numpy"] = saved         # the dependency appears: a new instance works
        healthy(FMU)
    """)


def test_bundled_copy_is_what_the_python_core_imports(fmus):
    _run(fmus["isotonic"], """
        import os
        md, f, vr = open_fmu(FMU)
        start(f)
        f.getFloat64([vr["length"]])
        assert "tcp_muscle.model" not in sys.modules, "the host's tcp_muscle must not be used"
        mods = [m for m in sys.modules if m.startswith("tcp_muscle_") and m.endswith(".model")]
        assert len(mods) == 1, mods
        res = os.path.realpath(f.unzipDirectory)
        assert os.path.realpath(sys.modules[mods[0]].__file__).startswith(res), mods
        f.freeInstance()
        healthy(FMU)
    """)


# ------------------------------------------------------------------------- state, instances


@pytest.mark.parametrize("core", ["python", "native"])
def test_fmu_state_round_trip_and_serialization(build, core):
    _run(build(core, 3), """
        import ctypes
        md, f, vr = open_fmu(FMU)
        start(f)
        outs = [vr[n] for n in ("length", "contraction", "stiffness", "end_torque",
                                "heat_loss", "T")]
        x = (ctypes.c_double * 1)(); dx = (ctypes.c_double * 1)()
        def run(n, t0, P):
            rows = []
            f.setFloat64([vr["P_heat"]], [P])
            t = t0
            for _ in range(n):
                f.getContinuousStates(x, 1); f.getContinuousStateDerivatives(dx, 1)
                t += 0.05
                f.setTime(t)
                f.setContinuousStates((ctypes.c_double * 1)(x[0] + 0.05 * dx[0]), 1)
                rows.append(f.getFloat64(outs))
            return rows
        run(200, 0.0, 3.0)
        s = f.getFMUState()
        a = run(200, 10.0, 1.5)
        f.setFMUState(s)
        b = run(200, 10.0, 1.5)
        assert a == b                                 # bitwise identical rerun
        blob = f.serializeFMUState(s)
        f.setFMUState(s)
        c = run(100, 10.0, 0.0)                       # branch 1
        s2 = f.deserializeFMUState(blob)
        f.setFMUState(s2)
        d = run(200, 10.0, 1.5)
        assert d == a                                 # serialized state gives the same run
        assert c[-1] != a[99]
        f.freeFMUState(s); f.freeFMUState(s2)
        # a serialized state restores into a different instance too
        md2, g, _ = open_fmu(FMU, instance="other")
        start(g)
        s3 = g.deserializeFMUState(blob)
        g.setFMUState(s3)
        f = g
        assert run(200, 10.0, 1.5) == a
        g.freeFMUState(s3); g.freeInstance()
        healthy(FMU)
    """)


def test_two_instances_with_different_parameters(fmus):
    r = _run(fmus["isotonic"], """
        import ctypes
        from tcp_muscle.model import presets, coil_equilibrium, thermal
        _, a, vr = open_fmu(FMU, instance="a")
        _, b, _ = open_fmu(FMU, instance="b")
        b.setFloat64([vr["coil_length"], vr["h_conv"]], [0.2, 50.0])
        b.setString([vr["end_condition"]], ["torque_free"])
        start(a); start(b)
        pa = presets.paper_3x3()
        pb = presets.paper_3x3(coil_length=0.2, h_conv=50.0, end_condition="torque_free")
        names = ("length", "end_torque", "heat_loss")
        for T in (310.0, 350.0, 390.0):
            for f in (a, b):
                f.setContinuousStates((ctypes.c_double * 1)(T), 1)
                f.setFloat64([vr["P_heat"]], [1.0])
            for f, p in ((a, pa), (b, pb)):
                got = f.getFloat64([vr[n] for n in names])
                s = coil_equilibrium(p, T, 0.981)
                want = [s.length, s.end_torque, thermal.heat_loss(p, T, 298.15)]
                for g, w in zip(got, want):
                    assert abs(g - w) <= 1e-9 * max(abs(w), 1e-12), (got, want)
                dx = (ctypes.c_double * 1)()
                f.getContinuousStateDerivatives(dx, 1)
                assert abs(dx[0] - thermal.thermal_rhs(p, T, 1.0, 298.15)) < 1e-12
        assert b.getFloat64([vr["end_torque"]])[0] == 0.0 != a.getFloat64([vr["end_torque"]])[0]
        a.freeInstance(); b.freeInstance()
        healthy(FMU)
    """)
    assert r.returncode == 0


def test_isotonic_and_isometric_fmus_in_one_process(fmus):
    _run(fmus["isotonic"], f"""
        import ctypes
        _, a, vra = open_fmu(FMU, instance="a")
        _, b, vrb = open_fmu({str(fmus["isometric"])!r}, instance="b")
        start(a); start(b)
        La = a.getFloat64([vra["length"]])[0]
        Fb = b.getFloat64([vrb["force"]])[0]
        assert abs(Fb - 0.981) < 1e-9 and abs(La - 0.10976470679390453) < 1e-12, (La, Fb)
        a.freeInstance(); b.freeInstance()
        healthy(FMU)
    """)
