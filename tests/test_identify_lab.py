"""identify on the data a lab records: gaps (nan, blank cells), very short logs whose later
stages fail, time in milliseconds, and the CSV files the project's own commands write (step
responses driven by power and by voltage, closed-loop ``track.csv``), read as they are."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.cli import main
from tcp_muscle.identification.data import make_run, read_run, read_runs, write_run
from tcp_muscle.identification.identify import identify
from tcp_muscle.model import coil_equilibrium_batch, presets, thermal

START = presets.paper_3x3()
TRUE = START.replace(h_conv=START.h_conv * 1.25, specific_heat=START.specific_heat * 0.8)
C, G = thermal.heat_capacity(TRUE), thermal.conductance(TRUE)
T_AMB = 298.15


def lab_run(name="run1", F=0.6, steps=((5.0, 2.5), (60.0, 0.0)), dt=0.5, duration=120.0,
            sigma_L=1e-5, sigma_T=0.2, seed=0, rho=0.0, relay=False, true=None):
    """One noisy run of the one-node ODE written here (``C dT/dt = P - G (T - T_amb)``),
    integrated by LSODA with the switches exact. ``rho``: AR(1) sensor noise of that lag-1
    correlation (same marginal sigma); ``relay``: the power switches every 4 s on average to
    a random level at random instants between the samples, the log holding the power at each
    sample instant."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration / dt) + 1) * dt
    if relay:
        times = np.sort(rng.uniform(0.0, duration, int(duration / 4)))
        steps = tuple(zip(times, rng.choice([0.0, 1.0, 2.0, 3.0], times.size), strict=True))
    edges = sorted({0.0, duration, *(s for s, _ in steps)})
    x, T = [T_AMB], np.empty(t.size)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        P = ([w for s, w in steps if 0.5 * (a + b) >= s] or [0.0])[-1]
        m = (t >= a) & (t <= b)
        sol = solve_ivp(lambda _, y, P=P: [(P - G * (y[0] - T_AMB)) / C], (a, b), x,
                        method="LSODA", rtol=1e-11, atol=1e-10, dense_output=True)
        if m.any():
            T[m] = sol.sol(t[m])[0]
        x = [sol.y[0, -1]]
    L = coil_equilibrium_batch(TRUE, T, np.full(t.size, F)).length
    P = np.array([([w for s, w in steps if tt >= s] or [0.0])[-1] for tt in t])

    def noise(sigma):
        a = rng.normal(0.0, sigma * np.sqrt(1.0 - rho**2), t.size)
        e = np.empty(t.size)
        e[0] = rng.normal(0.0, sigma)
        for i in range(1, t.size):
            e[i] = rho * e[i - 1] + a[i]
        return e

    return make_run(name, t, P, L + noise(sigma_L), np.full(t.size, F),
                    np.full(t.size, T_AMB), T + noise(sigma_T))


SCHEDULES = [(0.3, ((5.0, 2.5), (60.0, 0.0))), (0.6, ((5.0, 1.5), (50.0, 3.0), (90.0, 0.5))),
             (1.0, ((5.0, 3.0), (70.0, 1.0)))]
FIT = ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency")
MOVED = ("h_conv", "specific_heat")


def three_runs(seed=0, **kw):
    return [lab_run(f"run{k}", F, st, seed=100 * seed + k, **kw)
            for k, (F, st) in enumerate(SCHEDULES, start=1)]


def sigma_distance(ident):
    f = ident.fit
    return {n: abs(f.value(n) - getattr(TRUE, n)) / f.stderr(n) for n in MOVED}


def misfits(ident):
    return [w for w in ident.warnings if w.kind == "misfit"]


def _csv(path, header, rows):
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(header) + "\n")
        for row in rows:
            fh.write(",".join(row) + "\n")
    return str(path)


def _rows(r):
    return [[repr(float(x)) for x in row]
            for row in zip(r.time, r.P_heat, r.length, r.F_load, r.T_amb, r.T, strict=True)]


