"""The native isometric FMU (length_set in, force and stiffness out), FMI 3.0 and 2.0: against
the Python-backed isometric FMU on a grid of lengths and temperatures (Model Exchange and
Co-Simulation), the same errors at the same bad inputs, its directional derivatives against
finite differences and against the library, and the aarch64-linux binary under qemu.

FMU calls run in subprocesses (tests/fixtures/native_isometric.py), so a crash is a failed
assertion, not a dead test session. The FMUs are built once per module.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from tcp_muscle.fmu_build.core_build import build_native_fmu, fmi_headers
from tcp_muscle.fmu_build.platforms import PLATFORMS, zig_cc
from tcp_muscle.fmu_build.variables import length_set_range
from tcp_muscle.model import coil_equilibrium, coil_isometric, coil_sensitivity, presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_code, run_path

pytestmark = pytest.mark.slow
HERE = Path(__file__).parent
DRIVER = HERE / "fixtures" / "native_isometric.py"
HOST_C = HERE / "c_host" / "portable_host.c"
#: the grid: temperatures [K] (460 K is beyond the model's range) and lengths [m] (from coil
#: contact below the fabricated length 0.1 m, through the strain limit above it, to the
#: straight rope at 0.2924 m and beyond)
TEMPERATURES = [240.0, 298.15, 350.0, 400.0, 450.0]
LENGTHS = [*np.linspace(0.03, 0.12, 19), 0.2924, 0.3]
MECHANICS = ["length", "contraction", "actuation_strain", "stiffness", "recovery_torque",
             "bending_moment", "end_torque", "force"]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("isometric")
    out = {(core, v): built(core, "I.fmu", causality="isometric", fmi_version=v)
           for core in ("python", "native") for v in (3, 2)}
    out["dir"] = d
    return out


def run(mode: str, fmu: Path, args: dict):
    # its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_path(DRIVER, mode, str(fmu), json.dumps(args), timeout=900)
    assert r.returncode == 0, f"{mode} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return json.loads(next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))[7:])


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


@pytest.mark.parametrize("v", [3, 2])
def test_declarations_are_those_of_the_python_backed_isometric_fmu(fmus, v):
    nat, py = fmus[("native", v)], fmus[("python", v)]
    assert validate_fmu(str(nat)) == []
    mn, mp = read_model_description(str(nat)), read_model_description(str(py))
    assert mn.fmiVersion == f"{v}.0" and mn.modelExchange and mn.coSimulation
    assert mn.modelExchange.modelIdentifier == mn.coSimulation.modelIdentifier \
        == "TCPMuscleIsometric"
    assert "isometric" in mn.description
    vn = {x.name: x for x in mn.modelVariables}
    # the Python-backed table: names, order, units; its parameters compiled in except the
    # run-time ones
    assert [x.name for x in mn.modelVariables] == [x.name for x in mp.modelVariables]
    assert [x.unit for x in mn.modelVariables] == [x.unit for x in mp.modelVariables]
    assert "F_load" not in vn
    lo, hi = length_set_range(presets.paper_3x3())
    L = vn["length_set"]
    assert L.causality == "input" and L.unit == "m"
    assert (float(L.min), float(L.max)) == (lo, hi)
    for name in ("force", "stiffness", *MECHANICS):
        assert vn[name].causality == "output", name
    with zipfile.ZipFile(nat) as z:
        names = z.namelist()
    folder = "x86_64-linux" if v == 3 else "linux64"
    assert f"binaries/{folder}/TCPMuscleIsometric.so" in names
    assert "sources/tcpm_gen.c" in names


def _compare(a: list, b: list) -> tuple[int, int, float]:
    """Assert equal statuses and messages, values to 1e-9; (values, errors, worst relative
    difference)."""
    assert len(a) == len(b) > 0
    scale = {n: max(abs(r["out"][n][1]) for r in b if r["out"][n][0] == 0) for n in MECHANICS}
    n_ok = n_err = 0
    worst = 0.0
    for ra, rb in zip(a, b, strict=True):
        assert ra["set"] == rb["set"] == 0
        for name, (sa, va, ma) in ra["out"].items():
            sb, vb, mb = rb["out"][name]
            assert sa == sb, (name, ra["T"], ra["L"], sa, sb, ma, mb)
            if sa == 0:
                n_ok += 1
                assert va is not None and math.isfinite(va)
                # a value that crosses zero (the force at the free length) to 1e-9 of its scale
                floor = 1e-4 * scale.get(name, 0.0)
                assert abs(va - vb) <= 1e-9 * max(abs(vb), floor), (name, ra["T"], ra["L"], va,
                                                                    vb)
                if abs(vb) > floor:
                    worst = max(worst, rel(va, vb))
            else:
                n_err += 1
                assert ma and mb, (name, ra["T"], ra["L"], "no log message")
                if ra["T"] <= 453.15:   # the temperature check is worded by each core
                    assert ma[-1].split(": ", 1)[-1] == mb[-1].split(": ", 1)[-1], (ma, mb)
    return n_ok, n_err, worst


@pytest.mark.parametrize("v", [3, 2])
@pytest.mark.parametrize("kind", ["me", "cs"])
def test_native_equals_python_backed_over_lengths_and_temperatures(fmus, v, kind):
    temps = TEMPERATURES + ([460.0] if kind == "me" else [])   # CS: T is a start value
    args = dict(kind=kind, temperatures=temps, lengths=list(LENGTHS))
    a = run("grid", fmus[("native", v)], args)
    b = run("grid", fmus[("python", v)], args)
    n_ok, n_err, worst = _compare(a, b)
    assert n_ok > 500 and n_err > 300, (n_ok, n_err)
    # every failure of the isometric solve is on the grid, the same in both
    msgs = " ".join(r["out"]["force"][2][-1] for r in a if r["out"]["force"][0])
    for what in ("adjacent coil turns touch", "exceeds strain_limit",
                 "the coil cannot be stretched straight"):
        assert what in msgs, what
    if kind == "me":
        assert "460" in msgs and "453.15" in msgs
    # an independent closure: the isotonic equilibrium under the force is at length_set
    p = presets.paper_3x3()
    for r in a[::7]:
        s, F = r["out"]["force"], r["out"]["force"][1]
        if s[0] == 0 and F > 0.0:
            assert rel(coil_equilibrium(p, r["T"], F).length, r["L"]) < 1e-9, r


def test_same_errors_as_python_backed(fmus):
    lo, hi = length_set_range(presets.paper_3x3())
    cases = [dict(name="below the range", L=0.5 * lo),
             dict(name="contact", L=0.035, T=350.0),
             dict(name="above the range", L=0.3),
             dict(name="straight rope", L=hi),
             dict(name="T out of range", L=0.1, T=460.0),
             dict(name="strain limit", L=0.11, T=400.0),
             dict(name="strain limit cs", L=0.18, kind="cs"),
             dict(name="length 0", L=0.0),
             dict(name="length nan", L=float("nan"))]
    for v in (3, 2):
        a = run("errors", fmus[("native", v)], dict(cases=cases, start_length=0.1))
        b = run("errors", fmus[("python", v)], dict(cases=cases, start_length=0.1))
        for c in cases:
            n = c["name"]
            (sa, ma), (sb, mb) = a[n], b[n]
            assert sa == sb == 3, (v, n, a[n], b[n])    # Error
            assert ma and mb, (v, n, "no log message")
            if n != "T out of range":
                assert ma[-1].split(": ", 1)[-1] == mb[-1].split(": ", 1)[-1], (v, n, ma, mb)
        assert "460" in a["T out of range"][1][-1] and "453.15" in a["T out of range"][1][-1]
        assert "length_set" in a["length 0"][1][-1] and "out of range" in a["length 0"][1][-1]
        assert "exceeds strain_limit" in a["strain limit"][1][-1]
        assert "exceeds strain_limit" in " ".join(a["strain limit cs"][1])
        assert "stretched straight" in a["above the range"][1][-1]
        assert "pulled straight" in a["straight rope"][1][-1]
        assert "adjacent coil turns touch" in a["contact"][1][-1]
        assert f"length = {0.5 * lo:.6g} m" in a["below the range"][1][-1]


@pytest.mark.parametrize("v", [3, 2])
def test_directional_derivatives_against_finite_differences_and_the_library(fmus, v):
    p = presets.paper_3x3()
    for T, L in ((300.0, 0.1), (350.0, 0.095), (280.0, 0.06), (420.0, 0.075)):
        d = run("derivatives", fmus[("native", v)], dict(T=T, L=L, hT=1e-3, hL=1e-6))
        names = d["names"]
        for k in ("T", "length_set"):
            for n, dd, fd in zip(names, d["dd"][k], d["fd"][k], strict=True):
                assert abs(dd - fd) <= 1e-6 * max(abs(fd), 1e-9) + 1e-12, (T, L, k, n, dd, fd)
        # the force follows F(T, L): dF/dL = 1 / (dL/dF), dF/dT = -(dL/dT) / (dL/dF) of the
        # library's implicit sensitivity; and the tangent stiffness is dF/dL
        s = coil_isometric(p, T, L)
        dLdT, dLdF = coil_sensitivity(p, s)
        i = names.index("force")
        assert rel(d["dd"]["length_set"][i], 1.0 / dLdF) < 1e-9
        assert rel(d["dd"]["T"][i], -dLdT / dLdF) < 1e-9
        assert rel(d["dd"]["length_set"][i], s.stiffness) < 1e-9


def _coupling(fmu: Path, h: float) -> list:
    """The docs' coupling loop (a 100 g mass on the isometric FMU, heated with 1 W) in a
    subprocess; its rows (t, L, force, T)."""
    text = (HERE.parent / "docs" / "fmu.md").read_text("utf-8")
    block = text.split("<!-- BEGIN COUPLING EXAMPLE -->", 1)[1].split(
        "<!-- END COUPLING EXAMPLE -->", 1)[0]
    code = block.split("```python\n", 1)[1].rsplit("```", 1)[0]
    code += ("\nimport json, os, sys\n"
             f"print('RESULT ' + json.dumps(hang_mass({str(fmu)!r}, h={h!r}, t_end=30.0)))\n"
             "sys.stdout.flush()\nos._exit(0)\n")
    r = run_code(code, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))[7:])


@pytest.mark.parametrize("h", [0.01, 0.1])
def test_coupling_example_of_the_docs_with_the_native_fmu(fmus, h):
    """The coupling pattern of docs/fmu.md on the native isometric FMU: the Python-backed
    FMU's run to 1e-9, settled on the isotonic equilibrium under the weight."""
    a, b = _coupling(fmus[("native", 3)], h), _coupling(fmus[("python", 3)], h)
    assert len(a) == len(b) == round(30.0 / h)
    for ra, rb in zip(a, b, strict=True):
        assert all(rel(x, y) < 1e-9 for x, y in zip(ra, rb, strict=True)), (ra, rb)
    t, L, F, T = a[-1]
    m, g = 0.1, 9.81
    assert T > 300.0 and abs(F - m * g) < 1e-3 * m * g, a[-1]
    L_iso = coil_equilibrium(presets.paper_3x3(), T, m * g).length
    assert abs(L - L_iso) < 1e-4 * L_iso, (L, L_iso)


