"""The two-FMU loop in C on every runnable platform: the native muscle FMU under the controller
FMU (PID, and MPC with its estimator), closed by one C host (``tests/c_host/loop_host.c``, FMI
3.0 and 2.0) compiled for this machine, for aarch64-linux (run under qemu-aarch64) and for
x86_64-windows (run under wine), each driving its own platform's binaries of ``--platforms
all`` builds. The aarch64 loop gives the host's commands, lengths and temperatures bit for bit;
the Windows one within 1e-9 (its C library's elementary functions differ from glibc's in the
last bit). The five-platform builds take minutes: in the long set (.ci/run); the quick set
closes the host's loop with the host's builds and checks that it tracks the reference."""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from tcp_muscle.controllers.controller_fmu import IDENTIFIER
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.fmu_build.core_build import fmi_headers
from tcp_muscle.fmu_build.platforms import PLATFORMS, zig_cc
from tcp_muscle.model import presets
from tests.fixtures.fmu_builds import built, built_controller

HOST_C = Path(__file__).parent / "c_host" / "loop_host.c"
NAMES = ("x86_64-linux", "aarch64-linux", "x86_64-windows")
#: the run: contraction_ref R0 before T_SWITCH, R1 from it; the controller FMU's told load F [N]
DT, T_END, T_SWITCH, R0, R1, F, T_AMB = 0.2, 40.0, 20.0, 0.02, 0.035, 0.981, 298.15
L0 = prediction(presets.paper_3x3()).L0


def _compile(d: Path, name: str) -> Path:
    exe = d / f"loop-{name}{'.exe' if name.endswith('windows') else ''}"
    if not exe.is_file():
        cc = ["cc"] if name == "x86_64-linux" else [*zig_cc(), "-target",
                                                    PLATFORMS[name].zig_target]
        libs = [] if name.endswith("windows") else ["-ldl"]
        subprocess.run([*cc, "-std=gnu11", "-O1", "-ffp-contract=off", "-Wall", "-Werror",
                        f"-I{fmi_headers()}", str(HOST_C), "-o", str(exe), *libs, "-lm"],
                       check=True, capture_output=True, timeout=900)
    return exe


def _extract(d: Path, fmu: Path) -> Path:
    x = d / f"x-{fmu.parent.parent.name}-{fmu.stem}"
    if not x.is_dir():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(x)
    return x


def _loop(d: Path, name: str, v: int, muscle: Path, ctrl: Path) -> np.ndarray:
    """Rows ``t, P_heat [W], length [m], T [K]`` of the loop on platform ``name``."""
    pl = PLATFORMS[name]
    libs = [_extract(d, fmu) / "binaries" / pl.folder(v) / f"{ident}{pl.suffix}"
            for fmu, ident in ((muscle, "TCPMuscle"), (ctrl, IDENTIFIER))]
    mm, mc = read_model_description(str(muscle)), read_model_description(str(ctrl))
    vm = {x.name: x.valueReference for x in mm.modelVariables}
    vc = {x.name: x.valueReference for x in mc.modelVariables}
    vrs = [vm["P_heat"], vm["F_load"], vm["T_amb"], vm["length"], vm["T"], vc["length"],
           vc["contraction_ref"], vc["P_heat"]]
    env = dict(os.environ)
    exe = str(_compile(d, name))
    if name == "aarch64-linux":
        qemu = shutil.which("qemu-aarch64")
        assert qemu and Path("/usr/aarch64-linux-gnu/lib/ld-linux-aarch64.so.1").exists(), \
            "qemu-aarch64 and the arm64 C library are needed (Debian: apt-get install " \
            "qemu-user libc6-arm64-cross; .ci/run installs them)"
        cmd, paths = [qemu, "-L", "/usr/aarch64-linux-gnu", exe], [str(p) for p in libs]
    elif name == "x86_64-windows":
        wine = shutil.which("wine64") or shutil.which("wine")
        assert wine, "wine64 is needed (Debian: apt-get install wine64; .ci/run installs it)"
        env.update(WINEPREFIX=str(d / "wine"), WINEDEBUG="-all",
                   WINEDLLOVERRIDES="mscoree,mshtml=")
        # wine maps the Unix root to drive Z:
        cmd, paths = [wine, exe], ["Z:" + str(p).replace("/", "\\") for p in libs]
    else:
        cmd, paths = [exe], [str(p) for p in libs]
    # the native muscle reads no resources: none passed ("-")
    args = [str(v), paths[0], mm.guid, "-", paths[1], mc.guid, *map(str, vrs),
            *map(repr, (T_END, DT, T_SWITCH, R0, R1, F, T_AMB))]
    r = subprocess.run([*cmd, *args], capture_output=True, text=True, env=env, timeout=1200)
    assert r.returncode == 0 and "DONE ok" in r.stdout, (name, v, r.stdout[-2000:],
                                                          r.stderr[-2000:])
    rows = np.array([[float(x) for x in ln.split()[1:]] for ln in r.stdout.splitlines()
                     if ln.startswith("ROW ")])
    assert rows.shape == (round(T_END / DT), 4), (name, v, rows.shape)
    return rows


def _check_tracks(rows: np.ndarray) -> None:
    """The loop follows the reference: heats, holds R0, then R1, within 1e-3 of contraction."""
    P, contraction = rows[:, 1], (L0 - rows[:, 2]) / L0
    assert np.all(P >= 0.0) and P.max() > 0.0
    before = rows[:, 0] + DT < T_SWITCH - 1e-9
    assert abs(contraction[before][-1] - R0) < 1e-3, contraction[before][-1]
    assert abs(contraction[-1] - R1) < 1e-3, contraction[-1]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """The module's folder: the C hosts compiled once, each FMU extracted once."""
    return tmp_path_factory.mktemp("loop_platforms")


@pytest.mark.parametrize("controller", ["pid", "mpc"])
@pytest.mark.parametrize("v", [3, 2])
def test_the_hosts_loop_tracks_the_reference(work, v, controller):
    muscle = built("native", fmi_version=v)
    ctrl = built_controller(v, controller=controller)
    _check_tracks(_loop(work, "x86_64-linux", v, muscle, ctrl))


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("controller", ["pid", "mpc"])
@pytest.mark.parametrize("v", [3, 2])
def test_aarch64_and_windows_close_the_hosts_loop(work, v, controller):
    muscle = built("native", fmi_version=v, platforms="all")
    ctrl = built_controller(v, controller=controller, platforms="all")
    for fmu in (muscle, ctrl):
        with zipfile.ZipFile(fmu) as z:
            assert len([n for n in z.namelist() if n.startswith("binaries/")]) == 5, fmu
    host = _loop(work, "x86_64-linux", v, muscle, ctrl)
    _check_tracks(host)
    arm = _loop(work, "aarch64-linux", v, muscle, ctrl)
    assert np.array_equal(arm, host), np.max(np.abs(arm - host), axis=0)   # bit for bit
    win = _loop(work, "x86_64-windows", v, muscle, ctrl)
    assert np.array_equal(win[:, 0], host[:, 0])
    assert np.max(np.abs(win - host)) <= 1e-9, np.max(np.abs(win - host), axis=0)