HEADER = ["time", "P_heat", "length", "F_load", "T_amb", "T"]


def test_nan_and_blank_cells_are_skipped_with_a_counted_note(tmp_path):
    r = lab_run()
    rows = _rows(r)
    rows[10][2] = "nan"          # a dropped length sample
    rows[20][5] = ""             # a blank thermocouple cell
    rows[30][1] = "NaN"          # a dropped power sample (the power before it holds)
    run = read_run(_csv(tmp_path / "gaps.csv", HEADER, rows))
    assert len(run) == len(r) - 3
    note = next(n for n in run.notes if "missing value" in n)
    assert "3 row(s)" in note and "1 in length" in note and "1 in T" in note
    assert "1 in P_heat" in note and "line 12" in note          # row 10 is line 12
    ident = identify([run], START, fit=("h_conv", "specific_heat", "T0"))
    assert any("missing value" in n for n in ident.notes)
    for name in ("h_conv", "specific_heat"):
        v, s = ident.fit.value(name), ident.fit.stderr(name)
        assert abs(v - getattr(TRUE, name)) <= 3 * s, (name, v, s)


def test_an_infinite_cell_is_still_an_error(tmp_path):
    rows = _rows(lab_run())
    rows[4][2] = "inf"
    with pytest.raises(ValueError, match="line 6, column 'length'"):
        read_run(_csv(tmp_path / "inf.csv", HEADER, rows))


def test_time_in_ms_without_a_unit_is_named_in_the_error(tmp_path, capsys):
    rows = _rows(lab_run())
    for row in rows:
        row[0] = repr(1e3 * float(row[0]))
    f = _csv(tmp_path / "ms.csv", HEADER, rows)
    assert main(["identify", "--data", f, "--structure", "one-linear"]) == 2
    err = capsys.readouterr().err
    assert "milliseconds" in err and "time [ms]" in err and "500" in err
    # with the unit said, it is read and converted
    g = _csv(tmp_path / "ms_unit.csv", ["time_ms"] + HEADER[1:], rows)
    run = read_run(g)
    assert run.time[1] == pytest.approx(0.5)
    assert any("converted from ms" in n for n in run.notes)


