"""The closed loop of two FMUs in independent masters: ``tcp-muscle build-ssp`` writes the
muscle FMU and the PID controller FMU with their connections and parameter values as an SSP 1.0
archive (checked against the SSP 1.0 schema); ecos and libcosim run it.

Both masters are Jacobi (every FMU steps, then the connections are exchanged), so the command
reaches the muscle one step after the measurement it was computed from. The ecos loop equals,
within 1e-9, (a) the same algorithm in the project's runtime and (b) the Python PID in
``run_loop`` against the same muscle FMU (Co-Simulation) with that one-sample delay (without
the load step, where run_loop measures again at the step's instant); libcosim (FMI 2.0) equals
(a) within 1e-9.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.cli.main import main
from tcp_muscle.experiments.loop import TrackingSettings, make_controller, run_loop
from tcp_muscle.experiments.ssp import (
    SSD,
    run_ecos,
    run_jacobi,
    run_libcosim,
    validate_ssd,
)
from tcp_muscle.model import presets
from tcp_muscle.runtime.plant import FMUPlant

P = presets.paper_3x3()
SC = TrackingSettings(controller="pid").make_scenario()


@pytest.fixture(scope="module")
def ssps(tmp_path_factory) -> dict[int, Path]:
    d = tmp_path_factory.mktemp("ssp")
    out = {}
    for v in (3, 2):
        out[v] = d / f"loop{v}.ssp"
        assert main(["build-ssp", "--fmi-version", str(v), "--out", str(out[v])]) == 0
    return out


@pytest.fixture(scope="module")
def jacobi(ssps):
    """jacobi(v): the project runtime's Jacobi run of the FMI ``v`` archive on the standard
    scenario (with its load step), run on first use and shared (the results are only read)."""
    made: dict = {}

    def get(v: int) -> dict:
        if v not in made:
            made[v] = run_jacobi(ssps[v], SC.duration, 0.2, SC.reference, SC.load_steps)
        return made[v]
    return get


def test_the_archive_holds_both_fmus_and_validates_against_the_ssp_schema(ssps, tmp_path):
    with zipfile.ZipFile(ssps[3]) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/controller.fmu",
                                        "resources/muscle.fmu"]
        z.extractall(tmp_path)
    ssd = tmp_path / "SystemStructure.ssd"
    validate_ssd(ssd)
    root = ET.parse(ssd).getroot()
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in root.iter(f"{{{SSD}}}Connection")}
    assert conns == {("muscle", "length", "controller", "length"),
                     ("controller", "P_heat", "muscle", "P_heat")}
    # the check can fail: a connector of no SSP kind is refused
    c = next(root.iter(f"{{{SSD}}}Connector"))
    c.set("kind", "sideways")
    bad = tmp_path / "bad.ssd"
    ET.ElementTree(root).write(bad)
    with pytest.raises(ValueError, match="does not validate against the SSP 1.0 schema"):
        validate_ssd(bad)


class OneSampleLate:
    """The Python PID with the actuation of a Jacobi master: the command computed from the
    measurement at t_k is applied from t_{k+1} (0 W over the first step)."""

    def __init__(self, inner):
        self.inner, self.name, self.u = inner, inner.name, 0.0
        self.solve_times, self.log, self.commands = inner.solve_times, [], []

    def control(self, t, meas, reference, T_amb=None):
        u = self.inner.control(t, meas, reference, T_amb)
        self.commands.append(u)
        applied, self.u = self.u, u
        self.log.append(dict(self.inner.log[-1], P=applied))
        return applied

    def reset(self):
        self.inner.reset()


@pytest.mark.slow
@pytest.mark.parametrize("v", [3, 2])
def test_ecos_runs_the_loop_as_the_runtime_and_the_python_pid_do(ssps, jacobi, v, tmp_path):
    a = run_ecos(ssps[v], SC.duration, 0.2, SC.reference, SC.load_steps)
    b = jacobi(v)
    for k in ("length", "T", "u"):
        assert np.max(np.abs(a[k] - b[k])) <= 1e-9, k
    assert a["u"].max() > 1.0 and a["T"].max() > 330.0
    # (b) without the load step: run_loop measures again at the instant of an input change
    # (the length follows a load at once), which a Jacobi master passes on one step later
    a = run_ecos(ssps[v], SC.duration, 0.2, SC.reference, [])
    with zipfile.ZipFile(ssps[v]) as z:
        z.extract("resources/muscle.fmu", tmp_path)
    ctrl = OneSampleLate(make_controller("pid", P))
    pl = FMUPlant(tmp_path / "resources" / "muscle.fmu", interface="CoSimulation")
    try:
        tr = run_loop(pl, ctrl, SC.reference, SC.duration, 0.2, SC.load, [], SC.T_amb)
    finally:
        pl.close()
    assert tr.status == "ok"
    assert np.max(np.abs(np.array(ctrl.commands) - a["u"])) <= 1e-9
    assert np.max(np.abs(tr.T[1:] - a["T"][:-1])) <= 1e-9


@pytest.mark.slow
def test_libcosim_runs_the_fmi2_loop_as_the_runtime_does(ssps, jacobi):
    a = run_libcosim(ssps[2], SC.duration, 0.2, SC.reference, SC.load_steps)
    b = jacobi(2)
    for k in ("length", "T", "u"):
        assert np.max(np.abs(a[k] - b[k])) <= 1e-9, k
    assert math.isclose(a["time"][-1], SC.duration)
    assert a["u"].max() > 1.0


def test_build_ssp_refuses_what_it_cannot_write(capsys):
    assert main(["build-ssp", "--out", "loop.zip"]) == 2
    assert "must end in .ssp" in capsys.readouterr().err
    assert main(["build-ssp", "--controller", "pid", "--reference", "ref.csv"]) == 2
    assert "allowed with --controller mpc" in capsys.readouterr().err
