"""The heater node and the coil's heat-loss options as identification structures: truths of two
thermal nodes heated in the core or on the surface (and read by a core or a surface
thermometer), and of the natural heat loss of the coil's envelope without the helix's view
factor. The truths are integrated here by scipy's LSODA on ``thermal.state_rhs`` of the true
parameter set (identification steps its own exact modal or RK4 recursion), with fixed-seed
noise."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.identification.data import make_run
from tcp_muscle.identification.identify import identify
from tcp_muscle.identification.structures import (
    DECISIVE_BIC,
    STRUCTURES,
    compare,
    structure_of,
    with_heater,
)
from tcp_muscle.model import coil_equilibrium_batch, thermal

from .test_identify_truths import MOVED, START, TRUE

SIGMA_L, SIGMA_T, T_AMB, DT, DURATION = 1e-5, 0.2, 298.15, 0.5, 120.0
#: (load [N], [(switch time [s], power [W])]): at most 1 W, a rise below 80 K for every truth
SCHEDULES = [(0.3, [(5.0, 0.8), (60.0, 0.0)]), (1.0, [(5.0, 1.0), (70.0, 0.3)])]


def runs_of(q, measured=0, seed=3):
    """Noisy runs of ``q``'s thermal ODE (LSODA per constant-power segment) with the
    thermometer on node ``measured`` (0 core, 1 surface); the length of the core temperature."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(DURATION / DT) + 1) * DT
    out = []
    for k, (F, steps) in enumerate(SCHEDULES, start=1):
        edges = sorted({0.0, DURATION, *(s for s, _ in steps)})
        x = [T_AMB] * thermal.n_states(q)
        X = np.empty((len(x), t.size))
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            P = ([w for s, w in steps if 0.5 * (a + b) >= s] or [0.0])[-1]
            m = (t >= a) & (t <= b)
            sol = solve_ivp(lambda tt, y, P=P: thermal.state_rhs(q, list(y), P, T_AMB), (a, b),
                            x, method="LSODA", rtol=1e-11, atol=1e-10, dense_output=True)
            X[:, m], x = sol.sol(t[m]), list(sol.y[:, -1])
        P = np.array([([w for s, w in steps if tt >= s] or [0.0])[-1] for tt in t])
        L = coil_equilibrium_batch(q, X[0], np.full(t.size, F)).length
        out.append(make_run(f"run{k}", t, P, L + rng.normal(0.0, SIGMA_L, t.size),
                            np.full(t.size, F), np.full(t.size, T_AMB),
                            X[measured] + rng.normal(0.0, SIGMA_T, t.size)))
    return out


def two(heater, G_i=0.02, **kw):
    return TRUE.replace(thermal_nodes="two", core_fraction=0.6, internal_conductance=G_i,
                        heater_node=heater, **kw)


def rss(ident):
    r = ident.fit.residuals
    return float(r @ r)


def within(f, name, true, rel):
    v, s = f.value(name), f.stderr(name)
    assert abs(v - true) <= 3 * s and abs(v / true - 1) <= rel, (name, v, true, s)


def test_heater_names():
    assert with_heater("two-linear", "surface") == "two-linear-surface-heater"
    assert with_heater("two-natural-surface-heater", "core") == "two-natural"
    assert with_heater("one-natural", "surface") == "one-natural"
    assert structure_of(two("surface")) == "two-linear-surface-heater"
    assert structure_of(two("core").replace(heat_loss_model="natural")) == "two-natural"
    assert all(STRUCTURES[with_heater(s, "surface")].get("heater_node", "core") == "surface"
               for s in STRUCTURES if s.startswith("two"))
    with pytest.raises(ValueError, match="heater_node = 'wire'"):
        compare([], START, heater_node="wire")


@pytest.mark.slow
@pytest.mark.parametrize("heater", ["core", "surface"])
def test_auto_tells_the_heater_node_where_the_fast_mode_is_resolved(heater):
    # fast mode 1.9 s, four sample steps
    q = two(heater)
    ident = compare(runs_of(q), START, structures=("one-linear", "two-linear"),
                    heater_node="auto")
    sec = ident.extra["structures"]
    rows = {r["structure"]: r for r in sec["table"]}
    assert set(rows) == {"one-linear", "two-linear", "two-linear-surface-heater"}
    chosen = with_heater("two-linear", heater)
    other = with_heater("two-linear", "core" if heater == "surface" else "surface")
    assert sec["chosen"] == chosen and ident.params.heater_node == heater
    assert rows[other]["bic"] - rows[chosen]["bic"] > DECISIVE_BIC
    # what the data fix: the steady conductance and the two time constants
    assert abs(thermal.conductance(ident.params) / thermal.conductance(q) - 1) < 0.005
    slow, fast = thermal.time_constants(ident.params)
    assert abs(slow / thermal.time_constants(q)[0] - 1) < 0.01
    assert abs(fast / thermal.time_constants(q)[1] - 1) < 0.1
    if heater == "surface":
        # read at the core, the surface-heated pair is G_i / det(sC - A): a gain and two time
        # constants, three numbers for the four of C, f, G_i, G_s (the core-heated one has a
        # zero as well, (s C_s + G_i + G_s) / det, a fourth): one combination stays open
        assert any(w.kind == "correlation" and {"specific_heat", "core_fraction"}
                   <= set(w.parameters) for w in ident.warnings)
    else:
        for name in ("specific_heat", "core_fraction", "internal_conductance"):
            within(ident.fit, name, getattr(q, name), 0.1)


