"""The electrical drives of the FMU (input V or I instead of P_heat): both cores and both FMI
versions against the power-driven FMU at P = V^2 / R and P = I^2 R, against each other, the
energy balance of a heating run, directional derivatives against finite differences, and the
validation of R_ref and alpha_R at fmi3Set*.

Each FMU run happens in its own process (tests/fixtures/fmu_probe.py, forked from a warm
parent: tests/fixtures/fork_server.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.model import presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_module

#: a resistance that also depends on the contraction (the coupling through the mechanics)
P = presets.paper_3x3(R_contraction=-0.4)
KINDS = [("native", 3), ("native", 2), ("python", 3), ("python", 2)]
OUT_V = ["R", "I", "P_heat", "heat_loss", "contraction", "length", "T"]
OUT_I = ["R", "V", "P_heat", "heat_loss", "contraction", "length", "T"]
POINTS = [(330.0, 2.0, 298.15, 0.981), (300.0, 0.0, 298.15, 0.5), (395.0, 4.5, 305.0, 1.5)]


def _build(core: str, version: int, drive: str, path: Path, p=P) -> Path:
    return built(core, path.name, p, fmi_version=version, drive=drive)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[tuple[str, int, str], Path]:
    d = tmp_path_factory.mktemp("drive")
    out = {}
    for core, v in KINDS:
        out[(core, v, "voltage")] = _build(core, v, "voltage", d / f"{core}{v}v" / "M.fmu")
    for core in ("native", "python"):
        out[(core, 3, "current")] = _build(core, 3, "current", d / f"{core}3i" / "M.fmu")
        out[(core, 3, "power")] = _build(core, 3, "power", d / f"{core}3p" / "M.fmu")
    return out


def _probe(mode: str, fmu: Path, args: dict):
    # in its own process, forked from a warm parent (tests/fixtures/fork_server.py)
    r = run_module("tests.fixtures.fmu_probe", mode, str(fmu), json.dumps(args),
                   timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.splitlines()[-1])


def _points(heat: str, pts=POINTS) -> list[dict]:
    return [dict(state={"T": T}, inputs={heat: u, "T_amb": Ta, "F_load": F})
            for T, u, Ta, F in pts]


def _resistance(T: float, c: float) -> float:
    """R = R_ref (1 + alpha_R (T - T_ref)) (1 + R_contraction c), written out here."""
    return P.R_ref * (1.0 + P.alpha_R * (T - P.T_ref)) * (1.0 + P.R_contraction * c)


KNOWNS = ["T", "V", "T_amb", "F_load"]
UNKNOWNS = ["der(T)", "R", "I", "P_heat", "heat_loss"]


@pytest.fixture(scope="module")
def voltage_points(fmus) -> dict[tuple[str, int], list[dict]]:
    """Each voltage build's outputs, derivatives and directional derivatives at
    :data:`POINTS` (one probe a build, read by the two tests below: the probe reads the
    outputs and der(T) before the directional derivatives)."""
    args = dict(points=_points("V"), outputs=OUT_V, unknowns=UNKNOWNS, knowns=KNOWNS)
    return {k: _probe("points", fmus[(*k, "voltage")], args) for k in KINDS}


@pytest.mark.slow
@pytest.mark.parametrize("core,version", KINDS)
def test_voltage_drive_is_the_power_drive_at_V2_over_R(fmus, voltage_points, core, version):
    """The voltage-driven FMU's R, I and P_heat are the closed forms at its T and contraction,
    and its der(T) is the power-driven FMU's at P = V^2 / R (1e-12 relative)."""
    rows = voltage_points[(core, version)]
    powers = []
    for (T, V, _, _), row in zip(POINTS, rows, strict=True):
        o = row["out"]
        R = _resistance(T, o["contraction"])
        assert o["R"] == pytest.approx(R, rel=1e-13)
        assert o["I"] == pytest.approx(V / R, rel=1e-13, abs=1e-300)
        assert o["P_heat"] == pytest.approx(V * V / R, rel=1e-13, abs=1e-300)
        powers.append(V * V / R)
    ref = _probe("points", fmus[("native" if core == "native" else "python", 3, "power")],
                 dict(points=_points("P_heat", [(T, Pw, Ta, F) for (T, _, Ta, F), Pw
                                                in zip(POINTS, powers, strict=True)]),
                      outputs=["heat_loss", "length"]))
    for row, r0 in zip(rows, ref, strict=True):
        assert row["der"][0] == pytest.approx(r0["der"][0], rel=1e-12, abs=1e-15)
        assert row["out"]["heat_loss"] == r0["out"]["heat_loss"]
        assert row["out"]["length"] == pytest.approx(r0["out"]["length"], rel=1e-12)
    assert any(r["out"]["contraction"] != 0.0 for r in rows)   # the coupling is exercised


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
def test_current_drive_is_the_power_drive_at_I2_R(fmus, core):
    pts = [(T, u / 4.0, Ta, F) for T, u, Ta, F in POINTS]
    rows = _probe("points", fmus[(core, 3, "current")], dict(points=_points("I", pts),
                                                            outputs=OUT_I))
    powers = []
    for (T, current, _, _), row in zip(pts, rows, strict=True):
        o = row["out"]
        R = _resistance(T, o["contraction"])
        assert o["R"] == pytest.approx(R, rel=1e-13)
        assert o["V"] == pytest.approx(current * R, rel=1e-13, abs=1e-300)
        assert o["P_heat"] == pytest.approx(current * current * R, rel=1e-13, abs=1e-300)
        powers.append(current * current * R)
    ref = _probe("points", fmus[(core, 3, "power")],
                 dict(points=_points("P_heat", [(T, Pw, Ta, F) for (T, _, Ta, F), Pw
                                                in zip(pts, powers, strict=True)]),
                      outputs=["heat_loss"]))
    for row, r0 in zip(rows, ref, strict=True):
        assert row["der"][0] == pytest.approx(r0["der"][0], rel=1e-12, abs=1e-15)


