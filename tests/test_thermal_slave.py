"""The trivial one-state thermal FMU of the benchmarks (the test plant of tests/test_plant.py is
the same slave with linear outputs): its temperature follows the closed form of the linear ODE,
outputs not asked for keep their start value, and its arguments are checked."""

from __future__ import annotations

import math

import pytest
from fmpy import simulate_fmu

from tcp_muscle.benchmarks.thermal_slave import build_thermal_fmu

C, G, P, T0 = 2.0, 0.5, 3.0, 300.0          # J/K, W/K, W, K

ROWS = [
    dict(name="time", causality="independent", variability="continuous", start=None),
    dict(name="P_heat", causality="input", variability="continuous", start=P),
    dict(name="T_amb", causality="input", variability="continuous", start=T0),
    dict(name="T", causality="local", variability="continuous", start=T0),
    dict(name="der(T)", causality="local", variability="continuous", start=None),
    dict(name="length", causality="output", variability="continuous", start=0.1),
]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    rows = [dict(r, fmi_type="Float64") for r in ROWS]
    return build_thermal_fmu(tmp_path_factory.mktemp("thermal"), rows, dict(C=C, G=G),
                             patched_binary=False)


@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_temperature_is_the_closed_form_and_other_outputs_constant(fmu, fmi_type):
    res = simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=10.0, output_interval=1.0,
                       output=["T", "length"], relative_tolerance=1e-10)
    for t, T, L in zip(res["time"], res["T"], res["length"], strict=True):
        exact = T0 + P / G * (1.0 - math.exp(-G * t / C))      # T(t) of C dT/dt = P - G (T - T0)
        assert T == pytest.approx(exact, rel=1e-7)
        assert L == 0.1


def test_unknown_output_is_refused(tmp_path):
    with pytest.raises(ValueError, match="outputs \\['force'\\] are unknown"):
        build_thermal_fmu(tmp_path, [], dict(C=C, G=G), outputs=("force",))
