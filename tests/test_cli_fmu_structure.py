"""``step --fmu`` and ``track --fmu --bound`` compare a native FMU (which carries no full
parameter set) with the ``--preset``/``--params`` model: an FMU of another thermal structure
(two nodes against one) is refused in one line naming both and the fix; the FMU's own
parameters (``--params``) are accepted."""

from __future__ import annotations

import json

import pytest

from tcp_muscle.cli import main
from tcp_muscle.model import presets
from tcp_muscle.runtime.fmu_file import fmu_kind, fmu_params

TWO = presets.paper_3x3(thermal_nodes="two", core_fraction=0.4, internal_conductance=0.6)


@pytest.fixture(scope="module")
def two_node_fmu():
    from tests.fixtures.fmu_builds import built

    fmu = built("native", "TCPMuscle.fmu", TWO, fmi_version=3)
    assert fmu_params(fmu) is None and fmu_kind(fmu)["thermal_nodes"] == 2
    return fmu


def one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("command", [["step", "--power", "1", "--load", "1"],
                                     ["track", "--bound"]])
def test_another_thermal_structure_is_refused(capsys, tmp_path, two_node_fmu, command):
    out = tmp_path / "o"
    err = one_line_error(capsys, [*command, "--fmu", str(two_node_fmu), "--out", str(out)])
    assert "a two-node thermal FMU that carries no full parameter set" in err
    assert "the preset paper_3x3, which has one node(s)" in err
    assert "--params P.json" in err
    assert not out.exists()   # refused before anything ran


def test_the_fmus_own_parameters_are_compared_with(capsys, tmp_path, two_node_fmu):
    params = tmp_path / "two.json"
    params.write_text(TWO.to_json(), encoding="utf-8")
    out = tmp_path / "step"
    assert main(["step", "--power", "1", "--load", "1", "--duration", "5", "--cooldown", "1",
                 "--fmu", str(two_node_fmu), "--params", str(params), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert str(params) in s["params"]
