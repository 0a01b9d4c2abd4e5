"""The native FMU on every platform: one ``--platforms all`` FMU (FMI 3.0 and 2.0) carries five
binaries; each has the right format and architecture, exports exactly the FMI functions and
imports only its system C library; the ones that can run here (x86_64-linux natively,
aarch64-linux under qemu-aarch64, x86_64-windows under wine) give the same T and length over
a heating and cooling run, driven by one C host cross-compiled by the same toolchain.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from tcp_muscle.fmu_build.core_build import build_native_fmu, fmi_headers
from tcp_muscle.fmu_build.platforms import (
    PLATFORMS,
    check_binary,
    exported_functions,
    fmi_functions,
    imported_libraries,
    parse_platforms,
    zig_cc,
)
from tcp_muscle.model import presets, thermal

# platform builds (zig for five targets, the hosts under qemu and wine): minutes on a first
# run; in the long set of .ci/run, not in the README's test command
pytestmark = [pytest.mark.slow, pytest.mark.long]
HERE = Path(__file__).parent
HOST_C = HERE / "c_host" / "portable_host.c"
#: the heating and cooling run: P on for T_OFF s of T_END, step DT
T_END, DT, T_OFF, P, F = 20.0, 0.05, 10.0, 2.0, 0.981


def _wine() -> str:
    for c in ("wine64", "/usr/lib/wine/wine64", "wine"):
        if shutil.which(c):
            return shutil.which(c) or c
    raise AssertionError("wine64 is not installed (Debian: apt-get install wine64; .ci/run "
                         "installs it)")


def _qemu() -> list[str]:
    q = shutil.which("qemu-aarch64")
    root = Path("/usr/aarch64-linux-gnu")
    assert q and (root / "lib" / "ld-linux-aarch64.so.1").exists(), \
        "qemu-aarch64 and the arm64 C library are needed (Debian: apt-get install qemu-user " \
        "libc6-arm64-cross; .ci/run installs them)"
    return [q, "-L", str(root)]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("platforms")
    out = {}
    for v in (3, 2):
        fmu = build_native_fmu(d / f"TCPMuscleNative{v}.fmu", fmi_version=v, platforms="all")
        x = d / f"x{v}"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(x)
        out[v] = (fmu, x)
    hosts = {}
    for name in ("x86_64-linux", "aarch64-linux", "x86_64-windows"):
        # the host's own by the system compiler, the others by zig for the libraries' targets
        exe = d / f"host-{name}{'.exe' if name.endswith('windows') else ''}"
        cc = ["cc"] if name == "x86_64-linux" else [*zig_cc(), "-target",
                                                    PLATFORMS[name].zig_target]
        libs = [] if name.endswith("windows") else ["-ldl"]
        subprocess.run([*cc, "-std=gnu11", "-O1", "-Wall", "-Werror", f"-I{fmi_headers()}",
                        str(HOST_C), "-o", str(exe), *libs, "-lm"],
                       check=True, capture_output=True, timeout=900)
        hosts[name] = exe
    wineprefix = d / "wine"
    return dict(fmus=out, hosts=hosts, dir=d, wineprefix=wineprefix)


def _lib(x: Path, name: str, v: int) -> Path:
    pl = PLATFORMS[name]
    return x / "binaries" / pl.folder(v) / f"TCPMuscle{pl.suffix}"


def _run(built, name: str, v: int, kind: str) -> list[tuple[float, float, float]]:
    fmu, x = built["fmus"][v]
    md = read_model_description(str(fmu))
    vr = {m.name: m.valueReference for m in md.modelVariables}
    env = dict(os.environ, VR_P=str(vr["P_heat"]), VR_F=str(vr["F_load"]), VR_T=str(vr["T"]),
               VR_L=str(vr["length"]))
    lib = _lib(x, name, v)
    args = [md.guid, str(v), kind, repr(T_END), repr(DT), repr(T_OFF), repr(P), repr(F)]
    host = str(built["hosts"][name])
    if name == "aarch64-linux":
        cmd = [*_qemu(), host, str(lib), *args]
    elif name == "x86_64-windows":
        env.update(WINEPREFIX=str(built["wineprefix"]), WINEDEBUG="-all", WINEDLLOVERRIDES=
                   "mscoree,mshtml=")
        # wine maps the Unix root to drive Z:
        cmd = [_wine(), host, "Z:" + str(lib).replace("/", "\\"), *args]
    else:
        cmd = [host, str(lib), *args]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0 and "DONE ok" in r.stdout, (name, v, kind, r.stdout[-2000:],
                                                          r.stderr[-2000:])
    rows = [tuple(map(float, ln.split()[1:])) for ln in r.stdout.splitlines()
            if ln.startswith("ROW ")]
    assert len(rows) == round(T_END / DT)
    return rows  # type: ignore[return-value]


def test_one_fmu_carries_five_binaries_and_its_sources(built):
    for v in (3, 2):
        fmu, _ = built["fmus"][v]
        assert validate_fmu(str(fmu)) == []
        with zipfile.ZipFile(fmu) as z:
            names = set(z.namelist())
        for pl in PLATFORMS.values():
            assert f"binaries/{pl.folder(v)}/TCPMuscle{pl.suffix}" in names, (v, pl.name)
        assert len([n for n in names if n.startswith("binaries/")]) == 5
        assert any(n.startswith("sources/") and n.endswith(".c") for n in names)
    # FMI 2.0 folder names where they exist, FMI 3.0 tuples otherwise
    assert {p.folder(2) for p in PLATFORMS.values()} == {
        "linux64", "win64", "darwin64", "aarch64-linux", "aarch64-darwin"}


@pytest.mark.parametrize("v", [3, 2])
def test_every_binary_format_architecture_exports_and_imports(built, v):
    _, x = built["fmus"][v]
    want = fmi_functions(v, fmi_headers())
    assert len(want) == (75 if v == 3 else 44)   # the standards' function counts
    for name in PLATFORMS:
        lib = _lib(x, name, v)
        assert check_binary(lib, name, v, fmi_headers()) == [], name
        assert exported_functions(lib) == want
    assert imported_libraries(_lib(x, "x86_64-darwin", v)) == ["/usr/lib/libSystem.B.dylib"]
    assert imported_libraries(_lib(x, "aarch64-darwin", v)) == ["/usr/lib/libSystem.B.dylib"]
    win = imported_libraries(_lib(x, "x86_64-windows", v))
    assert "KERNEL32.dll" in win and all(
        n == "KERNEL32.dll" or n.startswith("api-ms-win-crt-") for n in win), win
    assert set(imported_libraries(_lib(x, "aarch64-linux", v))) <= {"libc.so.6", "libm.so.6"}


def test_binary_checks_can_fail(built):
    _, x = built["fmus"][3]
    linux = _lib(x, "x86_64-linux", 3)
    # a Linux binary declared as the Windows one, the FMI 3.0 binary checked as FMI 2.0
    assert any("expected PE x86_64" in m for m in check_binary(linux, "x86_64-windows", 3,
                                                                  fmi_headers()))
    assert any("exports differ" in m for m in check_binary(linux, "x86_64-linux", 2,
                                                              fmi_headers()))
    # the Python interpreter: exports beyond the FMI functions, imports beyond libc
    other = Path(sys.executable).resolve()   # an ELF (a PATH entry may be a shell shim)
    assert any("imports" in m or "exports" in m
               for m in check_binary(other, "x86_64-linux", 3, fmi_headers()))


@pytest.mark.parametrize("v", [3, 2])
@pytest.mark.parametrize("kind", ["cs", "me"])
def test_runnable_binaries_give_the_linux_numbers(built, v, kind):
    ref = _run(built, "x86_64-linux", v, kind)
    p = presets.paper_3x3()
    tau, G = thermal.time_constant(p), thermal.conductance(p)
    T_on = 298.15 + P / G * (1 - math.exp(-T_OFF / tau))
    T_exact = 298.15 + (T_on - 298.15) * math.exp(-(T_END - T_OFF) / tau)
    # CS steps the thermal ODE exactly; ME with explicit Euler is first order in DT
    assert abs(ref[-1][1] - T_exact) < (1e-9 if kind == "cs" else 0.05), (ref[-1], T_exact)
    assert max(r[1] for r in ref) > 305.0   # heated, then cooled
    for name in ("aarch64-linux", "x86_64-windows"):
        rows = _run(built, name, v, kind)
        worst = max(abs(a - b) / abs(a) for ra, rb in zip(ref, rows, strict=True)
                    for a, b in zip(ra, rb, strict=True))
        assert worst <= 1e-12, (name, worst)


def test_platform_list_is_validated():
    assert parse_platforms("all") == tuple(PLATFORMS)
    assert parse_platforms("x86_64-windows, aarch64-linux") == ("x86_64-windows",
                                                                "aarch64-linux")
    with pytest.raises(ValueError, match="unknown platform 'win64'.*x86_64-windows"):
        parse_platforms("win64")
    with pytest.raises(ValueError, match="names no platform"):
        parse_platforms(",")


def test_cli_platforms(tmp_path):
    cli = [sys.executable, "-m", "tcp_muscle.cli", "build-fmu"]
    out = tmp_path / "two.fmu"
    r = subprocess.run([*cli, "--backend", "native", "--fmi-version", "2", "--platforms",
                        "x86_64-windows,aarch64-linux", "--out", str(out)],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0 and "x86_64-windows, aarch64-linux" in r.stdout, r.stderr
    with zipfile.ZipFile(out) as z:
        assert sorted(n for n in z.namelist() if n.startswith("binaries/")) == [
            "binaries/aarch64-linux/TCPMuscle.so", "binaries/win64/TCPMuscle.dll"]
    r = subprocess.run([*cli, "--backend", "native", "--platforms", "win64", "--out",
                        str(tmp_path / "x.fmu")], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown platform 'win64'" in r.stderr, r.stderr
    r = subprocess.run([*cli, "--platforms", "all", "--out", str(tmp_path / "y.fmu")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "needs --backend native" in r.stderr, r.stderr


def test_macos_install_names_are_the_binaries_own(built):
    """A Mach-O dylib's install name is its own file name under @rpath, not the temporary path
    it was linked at (so two builds are the same bytes and a host may place it anywhere)."""
    import lief

    for v in (3, 2):
        _, x = built["fmus"][v]
        for name in ("x86_64-darwin", "aarch64-darwin"):
            lib = _lib(x, name, v)
            data = lib.read_bytes()
            binary = lief.parse(list(data))
            dylib = binary.get(lief.MachO.LoadCommand.TYPE.ID_DYLIB)
            assert dylib.name == f"@rpath/{lib.name}", (name, v, dylib.name)
            assert b"tcpm_native_" not in data and b"/tmp/" not in data
