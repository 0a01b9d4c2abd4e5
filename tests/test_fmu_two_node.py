"""The two-state FMU (``thermal_nodes = "two"``): states T (core) and T_surface in both cores
and both FMI versions, against the closed form of the linear 2x2 system (steady state, time
constants, the exact step response), and the energy balance of the natural heat loss with the
voltage drive.

Each FMU run happens in its own process (tests/fixtures/fmu_probe.py, forked from a warm
parent: tests/fixtures/fork_server.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from tcp_muscle.model import presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_module

P = presets.paper_3x3(thermal_nodes="two", core_fraction=0.4, internal_conductance=0.6)
KINDS = [("native", 3), ("native", 2), ("python", 3), ("python", 2)]
TA = 298.15


def _closed_form():
    """C_c, C_s, G_i, G_s and the system matrix A of the linear two-node model, written out
    here: C_c dT_c/dt = P - G_i (T_c - T_s), C_s dT_s/dt = G_i (T_c - T_s) - G_s (T_s - T_a)."""
    C = thermal.heat_capacity(P)
    Cc, Cs = P.core_fraction * C, (1.0 - P.core_fraction) * C
    Gi, Gs = P.internal_conductance, P.h_conv * thermal.surface_area(P)
    A = np.array([[-Gi / Cc, Gi / Cc], [Gi / Cs, -(Gi + Gs) / Cs]])
    return Cc, Cs, Gi, Gs, A


def _build(core, version, path, p=P, drive="power"):
    return built(core, path.name, p, fmi_version=version, drive=drive)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[tuple[str, int], Path]:
    d = tmp_path_factory.mktemp("two")
    return {(c, v): _build(c, v, d / f"{c}{v}" / "M.fmu") for c, v in KINDS}


def _probe(mode: str, fmu: Path, args: dict):
    # in its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_module("tests.fixtures.fmu_probe", mode, str(fmu), json.dumps(args),
                   timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.splitlines()[-1])


def test_the_two_node_table_has_two_states():
    from tcp_muscle.fmu_build.variables import variable_table

    names = [r["name"] for r in variable_table(P)]
    assert {"T", "T_surface", "der(T)", "der(T_surface)"} <= set(names)
    assert names.index("der(T_surface)") == names.index("T_surface") + 1


@pytest.mark.slow
def test_model_description_declares_two_states(fmus):
    from fmpy import read_model_description

    for key, fmu in fmus.items():
        md = read_model_description(str(fmu))
        assert md.numberOfContinuousStates == 2, key
        assert md.numberOfEventIndicators == 3, key
        ders = {v.name: v.derivative.name for v in md.modelVariables if v.derivative}
        assert ders == {"der(T)": "T", "der(T_surface)": "T_surface"}, key


@pytest.mark.slow
@pytest.mark.parametrize("core,version", KINDS)
def test_jacobian_and_time_constants_are_the_closed_form(fmus, core, version):
    """d(der(T), der(T_surface))/d(T, T_surface) from the FMU is the closed-form A, its
    eigenvalues the two time constants of model.thermal, and the derivatives at a point are
    A (x - x_a) + b P."""
    Cc, _, _, _, A = _closed_form()
    x = np.array([340.0, 320.0])
    rows = _probe("points", fmus[(core, version)], dict(
        points=[dict(state={"T": x[0], "T_surface": x[1]},
                     inputs={"P_heat": 1.5, "T_amb": TA, "F_load": 0.981})],
        outputs=["T_surface", "heat_loss"], unknowns=["der(T)", "der(T_surface)"],
        knowns=["T", "T_surface", "P_heat"]))
    r = rows[0]
    J = np.array([r["cols"]["T"], r["cols"]["T_surface"]]).T
    np.testing.assert_allclose(J, A, rtol=1e-12)
    np.testing.assert_allclose(r["cols"]["P_heat"], [1.0 / Cc, 0.0], rtol=1e-12, atol=1e-18)
    want = A @ (x - TA) + np.array([1.5 / Cc, 0.0])
    np.testing.assert_allclose(r["der"], want, rtol=1e-12)
    taus = sorted(-1.0 / np.linalg.eigvals(J), reverse=True)
    np.testing.assert_allclose(taus, thermal.time_constants(P), rtol=1e-10)
    assert r["out"]["T_surface"] == x[1]


@pytest.mark.slow
@pytest.mark.parametrize("core,version", KINDS)
def test_step_response_is_the_exact_linear_solution(fmus, core, version):
    """Co-Simulation, 1.0 W for 400 s then 0 for 100 s in 2 s steps: (T, T_surface) at every
    step equal the matrix exponential of the closed form to 1e-9 K, and after 400 s heating the
    steady state T_a + P/G_s + P/G_i, T_a + P/G_s to 1e-6 K."""
    Cc, _, Gi, Gs, A = _closed_form()
    h, n_on, n_off = 2.0, 200, 50
    inputs = [{"P_heat": 1.0, "T_amb": TA}] * n_on + [{"P_heat": 0.0, "T_amb": TA}] * n_off
    rows = _probe("steps", fmus[(core, version)], dict(h=h, inputs=inputs,
                                                        outputs=["T", "T_surface"]))
    x, E = np.array([TA, TA]), expm(A * h)
    for k, row in enumerate(rows):
        Pw = inputs[k]["P_heat"]
        x_inf = np.array([TA + Pw / Gs + Pw / Gi, TA + Pw / Gs])
        x = x_inf + E @ (x - x_inf)
        np.testing.assert_allclose([row["T"], row["T_surface"]], x, rtol=0, atol=1e-9,
                                   err_msg=f"step {k}")
        if k == n_on - 1:
            np.testing.assert_allclose([row["T"], row["T_surface"]], x_inf, rtol=0, atol=1e-6)
    assert rows[n_on - 1]["T"] - rows[n_on - 1]["T_surface"] == pytest.approx(1.0 / Gi,
                                                                              rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
def test_energy_balance_natural_two_nodes_voltage(tmp_path, core):
    """Natural heat loss, two nodes, voltage drive, Co-Simulation 3 V for 40 s in 0.05 s
    steps: the integral of P_heat equals C_c dT_c + C_s dT_s plus the integral of heat_loss
    (Simpson's rule, to 1e-6 of the heat input)."""
    from scipy.integrate import simpson

    p = P.replace(heat_loss_model="natural")
    fmu = _build(core, 3, tmp_path / "M.fmu", p, "voltage")
    h, n = 0.05, 800
    rows = _probe("steps", fmu, dict(h=h, inputs=[{"V": 3.0}] * n,
                                     outputs=["T", "T_surface", "P_heat", "heat_loss"]))
    first = _probe("points", fmu, dict(points=[dict(
        state={"T": p.T_ref, "T_surface": p.T_ref}, inputs={"V": 3.0, "T_amb": p.T_ref,
                                                            "F_load": 0.981})],
        outputs=["P_heat", "heat_loss"]))[0]["out"]
    C = thermal.heat_capacity(p)
    Cc, Cs = p.core_fraction * C, (1.0 - p.core_fraction) * C
    t = h * np.arange(n + 1)
    Pw = np.array([first["P_heat"]] + [r["P_heat"] for r in rows])
    q = np.array([first["heat_loss"]] + [r["heat_loss"] for r in rows])
    stored = Cc * (rows[-1]["T"] - p.T_ref) + Cs * (rows[-1]["T_surface"] - p.T_ref)
    assert rows[-1]["T"] - p.T_ref > 15.0
    assert simpson(Pw, x=t) == pytest.approx(stored + simpson(q, x=t), rel=1e-6)


@pytest.mark.slow
def test_cores_and_fmi_versions_agree(fmus):
    pts = [dict(state={"T": T, "T_surface": Ts}, inputs={"P_heat": Pw, "T_amb": TA,
                                                         "F_load": 0.981})
           for T, Ts, Pw in ((300.0, 299.0, 0.0), (360.0, 350.0, 2.0), (410.0, 380.0, 4.0))]
    args = dict(points=pts, outputs=["heat_loss", "length", "T_surface"],
                unknowns=["der(T)", "der(T_surface)", "heat_loss"], knowns=["T", "T_surface"])
    runs = {k: _probe("points", f, args) for k, f in fmus.items()}
    base = runs[("native", 3)]
    for k, rows in runs.items():
        for row, b in zip(rows, base, strict=True):
            np.testing.assert_allclose(row["der"], b["der"], rtol=1e-9, err_msg=str(k))
            for n in args["outputs"]:
                assert row["out"][n] == pytest.approx(b["out"][n], rel=1e-9), (k, n)
            for kn in args["knowns"]:
                np.testing.assert_allclose(row["cols"][kn], b["cols"][kn], rtol=1e-9,
                                           atol=1e-15, err_msg=f"{k} d/d{kn}")
