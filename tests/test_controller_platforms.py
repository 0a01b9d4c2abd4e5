"""The controller FMU's five binaries (``--platforms all``): the Linux aarch64 one under
qemu-aarch64 and the Windows one under wine run the same C host through the same calls as the
host's own, and give the same commands bit for bit (FMI 3.0 and 2.0). The five-platform builds
are in the long set (.ci/run); the host's own binary, driven by the same C host, is checked in
the quick set."""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from tcp_muscle.cli.main import main
from tcp_muscle.controllers.controller_fmu import IDENTIFIER
from tcp_muscle.fmu_build.core_build import fmi_headers
from tcp_muscle.fmu_build.platforms import PLATFORMS, zig_cc
from tests.fixtures.fmu_builds import built_controller

HOST_C = Path(__file__).parent / "c_host" / "portable_host.c"
NAMES = ("x86_64-linux", "aarch64-linux", "x86_64-windows")


def _build(d: Path, names: tuple[str, ...], platforms: list[str]) -> dict:
    fmus = {}
    for v in (3, 2):
        fmu = d / f"c{v}.fmu"
        if platforms:
            assert main(["build-controller-fmu", "--fmi-version", str(v), *platforms,
                         "--out", str(fmu)]) == 0
        else:   # the host only: the run's shared build (tests/fixtures/fmu_builds)
            fmu = built_controller(v)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d / f"x{v}")
            n_bin = len([n for n in z.namelist() if n.startswith("binaries/")])
            assert n_bin == (5 if platforms else 1)
        fmus[v] = fmu
    hosts = {}
    for name in names:
        exe = d / f"host-{name}{'.exe' if name.endswith('windows') else ''}"
        cc = ["cc"] if name == "x86_64-linux" else [*zig_cc(), "-target",
                                                    PLATFORMS[name].zig_target]
        libs = [] if name.endswith("windows") else ["-ldl"]
        subprocess.run([*cc, "-std=gnu11", "-O1", f"-I{fmi_headers()}", str(HOST_C), "-o",
                        str(exe), *libs, "-lm"], check=True, capture_output=True, timeout=900)
        hosts[name] = exe
    return dict(dir=d, fmus=fmus, hosts=hosts)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The controller FMU for all five platforms and the C host for three (zig: long)."""
    return _build(tmp_path_factory.mktemp("ctrl_platforms"), NAMES, ["--platforms", "all"])


@pytest.fixture(scope="module")
def built_host(tmp_path_factory):
    """The controller FMU for the host only (the default build) and the C host with cc."""
    return _build(tmp_path_factory.mktemp("ctrl_host"), ("x86_64-linux",), [])


def _run(built, name: str, v: int) -> list[str]:
    fmu = built["fmus"][v]
    md = read_model_description(str(fmu))
    vr = {m.name: m.valueReference for m in md.modelVariables}
    # the host sets "P" and "F" and reads "T" and "L": here contraction_ref and the measured
    # length, the command and the model temperature
    env = dict(os.environ, VR_P=str(vr["contraction_ref"]), VR_F=str(vr["length"]),
               VR_T=str(vr["P_heat"]), VR_L=str(vr["T_est"]))
    pl = PLATFORMS[name]
    lib = built["dir"] / f"x{v}" / "binaries" / pl.folder(v) / f"{IDENTIFIER}{pl.suffix}"
    args = [md.guid, str(v), "cs", "6.0", "0.2", "3.0", "0.03", "0.0995"]
    host = str(built["hosts"][name])
    if name == "aarch64-linux":
        qemu = shutil.which("qemu-aarch64")
        assert qemu, "qemu-aarch64 is needed (Debian: apt-get install qemu-user)"
        cmd = [qemu, "-L", "/usr/aarch64-linux-gnu", host, str(lib), *args]
    elif name == "x86_64-windows":
        wine = shutil.which("wine64") or shutil.which("wine")
        assert wine, "wine64 is needed (Debian: apt-get install wine64)"
        env.update(WINEPREFIX=str(built["dir"] / "wine"), WINEDEBUG="-all",
                   WINEDLLOVERRIDES="mscoree,mshtml=")
        cmd = [wine, host, "Z:" + str(lib).replace("/", "\\"), *args]
    else:
        cmd = [host, str(lib), *args]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0 and "DONE ok" in r.stdout, (name, v, r.stdout[-2000:],
                                                          r.stderr[-2000:])
    return [ln for ln in r.stdout.splitlines() if ln.startswith("ROW ")]


def _check_host_rows(rows: list[str]) -> None:
    assert len(rows) == 30
    P = [float(r.split()[2]) for r in rows]
    assert max(P) > 0.0 and P[-1] == 0.0   # heating to the reference, then reference 0


@pytest.mark.parametrize("v", [3, 2])
def test_the_host_binary_heats_to_the_reference_then_stops(built_host, v):
    _check_host_rows(_run(built_host, "x86_64-linux", v))


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("v", [3, 2])
def test_every_platform_gives_the_same_commands(built, v):
    rows = {name: _run(built, name, v) for name in NAMES}
    _check_host_rows(rows["x86_64-linux"])
    for name in NAMES[1:]:
        assert rows[name] == rows["x86_64-linux"], name