def test_twelve_samples_exit_0_with_the_fit_and_its_warnings(tmp_path, capsys):
    r = lab_run(dt=1.0, duration=11.0, steps=((2.0, 2.0),))
    assert len(r) == 12
    f = tmp_path / "short.csv"
    write_run(f, r)
    out = tmp_path / "p.json"
    # an operating point far beyond the fitted muscle's range: the linear model fails, the fit
    # stands, a warning says what was not done
    rc = main(["identify", "--data", str(f), "--operating-point", "40", "0.6", "--out",
               str(out), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    kinds = [w["kind"] for w in doc["warnings"]]
    assert "export" in kinds and "lti" not in doc
    w = next(w for w in doc["warnings"] if w["kind"] == "export")
    assert "linear model" in w["message"] and "fitted parameters stand" in w["message"]
    saved = json.loads(out.read_text())
    assert saved["params"]["h_conv"] > 0
    assert "export" in [w["kind"] for w in saved["identification"]["warnings"]]


def test_several_runs_in_one_file_when_the_time_starts_again(tmp_path):
    a, b = lab_run(seed=1), lab_run(seed=2, steps=((5.0, 1.0),))
    f = _csv(tmp_path / "two.csv", HEADER, _rows(a) + _rows(b))
    runs = read_runs(f)
    assert [len(x) for x in runs] == [len(a), len(b)]
    assert np.array_equal(runs[1].P_heat, b.P_heat)
    assert any("time starts again" in n for n in runs[1].notes)
    with pytest.raises(ValueError, match="holds 2 runs"):
        read_run(f)


# ------------------------------------------------------------------ the project's own files
def _fitted_within(doc, p, names, rel):
    f = doc["fit"]
    for n in names:
        v = f["values"][f["names"].index(n)]
        assert abs(v / getattr(p, n) - 1) < rel, (n, v, getattr(p, n))


@pytest.mark.slow
@pytest.mark.parametrize("drive", ["power", "voltage", "current"])
def test_step_response_csv_round_trip(drive, tmp_path, capsys, tcp_fmu):
    from tcp_muscle.experiments.step import run_step_experiment

    kw = dict(fmu_path=tcp_fmu) if drive == "power" else dict(drive=drive)
    level = {"power": [1.5, 3.0], "voltage": [3.0], "current": [0.7]}[drive]
    run_step_experiment(level, 0.6, tmp_path, START, heat_duration=30.0, cool_duration=20.0,
                        dt=0.2, plot=False, **kw)
    f = tmp_path / "step_response.csv"
    head = f.read_text().splitlines()[0]
    assert "time_s" in head and "length_m" in head           # the writer's names, untouched
    rc = main(["identify", "--data", str(f), "--load", "0.6", "--ambient", str(START.T_ref),
               "--structure", "one-linear", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["runs"]) == len(level)
    # the data are the preset's own response: the fit stays at the preset
    _fitted_within(doc, START, ("h_conv", "specific_heat", "coil_radius"), 0.01)
    if drive != "power":
        assert "R_ref" in doc["fit"]["names"]
        assert any("not needed" in n for n in doc["notes"])      # voltage_V and V_V
        # the power falls with the rising resistance between samples: held, it misfits;
        # declared linear between samples (foh), the noise-free log fits
        assert any(w["kind"] == "misfit" for w in doc["warnings"])
        assert main(["identify", "--data", str(f), "--load", "0.6", "--ambient",
                     str(START.T_ref), "--structure", "one-linear", "--json",
                     "--intersample", "foh"]) == 0
        foh = json.loads(capsys.readouterr().out)
        assert not [w for w in foh["warnings"] if w["kind"] in ("misfit", "outlier")]


@pytest.mark.slow
def test_track_csv_round_trip(tmp_path, capsys):
    out = tmp_path / "track"
    assert main(["track", "--controller", "pid", "--scenario", "step", "--duration", "60",
                 "--plant", "library", "--out", str(out)]) == 0
    capsys.readouterr()
    f = out / "track.csv"
    assert "contraction_measured" in f.read_text().splitlines()[0]
    rc = main(["identify", "--data", str(f), "--structure", "one-linear", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert any("coil_length x (1 - contraction_measured)" in n for n in doc["notes"])
    _fitted_within(doc, START, ("h_conv", "specific_heat", "coil_radius"), 0.01)


# ------------------------------------------------------------- outliers, colour, switching
@pytest.mark.slow
def test_outliers_are_counted_and_the_robust_loss_keeps_the_estimates():
    runs = []
    rng = np.random.default_rng(7)
    for r in three_runs(dt=0.2):
        n, m = len(r), max(1, round(0.005 * len(r)))          # 0.5 % at 30 sigma
        L, T = r.length.copy(), r.T.copy()
        L[rng.choice(n, m, replace=False)] += 30 * 1e-5 * rng.choice([-1, 1], m)
        T[rng.choice(n, m, replace=False)] += 30 * 0.2 * rng.choice([-1, 1], m)
        runs.append(make_run(r.name, r.time, r.P_heat, L, r.F_load, r.T_amb, T))
    plain = identify(runs, START)
    out = [w for w in plain.warnings if w.kind == "outlier"]
    assert len(out) == 6                                     # every run and output
    assert all(f"{m} " in w.message and "--loss huber" in w.message for w in out)
    assert not misfits(plain)               # the gross errors are not a model misfit
    robust = identify(runs, START, loss="huber")
    assert "Huber" in robust.fit.noise
    assert max(sigma_distance(robust).values()) <= 2.0
    for n in MOVED:
        assert abs(robust.fit.value(n) / getattr(TRUE, n) - 1) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_coloured_noise_with_the_right_model_is_no_misfit(seed):
    runs = three_runs(seed, dt=0.2, rho=0.9)
    ident = identify(runs, START)
    assert not misfits(ident), [w.message for w in misfits(ident)]
    assert all(g.coloured for g in ident.goodness)
    assert all(abs(g.ar[0] - 0.9) < 0.1 for g in ident.goodness)
    assert any("prewhitened" in n for n in ident.notes)
    assert max(sigma_distance(ident).values()) <= 3.0


@pytest.mark.slow
def test_a_missing_node_is_not_taken_for_coloured_noise():
    q = TRUE.replace(thermal_nodes="two", core_fraction=0.6, internal_conductance=0.08)
    from tcp_muscle.identification.simulate import simulate

    runs = []
    for r in three_runs(dt=0.2):
        s = simulate(q, r, T_AMB)
        rng = np.random.default_rng(3)
        runs.append(make_run(r.name, r.time, r.P_heat, s.length + rng.normal(0, 1e-5, len(r)),
                             r.F_load, r.T_amb, s.T + rng.normal(0, 0.2, len(r))))
    ident = identify(runs, START)
    assert len(misfits(ident)) == 6
    assert not any(g.coloured for g in ident.goodness)


@pytest.mark.slow
def test_relay_switching_between_samples_warns_with_zoh_and_fits_with_switch_unknown():
    from tcp_muscle.identification.data import intersample

    runs = [lab_run(f"run{k}", F, dt=0.2, relay=True, seed=40 + k)
            for k, (F, _) in enumerate(SCHEDULES, start=1)]
    zoh = identify(runs, START)
    assert misfits(zoh)
    assert any("correlated with the power changes" in w.message for w in misfits(zoh))
    told = identify([intersample(r, "switch-unknown") for r in runs], START)
    assert max(sigma_distance(told).values()) <= 3.0
    assert any("intersample switch-unknown" in n for n in told.notes)


# ------------------------------------------------------------------------------ validation
@pytest.mark.slow
def test_validation_names_the_cause_or_none_of_the_candidates():
    from tcp_muscle.identification.identify import validate

    ident = identify(three_runs(), START, fit=FIT + ("T0",))
    base = lab_run("held", 0.8, ((5.0, 2.0), (70.0, 0.5)), seed=77)
    # the coil radius 3 % larger on the held-out run (another muscle of the batch)
    moved = TRUE.replace(coil_radius=TRUE.coil_radius * 1.03)
    L = coil_equilibrium_batch(moved, base.T, base.F_load).length     # T: as measured
    L = L + (base.length - coil_equilibrium_batch(TRUE, base.T, base.F_load).length)
    cases = {
        "coil_radius differs": make_run("radius", base.time, base.P_heat, L, base.F_load,
                                        base.T_amb, base.T),
        "thermocouple zero error": make_run("offset", base.time, base.P_heat, base.length,
                                            base.F_load, base.T_amb, base.T + 1.0),
        "none of the candidates": make_run(
            "vibration", base.time, base.P_heat,
            base.length + 2e-4 * np.sin(2 * np.pi * base.time / 7.0), base.F_load,
            base.T_amb, base.T),
    }
    for cause, run in cases.items():
        v = validate(ident, [run])
        w = [x for x in v.warnings if x.kind == "validation"]
        assert w, cause
        first = w[0].message.split("could be missing: ")[1].split(" (leaves")[0]
        assert cause in first, (cause, first)
    # a held-out run the fitted muscle cannot carry: a warning, the fit kept
    heavy = make_run("heavy", base.time, base.P_heat, base.length, np.full(len(base), 50.0),
                     base.T_amb, base.T)
    v = validate(ident, [heavy])
    w = [x for x in v.warnings if x.kind == "validation"]
    assert len(w) == 1 and "cannot simulate" in w[0].message and "not scored" in w[0].message
    assert v.params == ident.params and v.validation == ()


# ------------------------------------------------------------------- a surface thermometer
def surface_runs(q, seed=0, dt=0.2):
    """Runs of a two-node truth (the ODE written here: a heated core and a surface losing
    heat linearly), the thermometer on the surface node; LSODA, switches exact."""
    Cc, Cs = thermal.node_capacities(q)
    Gi, Gs = q.internal_conductance, float(thermal.surface_conductance(q))
    rng = np.random.default_rng(seed)
    t = np.arange(round(120.0 / dt) + 1) * dt
    runs = []
    for k, (F, steps) in enumerate(SCHEDULES, start=1):
        edges = sorted({0.0, 120.0, *(s for s, _ in steps)})
        x, Tc, Ts = [T_AMB, T_AMB], np.empty(t.size), np.empty(t.size)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            P = ([w for s, w in steps if 0.5 * (a + b) >= s] or [0.0])[-1]
            m = (t >= a) & (t <= b)

            def rhs(_, y, P=P):
                return [(P - Gi * (y[0] - y[1])) / Cc,
                        (Gi * (y[0] - y[1]) - Gs * (y[1] - T_AMB)) / Cs]
            sol = solve_ivp(rhs, (a, b), x, method="LSODA", rtol=1e-11, atol=1e-10,
                            dense_output=True)
            Tc[m], Ts[m] = sol.sol(t[m])
            x = list(sol.y[:, -1])
        L = coil_equilibrium_batch(q, Tc, np.full(t.size, F)).length      # the core's
        P = np.array([([w for s, w in steps if tt >= s] or [0.0])[-1] for tt in t])
        runs.append(make_run(f"run{k}", t, P, L + rng.normal(0, 1e-5, t.size),
                             np.full(t.size, F), np.full(t.size, T_AMB),
                             Ts + rng.normal(0, 0.2, t.size)))
    return runs


@pytest.mark.slow
def test_a_surface_thermometer_is_represented():
    q = TRUE.replace(thermal_nodes="two", core_fraction=0.6, internal_conductance=0.12)
    runs = surface_runs(q)
    start = START.replace(thermal_nodes="two", core_fraction=0.5, internal_conductance=0.08)
    fit = ("h_conv", "specific_heat", "core_fraction", "internal_conductance", "T0")
    core = identify(runs, start, fit=fit)
    assert misfits(core)                     # read as the core's temperature: a misfit
    surf = identify(runs, start, fit=fit, thermometer="surface")
    assert not misfits(surf), [w.message for w in misfits(surf)]
    f = surf.fit
    for n in ("h_conv", "specific_heat", "core_fraction", "internal_conductance"):
        v, s, true = f.value(n), f.stderr(n), getattr(q, n)
        assert abs(v - true) <= 3 * s and abs(v / true - 1) < 0.02, (n, v, true, s)
    with pytest.raises(ValueError, match="surface thermometer needs a two-node"):
        identify(runs, START, fit=fit[:2], thermometer="surface")


@pytest.mark.slow
def test_block_bootstrap_intervals_agree_with_the_classical_ones_and_repeat():
    runs = three_runs(seed=5)
    fit = FIT + ("T0",)
    classical = identify(runs, START, fit=fit, covariance="classical")
    boot = identify(runs, START, fit=fit, covariance="bootstrap", bootstrap=20)
    assert boot.fit.covariance.startswith("block bootstrap (20 replicates")
    assert np.allclose(boot.fit.values, classical.fit.values)
    for n in MOVED:
        ratio = boot.fit.stderr(n) / classical.fit.stderr(n)
        assert 0.6 < ratio < 1.6, (n, ratio)
    again = identify(runs, START, fit=fit, covariance="bootstrap", bootstrap=20)
    assert np.array_equal(again.fit.sigma, boot.fit.sigma)              # seeded
