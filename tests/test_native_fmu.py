"""The native FMU backend (FMI 3.0): against the Python-backed FMU and the library, its errors,
derivatives, FMU state, dependencies and a run in a C host with an empty environment.

FMU calls run in subprocesses (tests/fixtures/native_compare.py), so a crash is a failed
assertion, not a dead test session. The FMUs are built once per module.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from tcp_muscle.cli.main import main
from tcp_muscle.fmu_build.core_build import fmi_headers
from tcp_muscle.fmu_build.variables import EVENT_INDICATORS
from tcp_muscle.model import (
    OverloadError,
    coil_equilibrium,
    coil_sensitivity,
    presets,
    thermal,
)
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_path

HERE = Path(__file__).parent
COMPARE = HERE / "fixtures" / "native_compare.py"
OUTPUTS = ["T", "length", "contraction", "actuation_strain", "stiffness", "recovery_torque",
           "bending_moment", "end_torque", "heat_loss", "der(T)"]
STEEP = dict(coil_angle=math.radians(10.0))   # a muscle with contact and non-convergence


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("native")
    # the Python core behind the same FMI layer (the same event indicators)
    py = built("python")
    nat = built("native", "TCPMuscleNative3.fmu")
    steep = built("native", "TCPMuscleNative3.fmu", presets.paper_3x3(**STEEP))
    return dict(native=nat, steep=steep, python=py, dir=d)


def run(mode: str, fmu: Path, args: dict | None = None):
    # its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_path(COMPARE, mode, str(fmu), json.dumps(args or {}), timeout=900)
    assert r.returncode == 0, f"{mode} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[7:])


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


# ----------------------------------------------------------------------- build, binary


def test_validate_clean_and_declarations(fmus):
    assert validate_fmu(str(fmus["native"])) == []
    md = read_model_description(str(fmus["native"]))
    v = {x.name: x for x in md.modelVariables}
    assert md.fmiVersion == "3.0" and md.modelExchange and md.coSimulation
    with zipfile.ZipFile(fmus["native"]) as z:
        xml = z.read("modelDescription.xml").decode()
    assert xml.count('providesDirectionalDerivatives="true"') == 2
    assert xml.count('providesAdjointDerivatives="true"') == 2
    assert v["T"].causality == "output"
    # compiled-in mechanical parameters are constants; the thermal ones stay tunable
    assert (v["E1"].causality, v["E1"].variability) == ("local", "constant")
    assert (v["coil_angle"].causality, v["coil_angle"].variability) == ("local", "constant")
    for name in ("density", "specific_heat", "h_conv", "surface_factor", "strain_limit"):
        assert (v[name].causality, v[name].variability) == ("parameter", "tunable"), name
    # same names, order and units as the Python-backed FMU (the same FMI layer), the event
    # indicators last
    mp = read_model_description(str(fmus["python"]))
    assert [x.name for x in md.modelVariables] == [x.name for x in mp.modelVariables]
    assert [x.unit for x in md.modelVariables] == [x.unit for x in mp.modelVariables]
    k = len(EVENT_INDICATORS)
    assert [x.name for x in md.modelVariables[-k:]] == [e[0] for e in EVENT_INDICATORS]
    assert md.numberOfEventIndicators == mp.numberOfEventIndicators == 3


def test_binary_needs_libc_and_libm_only(fmus):
    readelf = shutil.which("readelf")
    assert readelf, "readelf (binutils) is needed for this test"
    with zipfile.ZipFile(fmus["native"]) as z:
        so = fmus["dir"] / "TCPMuscle.so"
        so.write_bytes(z.read("binaries/x86_64-linux/TCPMuscle.so"))
    out = subprocess.run([readelf, "-d", str(so)], capture_output=True, text=True,
                         check=True).stdout
    needed = sorted(line.split("[")[1].rstrip("]") for line in out.splitlines()
                    if "(NEEDED)" in line)
    assert needed == ["libc.so.6", "libm.so.6"], needed
    syms = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                          text=True, check=True).stdout.split()
    assert all(s.startswith("fmi3") for s in syms if s.isidentifier() and len(s) > 1
               and not s.isupper()), "only fmi3* symbols are exported"


def test_cli_builds_native_and_rejects_bad_combinations(tmp_path, capsys):
    # the command line's entry point in this process (``python -m tcp_muscle.cli`` is
    # ``sys.exit(main())``): an uncaught exception would fail the test as a traceback would
    assert main(["build-fmu", "--platforms", "all", "--out", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert "needs --backend native" in err
    assert len(err.strip().splitlines()) == 1
    # the Python-backed FMU comes in FMI 2.0 too (the FMI layer over the Python core)
    rc = main(["build-fmu", "--fmi-version", "2", "--out", str(tmp_path / "y.fmu")])
    said = capsys.readouterr()
    assert rc == 0 and "FMI 2.0" in said.out, said.err
    with zipfile.ZipFile(tmp_path / "y.fmu") as z:
        assert 'fmiVersion="2.0"' in z.read("modelDescription.xml").decode()


# ----------------------------------------------------------------------- against Python


def _overload(p, T):
    """Smallest load [N] on a 0.05 N grid that the library refuses at T (the overload)."""
    for F in np.arange(0.0, 40.0, 0.05):
        try:
            coil_equilibrium(p, T, float(F))
        except OverloadError:
            return float(F)
    raise AssertionError("no overload below 40 N")


def test_native_equals_python_backed_on_a_grid(fmus):
    p = presets.paper_3x3()
    F_max = _overload(p, 298.15)
    args = dict(temperatures=[240.0, 298.15, 350.0, 400.0, 450.0, 460.0],
                loads=list(np.linspace(0.0, 1.1 * F_max, 12)), ambients=[240.0, 298.15, 420.0])
    a, b = run("grid", fmus["native"], args), run("grid", fmus["python"], args)
    assert len(a) == len(b) == 6 * 12 * 3
    n_ok = n_err = 0
    # the scale of each output over the grid: an output that crosses zero (contraction at T_ref
    # and no load) is compared to 1e-9 of its scale, not of its round-off
    scale = {n: max(abs(r["out"][n][1]) for r in b if r["out"][n][0] == 0) for n in OUTPUTS}
    for ra, rb in zip(a, b, strict=True):
        for name in OUTPUTS:
            (sa, va), (sb, vb) = ra["out"][name], rb["out"][name]
            assert sa == sb, (name, ra["T"], ra["F"], sa, sb)   # the same errors
            if sa == 0:
                n_ok += 1
                assert va is not None and math.isfinite(va)
                assert abs(va - vb) <= 1e-9 * max(abs(vb), 1e-4 * scale[name]), (name, ra, vb)
            else:
                n_err += 1
    assert n_ok > 1000 and n_err > 50   # both regimes (overload, T out of range) are covered


def test_native_equals_python_backed_over_heating_and_cooling(fmus):
    args = dict(load=0.981, power=3.0, t_off=60.0, h=0.5, steps=240)
    a, b = run("profile", fmus["native"], args), run("profile", fmus["python"], args)
    T = [r["out"]["T"] for r in a]
    assert max(T) > 380.0 and T[-1] < 320.0   # heated and cooled again
    for ra, rb in zip(a, b, strict=True):
        assert ra["status"] == rb["status"] == 0
        for name, va in ra["out"].items():
            assert rel(va, rb["out"][name]) <= 1e-9 or va == rb["out"][name], (name, ra["t"])


def test_outputs_do_not_depend_on_the_warm_start_path(fmus):
    # a heating ramp in 0.5 K steps, a jump back, load steps and a point beyond the overload:
    # along the path each solve starts from a prediction of the last solutions; from the state
    # after initialisation each starts elsewhere. The same equilibrium to the Newton stop (scaled
    # residual 1e-13: about 2e-12 of its scale in the actuation strain, a difference of two
    # lengths); an early stop (accepted at 1e-10) or another root would be 1e-9 or more.
    p = presets.paper_3x3()
    F_max = _overload(p, 298.15)
    ramp = [(300.0 + 0.5 * k, 0.981) for k in range(120)]
    loads = [(340.0 - 0.25 * k, 0.981 + 0.05 * F_max * (k // 10)) for k in range(100)]
    points = ramp + [(305.0, 0.981), (305.5, 0.981)] + loads + [(320.0, 1.2 * F_max),
                                                                 (320.5, 2.0)]
    rows = run("sweep", fmus["native"], dict(points=[list(x) for x in points]))
    names = [n for n in OUTPUTS if n not in ("T", "der(T)", "heat_loss")]
    scale = {n: max(abs(r["fresh"][n][1]) for r in rows if r["fresh"][n][0] == 0) for n in names}
    n_err = 0
    for r in rows:
        for n in names:
            (sa, va), (sb, vb) = r["path"][n], r["fresh"][n]
            assert sa == sb, (n, r["T"], r["F"], sa, sb)
            if sa:
                n_err += 1
            else:
                assert abs(va - vb) <= 1e-11 * max(abs(vb), scale[n]), (n, r["T"], r["F"], va, vb)
    assert n_err > 0   # the overload point is an error on both paths


ERROR_CASES = [
    dict(name="overload", set={"F_load": 50.0}),
    dict(name="P<0", set={"P_heat": -1.0}),
    dict(name="F<0", set={"F_load": -0.5}),
    dict(name="F=nan", set={"F_load": float("nan")}),
    dict(name="T_amb out", set={"T_amb": -5.0}),
    dict(name="T out", T=460.0),
    dict(name="overload cs", kind="cs", set={"F_load": 50.0}, h=0.1),
]


def test_same_errors_as_python_backed(fmus):
    a = run("errors", fmus["native"], dict(cases=ERROR_CASES))
    b = run("errors", fmus["python"], dict(cases=ERROR_CASES))
    for case in ERROR_CASES:
        n = case["name"]
        assert a[n][0] == b[n][0] == 3, (n, a[n], b[n])
        assert a[n][1], f"{n}: no log message"
    assert "cannot carry" in a["overload"][1] and "cannot carry" in b["overload"][1]
    assert "P_heat" in a["P<0"][1] and "-1" in a["P<0"][1]
    assert "temperature" in a["T out"][1] and "460" in a["T out"][1]


def test_contact_and_non_convergence_as_python_backed(fmus):
    p = presets.paper_3x3(**STEEP)
    P450 = thermal.power_for_temperature(p, 450.0, 298.15)
    cases = [dict(name="contact", T=400.0), dict(name="no convergence", T=450.0),
             dict(name="cs no convergence", kind="cs", set={"P_heat": P450}, h=300.0,
                  retry=1.0)]
    a = run("errors", fmus["steep"], dict(cases=cases))
    b = run("errors", fmus["python"], dict(cases=[dict(c, params=STEEP) for c in cases]))
    assert a["contact"][0] == b["contact"][0] == 3
    assert "adjacent coil turns touch" in a["contact"][1]
    assert a["no convergence"][0] == b["no convergence"][0] == 3
    assert "did not converge" in a["no convergence"][1]
    assert a["cs no convergence"][0] == b["cs no convergence"][0] == 2   # discard
    assert "discarded" in a["cs no convergence"][1]
    # rolled back (T and time at the step start), and a smaller step succeeds
    assert a["cs no convergence:rollback"] == b["cs no convergence:rollback"] == [True, True, 0]


def test_cs_step_leaving_the_temperature_range_is_discarded_as_python_backed(fmus):
    """A step whose end temperature is above 453.15 K: fmi3Discard in both backends, rolled back,
    and a smaller step then succeeds."""
    p = presets.paper_3x3()
    P470 = thermal.power_for_temperature(p, 470.0, 298.15)
    cases = [dict(name="cs T out", kind="cs", set={"P_heat": P470}, h=600.0, retry=1.0)]
    a = run("errors", fmus["native"], dict(cases=cases))
    b = run("errors", fmus["python"], dict(cases=cases))
    assert a["cs T out"][0] == b["cs T out"][0] == 2, (a, b)          # fmi3Discard
    for msg in (a["cs T out"][1], b["cs T out"][1]):
        assert "discarded" in msg and "470 K" in msg and "453.15" in msg, msg
    for r in (a, b):
        assert r["cs T out:rollback"] == [True, True, 0], r            # T, time kept; retry OK


# ----------------------------------------------------------------------- fmpy runs


@pytest.mark.parametrize("core", ["native", "python"])
def test_fmpy_model_exchange_and_co_simulation(fmus, core):
    sig = np.array([(0.0, 3.0), (40.0, 3.0), (40.0, 0.0), (80.0, 0.0)],
                   dtype=[("time", float), ("P_heat", float)])
    kw = dict(stop_time=80.0, output_interval=0.5, input=sig, output=OUTPUTS[:-1])
    me = simulate_fmu(str(fmus[core]), fmi_type="ModelExchange", **kw)
    cs = simulate_fmu(str(fmus[core]), fmi_type="CoSimulation", **kw)
    p = presets.paper_3x3()
    # the thermal ODE in closed form: T(40 s) of a 3 W step from ambient
    tau, G = thermal.time_constant(p), thermal.conductance(p)
    T40 = 298.15 + 3.0 / G * (1.0 - math.exp(-40.0 / tau))
    i40 = int(np.argmin(abs(cs["time"] - 40.0)))
    assert abs(cs["T"][i40] - T40) < 1e-9 * T40
    assert abs(me["T"][i40] - T40) < 1e-4 * T40
    for r in (me, cs):
        for row in r[::16]:
            s = coil_equilibrium(p, float(row["T"]), 0.981)
            assert rel(row["length"], s.length) < 1e-9
            assert rel(row["stiffness"], s.stiffness) < 1e-9


def test_python_backed_matches_in_fmpy_model_exchange(fmus):
    sig = np.array([(0.0, 2.0), (30.0, 2.0), (30.0, 0.0), (60.0, 0.0)],
                   dtype=[("time", float), ("P_heat", float)])
    kw = dict(fmi_type="ModelExchange", stop_time=60.0, output_interval=0.5, input=sig,
              output=OUTPUTS[:-1])
    a = simulate_fmu(str(fmus["native"]), **kw)
    b = simulate_fmu(str(fmus["python"]), **kw)
    for name in OUTPUTS[:-1]:
        err = np.max(np.abs(a[name] - b[name]) / np.maximum(np.abs(b[name]), 1e-30))
        assert err < 1e-9, (name, err)   # the same ODE, the same CVode steps


# ----------------------------------------------------------------------- derivatives, state


@pytest.mark.parametrize("core", ["native", "python"])
def test_directional_and_adjoint_derivatives_against_finite_differences(fmus, core):
    p = presets.paper_3x3()
    for T, F in ((300.0, 0.5), (350.0, 0.981), (420.0, 1.0)):
        d = run("derivatives", fmus[core], dict(
            T=T, F=F, P=1.0, T_amb=300.0,
            h=dict(T=1e-3, F_load=1e-4, P_heat=1e-3, T_amb=1e-3)))
        for k in d["knowns"]:
            for i, u in enumerate(d["unknowns"]):
                fd, dd = d["fd"][k][i], d["dd"][k][i]
                ad = d["ad"][u][d["knowns"].index(k)]
                assert abs(dd - fd) <= 1e-5 * max(abs(fd), 1e-12) + 1e-9, (T, F, u, k, dd, fd)
                assert dd == pytest.approx(ad, rel=1e-14, abs=1e-300)
        # and against the library's implicit sensitivity
        s = coil_equilibrium(p, T, F)
        dLdT, dLdF = coil_sensitivity(p, s)
        assert rel(d["dd"]["T"][0], dLdT) < 1e-9 and rel(d["dd"]["F_load"][0], dLdF) < 1e-9


@pytest.mark.parametrize("core", ["native", "python"])
def test_fmu_state_round_trip_serialization_and_foreign_buffer(fmus, core):
    r = run("states", fmus[core])
    assert r["first"] == r["again"] == r["other"]   # bitwise
    assert r["foreign"] == [3, True]


# ----------------------------------------------------------------------- C host, env -i


@pytest.fixture(scope="module")
def host3(fmus):
    exe = fmus["dir"] / "native_host3"
    subprocess.run(["cc", "-Wall", "-Werror", "-O1", f"-I{fmi_headers()}",
                    str(HERE / "c_host" / "native_host3.c"), "-o", str(exe), "-ldl", "-lm"],
                   check=True)
    return exe


@pytest.mark.parametrize("kind", ["me", "cs"])
def test_c_host_with_empty_environment(fmus, host3, kind):
    d = fmus["dir"] / "x3"
    if not d.exists():
        with zipfile.ZipFile(fmus["native"]) as z:
            z.extractall(d)
    md = read_model_description(str(fmus["native"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    P, F, t_end, dt = 2.0, 0.981, 20.0, 0.01
    cmd = ["env", "-i", str(host3), str(d), "TCPMuscle", md.guid, kind, str(t_end), str(dt),
           str(vr["P_heat"]), str(P), str(vr["F_load"]), str(F), str(vr["T"]),
           str(vr["length"])]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0 and "DONE ok" in r.stdout, r.stdout + r.stderr
    assert "instantiationToken" in r.stdout   # the wrong token was refused with a message
    res = dict(x.split("=") for x in r.stdout.split("RESULT ")[1].splitlines()[0].split())
    T = float(res[f"vr{vr['T']}"])
    p = presets.paper_3x3()
    tau, G = thermal.time_constant(p), thermal.conductance(p)
    T_exact = 298.15 + P / G * (1 - math.exp(-t_end / tau))
    # CS steps exactly; ME with explicit Euler is first order in dt
    assert abs(T - T_exact) < (1e-9 if kind == "cs" else 0.05), (T, T_exact)
    assert rel(float(res[f"vr{vr['length']}"]), coil_equilibrium(p, T, F).length) < 1e-9


@pytest.mark.parametrize("core", ["native", "python"])
def test_misuse_is_an_error_with_a_message_and_no_change(fmus, core):
    """Arguments and calls the FMI 3.0 state machine forbids: an error with a message, nothing
    changed. (E1 is a constant compiled into the native core; on the Python core it is a
    tunable parameter, which may be set in Step Mode.)"""
    r = run("misuse", fmus[core])
    for name in ("step 0", "step < 0", "step inf", "step that does not advance time",
                 "point nan", "point elsewhere", "step beyond stop time", "set time",
                 "set T after init", "set h_conv < 0", "ME call on CS", "ME state into CS"):
        assert r[name] == [3, True, True], (name, r[name])
    assert r["set constant"] == ([3, True, True] if core == "native" else [0, False, True])
    for name in ("init start nan", "init stop < start", "init tolerance nan", "setTime nan",
                 "CS call on ME"):
        assert r[name] == [3, True], (name, r[name])
    # a huge finite step is a step: time reads it, T its steady state (no inf, no NaN)
    assert r["step 1e300"][0] == 0 and r["time after 1e300"] == 1e300
    assert r["overwrite in place"] == [True] and r["free sets NULL"] == [True]
