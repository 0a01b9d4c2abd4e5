"""The plant driver (tcp_muscle/runtime/plant.py) against the Python-backed FMU and the native
one (the fixture FMU)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcp_muscle.model import coil_equilibrium, presets, thermal
from tcp_muscle.runtime.plant import FMUPlant, PlantClosedError, PlantState, run_open_loop
from tests.fixtures import runtime_support as rs

P = presets.paper_3x3()
START = {"T": 298.15, "T_amb": 298.15, "F_load": 0.981, "P_heat": 0.0}
# input changes on and between samples, in every input
SCHEDULE = [(0.0, {"P_heat": 2.5}), (7.35, {"P_heat": 0.5}),
            (15.0, {"P_heat": 4.0, "F_load": 1.5}), (22.0, {"T_amb": 303.15}),
            (28.0, {"P_heat": 0.0})]


@pytest.fixture(scope="module")
def real(tcp_fmu):
    return tcp_fmu


@pytest.fixture(scope="module")
def fixture_fmu():
    return rs.fixture_fmu()


@pytest.fixture(scope="module")
def reference():
    return rs.reference_trajectory(P, SCHEDULE, 40.0, 0.1, START)


# ---------------------------------------------------------------------------------------------
# trajectories
# ---------------------------------------------------------------------------------------------


def test_model_exchange_matches_independent_integration(real, reference):
    ts, T, c, L = reference
    with FMUPlant(real, start=START) as plant:
        r = run_open_loop(plant, SCHEDULE, 40.0, 0.1)
    np.testing.assert_allclose(r["time"], ts, rtol=0, atol=1e-12)
    assert np.max(np.abs(r["T"] - T)) < 1e-4
    assert np.max(np.abs(r["contraction"] - c)) < 1e-6
    assert np.max(np.abs(r["length"] - L)) < 1e-7
    # the trajectory is not trivial: it heats by > 90 K and the load step shows in the length
    assert T.max() - T.min() > 90
    # sample-and-hold: the recorded inputs are the schedule's
    assert r["P_heat"][0] == 2.5 and r["P_heat"][73] == 2.5 and r["P_heat"][74] == 0.5
    assert r["F_load"][149] == 0.981 and r["F_load"][150] == 1.5


def test_cosimulation_agrees_with_model_exchange(real, reference):
    ts, T, c, _ = reference
    with FMUPlant(real, start=START, interface="CoSimulation") as cs, \
            FMUPlant(real, start=START) as me:
        a = run_open_loop(cs, SCHEDULE, 40.0, 0.1)
        b = run_open_loop(me, SCHEDULE, 40.0, 0.1)
    assert np.max(np.abs(a["T"] - b["T"])) < 1e-4
    assert np.max(np.abs(a["contraction"] - b["contraction"])) < 1e-6
    assert np.max(np.abs(a["T"] - T)) < 1e-4


def test_parameters_reach_the_fmu(real):
    """A changed parameter (convection) changes the dynamics as the library model predicts."""
    p = P.replace(h_conv=50.0)
    sched = [(0.0, {"P_heat": 2.0})]
    ref = rs.reference_trajectory(p, sched, 10.0, 0.5, START)
    with FMUPlant(real, parameters={"h_conv": 50.0}, start=START) as plant:
        r = run_open_loop(plant, sched, 10.0, 0.5)
    assert np.max(np.abs(r["T"] - ref[1])) < 1e-4
    base = rs.reference_trajectory(P, sched, 10.0, 0.5, START)
    assert np.max(np.abs(base[1] - ref[1])) > 1.0


def test_fixture_model_exchange_is_exact_first_order(fixture_fmu):
    """The linear ODE of the paper preset's thermal law has a closed form: the CVode loop
    reproduces it (also with an input change between samples) and the algebraic output follows
    the state (the library's coil equilibrium at each sampled T)."""
    tau = thermal.time_constant(P)
    rise = thermal.steady_temperature(P, 0.3, 298.15) - 298.15   # K at 0.3 W
    with FMUPlant(fixture_fmu, start={"T_amb": 298.15, "T": 298.15, "F_load": 0.981}) as plant:
        r = run_open_loop(plant, [(0.0, {"P_heat": 0.3}), (3.05, {"P_heat": 0.0})], 6.0, 0.1)
    t = r["time"]
    T1 = 298.15 + rise * (1 - math.exp(-3.05 / tau))
    exact = np.where(t <= 3.05, 298.15 + rise * (1 - np.exp(-t / tau)),
                     298.15 + (T1 - 298.15) * np.exp(-(t - 3.05) / tau))
    assert np.max(np.abs(r["T"] - exact)) < 1e-4
    lib = [coil_equilibrium(P, float(T), 0.981).contraction for T in r["T"][::10]]
    np.testing.assert_allclose(r["contraction"][::10], lib, rtol=1e-9)


def test_without_the_reset_the_integration_is_worse(fixture_fmu):
    """The reset after an input change is what keeps the error small (fmu-notes.md)."""
    sched = [(0.0, {"P_heat": 0.3})] + [(0.1 * i, {"P_heat": 0.3 * (i % 2)})
                                         for i in range(1, 60)]
    errs = []
    for reset in (True, False):
        with FMUPlant(fixture_fmu, start={"T_amb": 298.15, "T": 298.15}) as plant:
            if not reset:
                orig = plant.set_inputs

                def no_reset(_orig=orig, _plant=plant, **kw):
                    _orig(**kw)
                    _plant._needs_reset = False

                plant.set_inputs = no_reset
            try:
                r = run_open_loop(plant, sched, 6.0, 0.1)
            except RuntimeError:  # CVode may fail outright without the reset
                errs.append(math.inf)
                continue
        # exact: piecewise exponential
        T, out = 298.15, [298.15]
        for i in range(60):
            P_i = 0.3 if i == 0 else 0.3 * (i % 2)
            Teq = thermal.steady_temperature(P, P_i, 298.15)
            T = Teq + (T - Teq) * math.exp(-0.1 / thermal.time_constant(P))
            out.append(T)
        errs.append(float(np.max(np.abs(r["T"] - np.array(out)))))
    assert errs[0] < 1e-4
    assert errs[1] > 10 * errs[0]


# ---------------------------------------------------------------------------------------------
# state save / restore
# ---------------------------------------------------------------------------------------------


def _continue(plant, steps=30):
    out = []
    for i in range(steps):
        if i % 7 == 0:
            plant.set_inputs(P_heat=0.5 + 0.1 * i)
        out.append(plant.step(0.1))
    return out


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
def test_state_restore_reproduces_trajectory_exactly(real, interface):
    with FMUPlant(real, start=START, interface=interface, noise={"length": 1e-5}) as plant:
        plant.set_inputs(P_heat=3.0)
        for _ in range(25):
            plant.step(0.1)
        s = plant.get_state()
        assert isinstance(s, PlantState) and s.time == pytest.approx(2.5)
        first = _continue(plant)
        assert plant.time == pytest.approx(5.5)
        plant.set_state(s)
        assert plant.time == s.time and plant.inputs == s.inputs
        second = _continue(plant)
        plant.set_state(s)  # a state can be restored repeatedly
        third = _continue(plant)
    assert first == second == third  # bitwise, noise included
    assert first[0]["T"] > 310


def test_state_restore_on_fixture_and_bad_state(fixture_fmu):
    with FMUPlant(fixture_fmu, interface="ModelExchange") as plant:
        plant.set_inputs(P_heat=0.2)
        plant.step(1.0)
        s = plant.get_state()
        a = [plant.step(0.5)["T"] for _ in range(4)]
        plant.set_state(s)
        b = [plant.step(0.5)["T"] for _ in range(4)]
        assert a == b
        with pytest.raises(ValueError, match="PlantState"):
            plant.set_state({"time": 0.0})


# ---------------------------------------------------------------------------------------------
# measurements and noise
# ---------------------------------------------------------------------------------------------


def test_noise_on_measurements_only(real):
    sd = {"length": 2e-5, "T": 0.2}
    with FMUPlant(real, start=START, noise=sd, seed=3) as noisy, \
            FMUPlant(real, start=START) as clean, \
            FMUPlant(real, start=START, noise=sd, seed=3) as again:
        rows = []
        for k in range(200):
            for pl in (noisy, clean, again):
                pl.set_inputs(P_heat=1.0 if k < 100 else 0.0)
            m, c, a = noisy.step(0.1), clean.step(0.1), again.step(0.1)
            assert m == a  # same seed, same noise
            # the state is not perturbed: the noise-free truth of the noisy plant is the clean one
            assert noisy.read("T", "contraction") == clean.read("T", "contraction")
            rows.append((m["length"] - c["length"], m["T"] - c["T"],
                         m["contraction"] - c["contraction"]))
    d = np.array(rows)
    assert np.std(d[:, 0]) == pytest.approx(2e-5, rel=0.2)
    assert np.std(d[:, 1]) == pytest.approx(0.2, rel=0.2)
    assert np.all(d[:, 2] == 0.0)  # contraction carries no noise


def test_measurement_keys_and_initial_state(real):
    with FMUPlant(real, start=START, outputs=("contraction", "heat_loss")) as plant:
        m0 = plant.measure()
        assert list(m0) == ["time", "contraction", "heat_loss"]
        s = coil_equilibrium(P, 298.15, 0.981)
        assert m0["contraction"] == pytest.approx(s.contraction, abs=1e-9)
        assert plant.time == 0.0 and plant.output_names == ("contraction", "heat_loss")
        assert set(plant.input_names) == {"P_heat", "F_load", "T_amb"}
        plant.set_inputs(P_heat=1.0)
        m = plant.step(2.0)
        assert m["time"] == 2.0
        T = plant.read("T")["T"]
        assert m["heat_loss"] == pytest.approx(thermal.heat_loss(P, T, 298.15), rel=1e-9)


# ---------------------------------------------------------------------------------------------
# misuse
# ---------------------------------------------------------------------------------------------


def test_misuse_raises_clear_errors(fixture_fmu, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        FMUPlant(tmp_path / "nope.fmu")
    with pytest.raises(ValueError, match="interface"):
        FMUPlant(fixture_fmu, interface="Scheduled")
    with pytest.raises(ValueError, match="not a variable"):
        FMUPlant(fixture_fmu, outputs=("lenght",))
    with pytest.raises(ValueError, match="not a variable"):
        FMUPlant(fixture_fmu, parameters={"no_such": 1.0})
    with pytest.raises(ValueError, match="not a parameter"):
        FMUPlant(fixture_fmu, parameters={"P_heat": 1.0})
    with pytest.raises(ValueError, match="settable"):
        FMUPlant(fixture_fmu, start={"contraction": 0.1})
    with pytest.raises(ValueError, match="not a measured output"):
        FMUPlant(fixture_fmu, noise={"heat_loss": 0.1})
    with pytest.raises(ValueError, match="standard deviation"):
        FMUPlant(fixture_fmu, noise={"T": -1.0})
    with pytest.raises(ValueError, match="finite"):
        FMUPlant(fixture_fmu, start={"T": float("nan")})

    plant = FMUPlant(fixture_fmu)
    with pytest.raises(ValueError, match="unknown input"):
        plant.set_inputs(P_heat=1.0, power=2.0)
    assert plant.inputs["P_heat"] == 0.0  # nothing set on error
    with pytest.raises(ValueError, match="finite"):
        plant.set_inputs(P_heat=float("inf"))
    with pytest.raises(ValueError, match="positive"):
        plant.step(0.0)
    with pytest.raises(ValueError, match="backwards"):
        plant.step(-0.1)
    with pytest.raises(ValueError, match="finite"):
        plant.step(float("nan"))
    plant.step(1.0)
    with pytest.raises(ValueError, match="backwards"):
        plant.step_to(0.5)
    with pytest.raises(ValueError, match="not a variable"):
        plant.read("nope")
    plant.close()
    plant.close()  # idempotent
    assert plant.closed
    with pytest.raises(PlantClosedError, match="closed"):
        plant.set_inputs(P_heat=1.0)
    with pytest.raises(PlantClosedError, match="closed"):
        plant.step(0.1)
    with pytest.raises(PlantClosedError):
        plant.get_state()


def test_run_open_loop_argument_errors(fixture_fmu):
    with FMUPlant(fixture_fmu) as plant:
        with pytest.raises(ValueError, match="whole number"):
            run_open_loop(plant, [], 1.05, 0.1 + 1e-3)
        with pytest.raises(ValueError, match="outside"):
            run_open_loop(plant, [(2.0, {"P_heat": 1.0})], 1.0, 0.1)
        with pytest.raises(ValueError, match="order"):
            run_open_loop(plant, [(0.5, {"P_heat": 1.0}), (0.2, {"P_heat": 0.0})], 1.0, 0.1)
        with pytest.raises(ValueError, match="unknown input"):
            run_open_loop(plant, [(0.0, {"Q": 1.0})], 1.0, 0.1)
        with pytest.raises(ValueError, match="positive"):
            run_open_loop(plant, [], 1.0, 0.0)
        # relative schedule: a second run continues from the plant's time
        run_open_loop(plant, [(0.0, {"P_heat": 0.1})], 1.0, 0.1)
        r = run_open_loop(plant, [(0.5, {"P_heat": 0.0})], 1.0, 0.1)
        assert r["time"][0] == pytest.approx(1.0) and r["time"][-1] == pytest.approx(2.0)
        assert r["P_heat"][4] == 0.1 and r["P_heat"][5] == 0.0


def test_declared_ranges_and_failed_initialisation(real):
    with FMUPlant(real, start=START) as plant:
        with pytest.raises(ValueError, match="declared range"):
            plant.set_inputs(P_heat=-0.5)  # P_heat has min = 0
        with pytest.raises(ValueError, match="declared range"):
            plant.set_inputs(T_amb=500.0)
        assert plant.inputs["P_heat"] == 0.0
    with pytest.raises(ValueError, match="declared range"):
        FMUPlant(real, start={**START, "T": 100.0})
    with pytest.raises(ValueError, match="declared range"):
        FMUPlant(real, parameters={"h_conv": -1.0}, start=START)
    # the open end of the library's (0, 1e5) is outside the declared (closed) range
    with pytest.raises(ValueError, match="declared range"):
        FMUPlant(real, parameters={"h_conv": 0.0}, start=START)
    # inside every declared range but invalid for the model as a whole (a degenerate rope
    # section): the FMU refuses at initialisation
    with pytest.raises(RuntimeError, match="failed to initialise"):
        FMUPlant(real, parameters={"filament_radius": 1e-300}, start=START)
