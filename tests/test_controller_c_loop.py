"""The closed loop of the muscle FMU and the controller FMU in a C host
(``tests/c_host/loop_host.c``: no Python between the two FMUs, FMI 3.0 and 2.0, the host's
build)
gives the loop of ``tcp-muscle track --controller fmu:`` in the project's runtime (fmpy, the
muscle FMU's Co-Simulation step): the same commands and temperatures bit for bit."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from tcp_muscle.controllers.controller_fmu import IDENTIFIER, FMUController, build_pid_fmu
from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.experiments.loop import make_controller, run_loop
from tcp_muscle.fmu_build.core_build import build_native_fmu, fmi_headers
from tcp_muscle.model import presets
from tcp_muscle.runtime.plant import FMUPlant

HOST = Path(__file__).parent / "c_host" / "loop_host.c"
P = presets.paper_3x3()
DT, T_END, T_SWITCH, R0, R1, F, T_AMB = 0.2, 60.0, 20.0, -0.04, 0.03, 1.2, 298.15


def _c_loop(muscle: Path, ctrl: Path, td: Path, v: int) -> np.ndarray:
    exe = td / "loop_host"
    subprocess.run(["cc", "-std=c99", "-O1", f"-I{fmi_headers()}", str(HOST), "-o", str(exe),
                    "-ldl", "-lm"], check=True)
    args = [str(v)]
    for fmu, ident, name in ((muscle, "TCPMuscle", "m"), (ctrl, IDENTIFIER, "c")):
        x = td / name
        with zipfile.ZipFile(fmu) as z:
            z.extractall(x)
        md = read_model_description(str(fmu))
        args += [str(x / "binaries" / ("x86_64-linux" if v == 3 else "linux64") /
                     f"{ident}.so"), md.guid]
        if name == "m":   # FMI 2.0: the resource folder's URI
            args.append(str(x / "resources") if v == 3 else (x / "resources").as_uri())
        else:
            vm = {v.name: v.valueReference for v in read_model_description(str(muscle))
                  .modelVariables}
            vc = {v.name: v.valueReference for v in md.modelVariables}
    vrs = [vm["P_heat"], vm["F_load"], vm["T_amb"], vm["length"], vm["T"], vc["length"],
           vc["contraction_ref"], vc["P_heat"]]
    r = subprocess.run([str(exe), *args, *map(str, vrs), *map(repr, (T_END, DT, T_SWITCH, R0,
                                                                       R1, F, T_AMB))],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "DONE ok" in r.stdout, (r.stdout[-2000:], r.stderr[-2000:])
    return np.array([[float(x) for x in ln.split()[1:]] for ln in r.stdout.splitlines()
                     if ln.startswith("ROW ")])


@pytest.mark.parametrize("v", [3, 2])
def test_the_two_fmus_in_c_give_the_runtimes_loop(tmp_path, v):
    muscle = build_native_fmu(tmp_path / "muscle" / "TCPMuscle.fmu", P, v)
    ctrl = build_pid_fmu(tmp_path / "ctrl" / "Controller.fmu",
                         make_controller("pid", P, DT, 393.15, None, T_AMB, F), v)
    rows = _c_loop(muscle, ctrl, tmp_path, v)
    n = int(round(T_END / DT))
    assert rows.shape == (n, 4)

    def reference(t):
        return np.where(np.asarray(t) < T_SWITCH - 1e-9, R0, R1)

    # the muscle FMU's own Co-Simulation step, as in the C host (make_plant's default is
    # Model Exchange under CVode)
    plant = FMUPlant(muscle, interface="CoSimulation", start={"T": T_AMB, "T_amb": T_AMB,
                                                              "F_load": F, "P_heat": 0.0})
    c = FMUController.for_loop(ctrl, DT)
    try:
        tr = run_loop(plant, c, reference, T_END, DT, F, (), T_AMB)
    finally:
        plant.close()
        c.close()
    assert np.array_equal(rows[:, 0], tr.time)
    assert np.array_equal(rows[:, 1], tr.P)                 # the commands [W], bit for bit
    # the muscle after each step is the next sample's truth in the runtime's trace
    assert np.array_equal(rows[:-1, 3], tr.T[1:])           # [K]
    L0 = prediction(P).L0
    assert np.allclose((L0 - rows[:-1, 2]) / L0, tr.contraction[1:], rtol=0, atol=1e-12)
    assert rows[-1, 1] > 0 and abs((L0 - rows[-1, 2]) / L0 - R1) < 1e-3   # it tracks
