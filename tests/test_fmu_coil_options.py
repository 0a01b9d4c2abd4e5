"""The coil's thermal options in the muscle FMU (both cores, FMI 3.0 and 2.0):
``convection_geometry``, ``radiation_view`` and ``heater_node`` are parameters of every build,
each option's Co-Simulation run conserves energy (to 1e-9 of the heat input), and the options
leave the linear default's generated code untouched.

Each FMU run happens in its own process (tests/fixtures/fmu_probe.py, forked from a warm
parent: tests/fixtures/fork_server.py).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import simpson

from tcp_muscle.model import presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_module

NEW = ("convection_geometry", "radiation_view", "heater_node")
OPTIONS = {
    "blended-helix": dict(heat_loss_model="natural"),
    "coil-horizontal": dict(heat_loss_model="natural", orientation="horizontal",
                            convection_geometry="coil"),
    "rope-none": dict(heat_loss_model="natural", convection_geometry="rope",
                      radiation_view="none"),
    "two-surface-natural-coil": dict(heat_loss_model="natural", thermal_nodes="two",
                                     heater_node="surface", internal_conductance=0.2,
                                     convection_geometry="coil"),
    "two-surface-linear": dict(thermal_nodes="two", heater_node="surface",
                               internal_conductance=0.2),
}


def _build(core, version, p):
    # the run's shared build of the variant (tests/fixtures/fmu_builds.py; tests only read it):
    # the FMI 3.0 build of the two-node natural option serves both tests below
    return built(core, "M.fmu", p, fmi_version=version)


def _probe(mode: str, fmu: Path, args: dict):
    # in its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_module("tests.fixtures.fmu_probe", mode, str(fmu), json.dumps(args),
                   timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.parametrize("core", ["native", "python"])
@pytest.mark.parametrize("version", [3, 2])
def test_new_options_are_parameters(core, version):
    """Each new option is a String variable of the modelDescription with its value as start
    (the native core: compiled in, a constant; the Python core: a fixed parameter)."""
    p = presets.paper_3x3(**OPTIONS["two-surface-natural-coil"])
    assert (p.convection_geometry, p.radiation_view, p.heater_node) == ("coil", "helix",
                                                                       "surface")
    fmu = _build(core, version, p)
    with zipfile.ZipFile(fmu) as z:
        xml = z.read("modelDescription.xml").decode()
    for name, value in (("convection_geometry", "coil"), ("radiation_view", "helix"),
                        ("heater_node", "surface")):
        i = xml.index(f'name="{name}"')
        element = xml[xml.rfind("<", 0, i):xml.find("</", i)]
        assert f'"{value}"' in element, element
        assert "String" in element or "<String" in xml[i:xml.find("</ScalarVariable", i)]


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
@pytest.mark.parametrize("option", list(OPTIONS))
def test_energy_balance_in_co_simulation(core, option):
    """1.5 W for 20 s in steps of 0.01 s: the heat input P t equals the stored heat
    sum C_i (T_i - T_0) plus the integral of the FMU's heat_loss (Simpson's rule) to 1e-9."""
    p = presets.paper_3x3(**OPTIONS[option])
    fmu = _build(core, 3, p)
    two = thermal.n_states(p) == 2
    h, n, P = 0.01, 2000, 1.5
    outs = ["T", "heat_loss"] + (["T_surface"] if two else [])
    rows = _probe("steps", fmu, dict(h=h, inputs=[{"P_heat": P}] * n, outputs=outs))
    t = h * np.arange(n + 1)
    q = np.array([0.0] + [r["heat_loss"] for r in rows])   # T = T_amb at t = 0: no loss
    C = thermal.node_capacities(p)
    stored = C[0] * (rows[-1]["T"] - p.T_ref)
    if two:
        stored += C[1] * (rows[-1]["T_surface"] - p.T_ref)
    assert rows[-1]["T"] - p.T_ref > 20.0
    assert stored + simpson(q, x=t) == pytest.approx(P * t[-1], rel=1e-9)


def test_options_do_not_enter_the_linear_default(tmp_path):
    """The linear one-node build's generated C is the same whatever the coil options (they act
    on the natural heat loss and on two nodes only)."""
    from tcp_muscle.fmu_build.cores.native import codegen

    texts = []
    for i, kw in enumerate([{}, dict(convection_geometry="rope", radiation_view="none",
                                     heater_node="surface")]):
        d = tmp_path / str(i)
        d.mkdir()
        texts.append(codegen.generate(presets.paper_3x3(**kw), d).read_text())
    assert texts[0] == texts[1]