# ----------------------------------------------------------------------- aarch64 under qemu

#: the heating and cooling run at a fixed length: P on for T_OFF s of T_END, step DT
T_END, DT, T_OFF, P, L_SET = 20.0, 0.05, 10.0, 2.0, 0.101


def _qemu() -> list[str]:
    q = shutil.which("qemu-aarch64")
    root = Path("/usr/aarch64-linux-gnu")
    assert q and (root / "lib" / "ld-linux-aarch64.so.1").exists(), \
        "qemu-aarch64 and the arm64 C library are needed (Debian: apt-get install qemu-user " \
        "libc6-arm64-cross; .ci/run installs them)"
    return [q, "-L", str(root)]


@pytest.fixture(scope="module")
def two_platforms(tmp_path_factory):
    d = tmp_path_factory.mktemp("isometric_platforms")
    fmu = build_native_fmu(d / "I3.fmu", causality="isometric",
                           platforms="x86_64-linux,aarch64-linux")
    x = d / "x"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(x)
    hosts = {}
    for name in ("x86_64-linux", "aarch64-linux"):
        exe = d / f"host-{name}"
        cc = ["cc"] if name == "x86_64-linux" else [*zig_cc(), "-target",
                                                    PLATFORMS[name].zig_target]
        subprocess.run([*cc, "-std=gnu11", "-O1", "-Wall", "-Werror", f"-I{fmi_headers()}",
                        str(HOST_C), "-o", str(exe), "-ldl", "-lm"],
                       check=True, capture_output=True, timeout=900)
        hosts[name] = exe
    return fmu, x, hosts