@pytest.mark.slow
def test_cores_and_fmi_versions_agree(voltage_points):
    """Outputs, derivatives and directional derivatives of the voltage drive: the four builds
    agree to 1e-9 (relative)."""
    runs = voltage_points
    base = runs[("native", 3)]
    for k, rows in runs.items():
        for row, b in zip(rows, base, strict=True):
            np.testing.assert_allclose(row["der"], b["der"], rtol=1e-9, atol=1e-15, err_msg=k)
            for n in OUT_V:
                assert row["out"][n] == pytest.approx(b["out"][n], rel=1e-9, abs=1e-15), (k, n)
            for kn in KNOWNS:
                np.testing.assert_allclose(row["cols"][kn], b["cols"][kn], rtol=1e-6,
                                           atol=1e-12, err_msg=f"{k} d/d{kn}")


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
def test_directional_derivatives_match_finite_differences(fmus, core):
    """d(der(T), R, I, P_heat, heat_loss)/d(T, V, T_amb, F_load) of the voltage drive (with the
    contraction term: R depends on F_load and T through the equilibrium) against central
    differences of the FMU's own values."""
    fmu = fmus[(core, 3, "voltage")]
    T, V, Ta, F = 360.0, 3.0, 300.0, 1.2
    base = dict(T=T, V=V, T_amb=Ta, F_load=F)
    rows = _probe("points", fmu, dict(points=_points("V", [(T, V, Ta, F)]), outputs=UNKNOWNS[1:],
                                      unknowns=UNKNOWNS, knowns=KNOWNS))
    steps = dict(T=1e-3, V=1e-5, T_amb=1e-3, F_load=1e-5)
    pts = []
    for k in KNOWNS:
        for sign in (1.0, -1.0):
            x = dict(base)
            x[k] += sign * steps[k]
            pts.append((x["T"], x["V"], x["T_amb"], x["F_load"]))
    fd_rows = _probe("points", fmu, dict(points=_points("V", pts), outputs=UNKNOWNS[1:]))

    def values(r):
        return np.array([r["der"][0]] + [r["out"][n] for n in UNKNOWNS[1:]])

    for i, k in enumerate(KNOWNS):
        fd = (values(fd_rows[2 * i]) - values(fd_rows[2 * i + 1])) / (2 * steps[k])
        np.testing.assert_allclose(rows[0]["cols"][k], fd, rtol=2e-5, atol=1e-9,
                                   err_msg=f"d/d{k}")
    assert abs(rows[0]["cols"]["F_load"][1]) > 0.0      # R depends on the load via c


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
def test_energy_balance_of_a_voltage_run(fmus, core):
    """Co-Simulation, 3 V for 60 s in 0.05 s steps: the integral of P_heat equals the stored
    heat C (T_end - T_0) plus the integral of heat_loss (Simpson's rule on the samples, to
    1e-6 of the heat input)."""
    from scipy.integrate import simpson

    h, n = 0.05, 1200
    rows = _probe("steps", fmus[(core, 3, "voltage")],
                  dict(h=h, inputs=[{"V": 3.0}] * n, outputs=["T", "P_heat", "heat_loss"]))
    first = _probe("points", fmus[(core, 3, "voltage")],
                   dict(points=_points("V", [(P.T_ref, 3.0, P.T_ref, 0.981)]),
                        outputs=["P_heat", "heat_loss"]))[0]["out"]
    T = np.array([P.T_ref] + [r["T"] for r in rows])
    Pw = np.array([first["P_heat"]] + [r["P_heat"] for r in rows])
    q = np.array([first["heat_loss"]] + [r["heat_loss"] for r in rows])
    t = h * np.arange(n + 1)
    heat_in = simpson(Pw, x=t)
    stored = thermal.heat_capacity(P) * (T[-1] - T[0])
    assert T[-1] - T[0] > 20.0
    assert heat_in == pytest.approx(stored + simpson(q, x=t), rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
def test_bad_electrical_parameters_are_refused_with_their_name(fmus, core):
    cases = [("R_ref", -1.0), ("R_ref", 0.0), ("alpha_R", 0.5), ("R_contraction", 1.5)]
    res = _probe("refuse", fmus[(core, 3, "voltage")], dict(cases=cases))
    for r in res:
        assert r["status"] != 0, r
        assert f"'{r['name']}'" in r["log"] and "allowed" in r["log"], r
    ok = _probe("refuse", fmus[(core, 3, "voltage")], dict(cases=[("R_ref", 8.0),
                                                                   ("alpha_R", 4e-3)]))
    assert all(r["status"] == 0 for r in ok), ok


def test_the_drive_sets_the_variables():
    from tcp_muscle.fmu_build.variables import variable_table

    def io(drive):
        rows = variable_table(P, drive=drive)
        return ({r["name"] for r in rows if r["causality"] == "input"},
                {r["name"] for r in rows if r["causality"] == "output"})

    (i_p, o_p), (i_v, o_v), (i_i, o_i) = io("power"), io("voltage"), io("current")
    assert i_p == {"P_heat", "F_load", "T_amb"} and not {"R", "V", "I"} & o_p
    assert i_v == {"V", "F_load", "T_amb"} and {"I", "R", "P_heat"} <= o_v
    assert i_i == {"I", "F_load", "T_amb"} and {"V", "R", "P_heat"} <= o_i
    units = {r["name"]: r["unit"] for r in variable_table(P, drive="voltage")}
    assert (units["V"], units["I"], units["R"], units["P_heat"]) == ("V", "A", "Ohm", "W")


def test_an_unknown_drive_is_refused(tmp_path):
    from tcp_muscle.fmu_build.build import build_fmu
    from tcp_muscle.fmu_build.core_build import build_native_fmu

    for build in (build_fmu, lambda out, drive: build_native_fmu(out, drive=drive)):
        with pytest.raises(ValueError, match=r"drive = 'pwm' is unknown; allowed: 'power'"):
            build(tmp_path / "x.fmu", drive="pwm")