def test_auto_says_when_the_data_cannot_tell_the_heater_node():
    # fast mode 0.07 s: settled within a sample step of 0.5 s
    ident = compare(runs_of(two("surface", G_i=1.0)), START, structures=("two-linear",),
                    heater_node="auto")
    sec = ident.extra["structures"]
    assert sec["chosen"] == "two-linear"
    assert "cannot tell the heater node" in sec["failed"]["two-linear-surface-heater"]
    assert any("cannot tell the heater node" in line for line in sec["summary"])


def test_a_surface_thermometer_with_the_heater_in_the_core_or_on_the_surface():
    fit = MOVED + ("core_fraction", "internal_conductance", "T0")
    for heater in ("core", "surface"):
        q = two(heater)
        runs = runs_of(q, measured=1)
        start = START.replace(thermal_nodes="two", heater_node=heater, core_fraction=0.5,
                              internal_conductance=0.03)
        ident = identify(runs, start, fit=fit, thermometer="surface")
        assert not any(g.misfit for g in ident.goodness), heater
        for name in fit[:-1]:
            within(ident.fit, name, getattr(q, name), 0.03)
        # the same data read with the heater in the wrong node do not fit
        wrong = start.replace(heater_node="core" if heater == "surface" else "surface")
        bad = identify(runs, wrong, fit=fit, thermometer="surface")
        assert rss(bad) > 4 * rss(ident), heater


@pytest.mark.slow
def test_the_coil_envelope_without_view_factor_is_a_named_structure():
    q = TRUE.replace(heat_loss_model="natural", convection_factor=1.3,
                     convection_geometry="coil", radiation_view="none")
    runs = runs_of(q)
    fit = ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency", "T0")
    start = START.replace(convection_geometry="coil", radiation_view="none")
    ident = compare(runs, start, fit=fit, structures=("one-natural",))
    assert ident.params.convection_geometry == "coil"
    assert ident.params.radiation_view == "none"
    for name in ("convection_factor", "specific_heat", "coil_radius"):
        within(ident.fit, name, getattr(q, name), 0.01)
    # the rope's convection with the helix's view factor on the same data: worse
    other = compare(runs, START.replace(convection_geometry="rope"), fit=fit,
                    structures=("one-natural",))
    assert rss(other) > rss(ident)


def _csv(runs, tmp_path):
    files = []
    for r in runs:
        f = tmp_path / f"{r.name}.csv"
        cols = dict(time=r.time, P_heat=r.P_heat, length=r.length, F_load=r.F_load,
                    T_amb=r.T_amb, T=r.T)
        with open(f, "w", encoding="utf-8") as fh:
            fh.write(",".join(cols) + "\n")
            for row in zip(*cols.values(), strict=True):
                fh.write(",".join(repr(float(v)) for v in row) + "\n")
        files += ["--data", str(f)]
    return files


def test_cli_heater_node_and_heat_loss_options(tmp_path, capsys):
    import json

    from tcp_muscle.cli import main
    from tcp_muscle.runtime.params import load_params

    files = _csv(runs_of(two("surface")), tmp_path)
    out = tmp_path / "p.json"
    rc = main(["identify", *files, "--structure", "two-linear", "--heater-node", "auto",
               "--json", "--out", str(out)])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["structures"]["chosen"] == "two-linear-surface-heater"
    assert load_params(params_file=out).heater_node == "surface"
    # the natural heat loss's geometry and view, carried into the fitted parameter set
    rc = main(["identify", *files, "--structure", "one-natural", "--convection-geometry", "coil",
               "--radiation-view", "none", "--fit", "h_conv", "T0", "--out", str(out)])
    assert rc == 0
    q = load_params(params_file=out)
    assert (q.heat_loss_model, q.convection_geometry, q.radiation_view) == ("natural", "coil",
                                                                         "none")
    capsys.readouterr()
    assert main(["identify", *files, "--structure", "given", "--heater-node", "auto"]) == 2
    assert "--heater-node auto compares structures" in capsys.readouterr().err