def _host_run(two_platforms, name: str, kind: str) -> list[tuple[float, ...]]:
    fmu, x, hosts = two_platforms
    md = read_model_description(str(fmu))
    vr = {m.name: m.valueReference for m in md.modelVariables}
    # the host's mechanical input is length_set, its second output the force
    env = dict(os.environ, VR_P=str(vr["P_heat"]), VR_F=str(vr["length_set"]),
               VR_T=str(vr["T"]), VR_L=str(vr["force"]))
    lib = x / "binaries" / name / "TCPMuscleIsometric.so"
    args = [md.guid, "3", kind, repr(T_END), repr(DT), repr(T_OFF), repr(P), repr(L_SET)]
    pre = _qemu() if name == "aarch64-linux" else []
    r = subprocess.run([*pre, str(hosts[name]), str(lib), *args], capture_output=True,
                       text=True, env=env, timeout=600)
    assert r.returncode == 0 and "DONE ok" in r.stdout, (name, kind, r.stdout[-2000:],
                                                          r.stderr[-2000:])
    rows = [tuple(map(float, ln.split()[1:])) for ln in r.stdout.splitlines()
            if ln.startswith("ROW ")]
    assert len(rows) == round(T_END / DT)
    return rows


@pytest.mark.long
@pytest.mark.parametrize("kind", ["cs", "me"])
def test_aarch64_binary_under_qemu_gives_the_linux_numbers(two_platforms, kind):
    ref = _host_run(two_platforms, "x86_64-linux", kind)
    p = presets.paper_3x3()
    # heated and cooled at the fixed length: the force follows the temperature
    tau, G = thermal.time_constant(p), thermal.conductance(p)
    T_on = 298.15 + P / G * (1 - math.exp(-T_OFF / tau))
    i_on = round(T_OFF / DT) - 1
    assert abs(ref[i_on][1] - T_on) < (1e-9 if kind == "cs" else 0.05) * T_on
    assert rel(ref[i_on][2], coil_isometric(p, ref[i_on][1], L_SET).load) < 1e-9
    F = [r[2] for r in ref]
    assert max(F) > F[0] + 0.1 and F[-1] < max(F) - 0.05   # the force rises when heated
    rows = _host_run(two_platforms, "aarch64-linux", kind)
    worst = max(rel(a, b) for ra, rb in zip(ref, rows, strict=True)
                for a, b in zip(ra, rb, strict=True))
    assert worst <= 1e-12, worst


def test_cli_builds_the_native_isometric_fmu(tmp_path, capsys):
    from tcp_muscle.cli.main import main  # the entry point of ``python -m tcp_muscle.cli``

    out = tmp_path / "N2.fmu"
    rc = main(["build-fmu", "--backend", "native", "--causality", "isometric",
               "--fmi-version", "2", "--out", str(out)])
    said = capsys.readouterr()
    assert rc == 0 and "isometric, native backend, FMI 2.0" in said.out, said.err
    md = read_model_description(str(out))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "TCPMuscleIsometric"
    assert any(v.name == "length_set" for v in md.modelVariables)
