"""FMI 2.0 FMUs in the project's runtime: FMUPlant, ``tcp-muscle step`` and ``tcp-muscle track``
take FMI 2.0 as well as 3.0, Model Exchange and Co-Simulation, with the same numbers; a plant
that reaches a limit of the model's range stops with a PlantError naming it."""

from __future__ import annotations

import json

import pytest

from tcp_muscle.cli import main
from tcp_muscle.runtime.plant import FMUPlant, PlantError
from tests.fixtures.fmu_builds import built

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fmus():
    return {v: built("native", f"N{v}.fmu", fmi_version=v) for v in (3, 2)}


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
def test_plant_runs_fmi2_as_fmi3(fmus, interface):
    rows = {}
    for v in (3, 2):
        with FMUPlant(fmus[v], interface=interface, outputs=("length", "T"),
                      start={"F_load": 0.981}) as plant:
            plant.set_inputs(P_heat=2.0)
            ys = [plant.step(0.5) for _ in range(40)]
            s = plant.get_state()
            after = plant.step(1.0)
            plant.set_state(s)
            again = plant.step(1.0)
            rows[v] = [(y["length"], y["T"]) for y in ys] + [(after["T"], again["T"])]
    assert rows[2][-1][0] == rows[2][-1][1]   # the state restored (serialized in FMI 2.0)
    for a, b in zip(rows[3], rows[2], strict=True):
        for x, y in zip(a, b, strict=True):
            assert abs(x - y) <= 1e-9 * abs(x), (interface, a, b)
    assert rows[2][-2][1] > 305.0


def test_plant_stops_at_the_range_limit_with_its_name(fmus):
    with FMUPlant(fmus[2], interface="ModelExchange", outputs=("length",),
                  start={"F_load": 0.981}) as plant:
        plant.set_inputs(P_heat=20.0)
        with pytest.raises(PlantError) as e:
            for _ in range(200):
                plant.step(0.05)
    assert e.value.limit == "overload" and "strain_limit" in str(e.value)
    assert 2.0 < e.value.time < 3.5


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
def test_cli_step_with_fmi2_equals_fmi3(fmus, interface, tmp_path, capsys):
    out = {}
    for v in (3, 2):
        rc = main(["step", "--power", "1.5", "--load", "0.981", "--duration", "20",
                   "--cooldown", "10", "--dt", "0.2", "--out", str(tmp_path / str(v)),
                   "--fmu", str(fmus[v]), "--interface", interface])
        assert rc == 0
        out[v] = json.loads(capsys.readouterr().out)
    r3, r2 = out[3]["responses"][0], out[2]["responses"][0]
    for key in ("steady_state_contraction", "steady_state_contraction_change"):
        assert abs(r3[key] - r2[key]) <= 1e-9 * abs(r3[key]), (key, r3[key], r2[key])


def test_cli_track_with_fmi2(fmus, tmp_path, capsys):
    summaries = {}
    for v in (3, 2):
        rc = main(["track", "--controller", "pid", "--scenario", "step", "--duration", "10",
                   "--fmu", str(fmus[v]), "--out", str(tmp_path / str(v))])
        assert rc == 0
        capsys.readouterr()
        summaries[v] = json.loads((tmp_path / str(v) / "summary.json").read_text())
    assert summaries[2]["rmse"] == pytest.approx(summaries[3]["rmse"], rel=1e-9)
    assert summaries[2]["limit_violations"] == summaries[3]["limit_violations"]


_AFTER_A_PLANT = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from tcp_muscle.runtime.plant import FMUPlant
path = sys.argv[1]
for interface in ("ModelExchange", "CoSimulation"):
    with FMUPlant(path, interface=interface) as p:
        p.set_inputs(P_heat=1.0)
        p.step(0.5)
    del p
gc.collect()
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                modelIdentifier=md.coSimulation.modelIdentifier)
fmu.instantiate(loggingOn=True)   # fmpy's default callbacks: its varargs logger proxy
vr = next(v.valueReference for v in md.modelVariables if v.name == "P_heat")
try:
    fmu.setReal([vr], [float("nan")])   # refused, and the FMU logs why
except Exception as e:
    print("refused", type(e).__name__)
"""


def test_a_closed_fmi2_plant_leaves_fmpys_logger_usable(fmus, tmp_path):
    # fmpy points its one process-wide FMI 2.0 logger proxy at the logger of the last
    # instance given one; a plant's logger that went through it would be freed with the plant
    # and the next default-callback FMU that logs would crash the process
    import subprocess
    import sys

    script = tmp_path / "after_plant.py"
    script.write_text(_AFTER_A_PLANT, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script), str(fmus[2])], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "refused FMICallException" in r.stdout
    assert "P_heat = nan is not finite" in r.stdout   # fmpy's default logger printed it
