"""The MPC's solve in C (``MPC(..., solver="c")``: ``fmu_build/cores/controller/mpc_core.c``
over CasADi's C of the MPC's Functions and DAQP) against the Python solve (``solver="gn"``,
qpOASES): the same decisions.

Per solve: a closed loop runs the Python MPC; at every sample a C MPC is given the same inputs
(its own plan, path and active sets carried from sample to sample, as the Python one's) and
both results are compared. The QP solvers differ (DAQP, qpOASES): both solve the same strictly
convex QP to their tolerances, so the commands agree to about 1e-8 W, not bit for bit.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import math
import subprocess

import numpy as np
import pytest

from tcp_muscle.controllers.mpc import MPC
from tcp_muscle.controllers.mpc_codegen import (
    CoreMPC,
    check_supported,
    core_dir,
    write_mpc_sources,
)
from tcp_muscle.experiments.loop import make_controller, make_plant, run_loop, run_tracking
from tcp_muscle.experiments.scenarios import scenario
from tcp_muscle.fmu_build import daqp as daqp_mod
from tcp_muscle.fmu_build.host_library import build_host_library, load_host_library
from tcp_muscle.model import presets

#: the largest difference of a command [W] between solver "c" and "gn" on the same inputs
COMMAND_TOL = 1e-7


def side_by_side(duration: float, params=None, T0: float = 298.15, load: float | None = None,
                 load_steps=None, drive: str = "power", V_max: float | None = None,
                 qp: str = "qpoases", **mpc_kw):
    """Run the standard closed loop with solver "gn" for ``duration`` [s]; at every sample
    give a solver-"c" MPC the same inputs. Returns (rows, c_mpc), a row per sample:
    (gn result, c result, z0, T_limit, P_upper). ``mpc_kw``: settings of both MPCs
    (``make_controller``'s P_max, T_amb, or MPCSettings' fields)."""
    p = params or presets.paper_3x3()
    sc = scenario("standard")
    F = sc.load if load is None else load
    ctrl = make_controller("mpc", p, F0=F, T0_guess=None if T0 == 298.15 else T0,
                           drive=drive, V_max=V_max, qp=qp, solver="gn", **mpc_kw)
    s = ctrl.mpc.s
    assert s.solver == "gn"
    extra = {k: getattr(s, k) for k in mpc_kw if k not in ("P_max", "T_amb")}
    cm = MPC(p, dt=s.dt, T_max=s.T_max, P_max=s.P_max, T_amb=s.T_amb, solver="c", **extra)
    orig = ctrl.mpc.solve
    rows = []

    def solve(*a, **k):
        r = orig(*a, **k)
        rc = cm.solve(*a, **k)
        rows.append((r, rc, np.atleast_1d(np.asarray(a[0], dtype=float)),
                     np.broadcast_to(k["T_limit"], (cm.N,)).copy(),
                     None if k.get("P_upper") is None else np.asarray(k["P_upper"])))
        return r

    ctrl.mpc.solve = solve
    plant = make_plant("library", p, T0, sc.T_amb, F, 1e-5, 0, drive=drive)
    tr = run_loop(plant, ctrl, sc.reference, duration, s.dt, load=F,
                  load_steps=sc.load_steps if load_steps is None else load_steps,
                  T_amb=sc.T_amb)
    assert tr.status == "ok", tr.error
    return rows, cm


def assert_same(rows, label: str, tol: float = COMMAND_TOL) -> float:
    """Commands within ``tol`` [W], the same status and iterations, trajectories close;
    returns the largest command difference."""
    dP = max(abs(r.power - rc.power) for r, rc, *_ in rows)
    dplan = max(np.max(np.abs(r.plan - rc.plan)) for r, rc, *_ in rows)
    dT = max(np.max(np.abs(r.temperatures - rc.temperatures)) for r, rc, *_ in rows)
    dy = max(np.max(np.abs(r.outputs - rc.outputs)) for r, rc, *_ in rows)
    print(f"{label}: {len(rows)} solves, max |command difference| {dP:.3g} W, plan "
          f"{dplan:.3g} W, temperatures {dT:.3g} K, outputs {dy:.3g}")
    assert dP <= tol, (label, dP)
    assert dplan <= 10 * tol * len(rows[0][0].plan), (label, dplan)
    assert dT <= 1e-5 and dy <= 1e-8, (label, dT, dy)
    for k, (r, rc, *_) in enumerate(rows):
        assert r.status == rc.status, (label, k, r.status, rc.status)
        assert r.iterations == rc.iterations, (label, k, r.iterations, rc.iterations)
        assert math.isclose(r.slack_max, rc.slack_max, abs_tol=1e-5), (label, k)
    return dP


def soft_chosen(cm: MPC, z0: np.ndarray, Tlim: np.ndarray, d: float = 0.0) -> bool:
    """MPC.solve's choice of the soft QP (T0 or the zero-power end above a limit)."""
    return not (z0.max() <= Tlim.min() and cm.s.T_amb + d / cm.G_low <= Tlim.min())


@pytest.fixture(scope="module")
def standard():
    return side_by_side(150.0)      # 750 samples, the load step at 120 s included


def test_standard_commands(standard):
    rows, cm = standard
    assert len(rows) == 750
    assert assert_same(rows, "standard") <= COMMAND_TOL
    # the run exercises the second Gauss-Newton iteration and the hot start
    assert any(r.iterations == 2 for r, *_ in rows)
    assert any(r.iterations == 1 for r, *_ in rows)


def test_standard_commands_against_python_daqp():
    """Against the Python solve with the same QP solver (qp "daqp", the binding of the same
    DAQP version): the QP's data and solution agree to the rounding level."""
    rows, _ = side_by_side(60.0, qp="daqp")
    assert assert_same(rows, "standard, qp daqp", tol=1e-10) <= 1e-10


def test_soft_qp_path():
    """The muscle starts above the limit (T0 392 K, the limit about 391.6 K): the soft QP in
    (dP, slack) is solved, as in Python."""
    rows, cm = side_by_side(30.0, T0=392.0)
    softs = [soft_chosen(cm, z0, Tl) for _, _, z0, Tl, _ in rows]
    assert softs[0] and not all(softs)
    assert_same(rows, "soft start")


def test_strain_limit_backoff():
    """Under 2.0 N the strain limit caps the temperature far below T_max: the limit rows are
    active (slack at the rounding level), and the soft QP is chosen where the estimate sits on
    the limit."""
    rows, cm = side_by_side(60.0, load=2.0, load_steps=[])
    s = cm.s
    lims = np.array([Tl.min() for *_, Tl, _ in rows])
    assert lims.min() < s.T_max - s.T_margin - 10.0
    assert any(soft_chosen(cm, z0, Tl) for _, _, z0, Tl, _ in rows)
    assert_same(rows, "strain limit 2.0 N")


def test_power_upper_limit():
    """A voltage drive whose limit delivers less than P_max: P_upper < P_max binds."""
    rows, cm = side_by_side(60.0, drive="voltage", V_max=4.0)
    P_max = cm.s.P_max
    assert min(Pu.min() for *_, Pu in rows) < 0.7 * P_max
    bound = [np.any(np.abs(r.plan - Pu) < 1e-9) and Pu.min() < P_max
             for r, _, _, _, Pu in rows]
    assert any(bound)
    assert_same(rows, "voltage drive, V_max 4 V")


NATURAL = dataclasses.replace(presets.paper_3x3(), heat_loss_model="natural")


@pytest.fixture(scope="module")
def natural():
    """The standard loop's first 40 s with the natural heat loss (the MPC's construction, a
    few seconds, made once: its solver-"c" MPC serves the ambients' test too)."""
    return side_by_side(40.0, params=NATURAL)


def test_natural_heat_loss(natural):
    """The natural heat loss: the temperatures are linearised along the plan (mpc_lin)."""
    rows, cm = natural
    assert not cm.affine and len(rows) == 200
    assert_same(rows, "natural heat loss")


# ---------------------------------------------------------------------------- closed loop
def _closed_loop(plant: str, **kw) -> tuple[np.ndarray, float]:
    P, rmse, _ = _closed_loop_trace(plant, **kw)
    return P, rmse


def _closed_loop_trace(plant: str, **kw):
    """The standard loop (``kw``: its settings, e.g. ``duration``): commands [W], RMSE of the
    summary, the trace."""
    s = run_tracking("mpc", "standard", png=False, return_trace=True, plant=plant, **kw)
    assert s["status"] == "ok"
    return s["_trace"].P, float(s["rmse"]), s["_trace"]


def _rmse_to(tr, n: int) -> float:
    """The contraction's RMSE over the trace's first ``n`` samples."""
    return math.sqrt(float(np.mean((tr.contraction[:n] - tr.reference[:n]) ** 2)))


def test_closed_loop_equals_python():
    """The standard scenario (240 s, seed 0) with solver "c" against "gn" (qpOASES), the
    library plant: the commands within 1e-6 W at every sample, the RMSE within 1e-6 relative;
    and over its first 100 s (both steps up, the power limit, the cooling step at 65 s) "c"
    against "gn" with qp "daqp", the same bounds."""
    gn = _closed_loop("library", solver="gn")
    *c, c_trace = _closed_loop_trace("library", solver="c")
    assert len(c[0]) == 1200
    P_gd, _, gd_trace = _closed_loop_trace("library", solver="gn", qp="daqp", duration=100.0)
    assert len(P_gd) == 500
    gd = (P_gd, _rmse_to(gd_trace, 500))
    c100 = (c[0][:500], _rmse_to(c_trace, 500))         # the full "c" loop's first 100 s
    assert c100[0].max() > 4.0 and c100[0].min() == 0.0   # it saturated both ways
    for label, (mine, ref) in (("gn", (c, gn)), ("gn, qp daqp", (c100, gd))):
        dP = np.max(np.abs(mine[0] - ref[0]))
        rel = abs(mine[1] - ref[1]) / ref[1]
        print(f"closed loop c vs {label}: max |dP| {dP:.3g} W, RMSE {ref[1]:.10g} vs "
              f"{mine[1]:.10g} ({rel:.3g} relative)")
        assert dP <= 1e-6
        assert rel <= 1e-6


def test_closed_loop_fmu_plant():
    """The same against the muscle FMU (``tcp-muscle track``'s plant), over the standard
    scenario's first 100 s (both steps up, the power limit, the cooling step at 65 s; the
    full scenario is the library plant's above). The FMU's step is not smooth in its input at
    the 1e-14 W level (its temperature moves by about 1e-5 K), so the commands of two
    controllers that differ in the last bits part by up to about 1e-4 W: the RMSE within
    1e-5 relative, the commands within 1e-3 W."""
    gn = _closed_loop("fmu", solver="gn", duration=100.0)
    c = _closed_loop("fmu", solver="c", duration=100.0)
    assert len(c[0]) == len(gn[0]) == 500
    assert c[0].max() > 4.0 and c[0].min() == 0.0      # it saturated both ways
    dP = np.max(np.abs(c[0] - gn[0]))
    rel = abs(c[1] - gn[1]) / gn[1]
    print(f"closed loop, FMU plant: max |dP| {dP:.3g} W, RMSE {gn[1]:.10g} vs {c[1]:.10g} "
          f"({rel:.3g} relative)")
    assert dP <= 1e-3
    assert rel <= 1e-5


# ------------------------------------------------------------------------- safe and exact
@pytest.fixture(scope="module")
def cmpc():
    return MPC(presets.paper_3x3(), solver="c")


def _inputs(m: MPC, T0: float = 300.0):
    return dict(T0=T0, F=0.981, ref=np.full(m.K, -0.03), P_prev=0.5, T_amb=298.15,
                d=0.0, T_limit=np.full(m.N, 391.65))


@pytest.mark.parametrize("bad", ["T0", "F", "ref", "P_prev", "T_amb", "d", "T_limit"])
def test_non_finite_input_gives_status(cmpc, bad):
    m = cmpc
    m.reset()
    good = m.solve(**_inputs(m))
    assert good.status == "ok"
    kw = _inputs(m)
    v = kw[bad]
    kw[bad] = np.full_like(v, np.nan) if isinstance(v, np.ndarray) else math.nan
    r = m.solve(**kw)
    assert r.status == "qp_failed"
    for a in (r.plan, r.temperatures, r.outputs):
        assert np.all(np.isfinite(a))
    assert math.isfinite(r.power) and math.isfinite(r.slack_max)
    # the shifted previous plan
    assert r.power == pytest.approx(good.plan[1], abs=0.0)
    # and the next good sample solves again
    assert m.solve(**_inputs(m)).status == "ok"


def test_nan_before_any_plan_gives_zero_power(cmpc):
    m = cmpc
    m.reset()
    kw = _inputs(m)
    kw["T0"] = math.inf
    r = m.solve(**kw)
    assert r.status == "qp_failed" and r.power == 0.0 and np.all(r.plan == 0.0)


def _run(m: MPC, n: int, start: int = 0) -> list[np.ndarray]:
    out = []
    for k in range(start, start + n):
        kw = _inputs(m, 300.0 + 0.4 * k)
        kw["ref"] = np.full(m.K, -0.03 + 0.0005 * k)
        out.append(m.solve(**kw).plan)
    return out


def test_reset_reproduces(cmpc):
    cmpc.reset()
    a = _run(cmpc, 12)
    cmpc.reset()
    b = _run(cmpc, 12)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def test_state_copy_continues_bit_for_bit(cmpc):
    """tcpm_mpc is plain data: a copy taken mid-run continues exactly."""
    core = cmpc._core
    cmpc.reset()
    _run(cmpc, 6)
    saved = core.state_bytes()
    a = _run(cmpc, 6, start=6)
    _run(cmpc, 3, start=40)                # elsewhere
    core.set_state_bytes(saved)
    b = _run(cmpc, 6, start=6)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def test_unsupported_settings_refused():
    m = MPC(presets.paper_3x3(), slew=5.0)
    with pytest.raises(ValueError, match="slew"):
        check_supported(m)
    with pytest.raises(ValueError, match="slew"):
        MPC(presets.paper_3x3(), slew=5.0, solver="c")


def test_generated_constants_are_the_objects(tmp_path, cmpc):
    """mpc_config.h / mpc_tuning.h carry the Python object's numbers exactly (repr round
    trip); the per-run settings are in mpc_tuning.h only (never in what the solve compiles)."""
    write_mpc_sources(cmpc, tmp_path)
    cfg = (tmp_path / "mpc_config.h").read_text()
    assert f"#define MPC_N {cmpc.N} " in cfg and f"#define MPC_K {cmpc.K} " in cfg
    tun = (tmp_path / "mpc_tuning.h").read_text()
    assert f"#define MPC_P_MAX ({cmpc.s.P_max!r})" in tun
    assert f"#define MPC_G_LOW ({cmpc.G_low!r})" in tun
    for name in ("MPC_P_MAX", "MPC_T_AMB", "MPC_W_DU", "MPC_G_LOW", "MPC_HDU"):
        for h in ("mpc_config.h", "mpc_data.h"):
            assert name not in (tmp_path / h).read_text(), (name, h)


def test_move_hessian_is_the_pythons(cmpc):
    """The C core's move-penalty Hessian from its run-time tuning: the Python MPC's _Hdu,
    the same doubles, for the default settings and for others."""
    assert np.array_equal(cmpc._core.move_hessian(), cmpc._Hdu)
    m = MPC(presets.paper_3x3(), P_max=0.3712345, w_du=7.3e-3, solver="c")
    assert np.array_equal(m._core.move_hessian(), m._Hdu)
    assert not np.array_equal(m._Hdu, cmpc._Hdu)


def test_tuning_out_of_range_refused(cmpc):
    """A tuning outside the core's range: a clear error at construction, and a solve given
    one refuses (status 1, zero power before any plan), never a NaN that travels."""
    from tcp_muscle.controllers.mpc_codegen import Tuning, tuning_struct

    core: CoreMPC = cmpc._core
    t = tuning_struct(cmpc)
    assert core.lib.tcpm_mpc_tuning_check(ctypes.byref(t)) == 0
    for field, bad in (("P_max", 0.0), ("G_low", math.nan), ("y_scale", -1.0),
                       ("max_iter", 0), ("rho", math.inf)):
        t2 = Tuning.from_buffer_copy(t)
        setattr(t2, field, bad)
        assert core.lib.tcpm_mpc_tuning_check(ctypes.byref(t2)) == -1, field
    saved = core.tuning
    try:
        core.tuning = Tuning.from_buffer_copy(t)
        core.tuning.P_max = -1.0
        cmpc.reset()
        r = cmpc.solve(**_inputs(cmpc))
        assert r.status == "qp_failed" and r.power == 0.0
        assert np.all(np.isfinite(r.temperatures))
    finally:
        core.tuning = saved
        cmpc.reset()
    # settings changed past MPCSettings' checks: the core's construction names the field
    m = MPC(presets.paper_3x3())
    m.s.rho = -1.0
    with pytest.raises(ValueError, match="rho = -1.0 is out of the C core's range; allowed: "
                                         "finite, >= 0"):
        CoreMPC(m)


def test_natural_heat_loss_ambients_share_one_library(natural):
    """For a heat loss that is not affine G_low and the back-off tube depend on T_amb: still
    one library (G_low is run-time data, the tube is the controller core's header)."""
    _, a = natural          # the standard scenario's ambient, 298.15 K
    b = MPC(NATURAL, T_amb=305.0, P_max=0.6, solver="c")
    assert a.s.T_amb == 298.15 and b.s.T_amb == 305.0
    assert a.G_low != b.G_low
    assert a._core.lib._name == b._core.lib._name
    assert a._core.tuning.G_low == a.G_low and b._core.tuning.G_low == b.G_low


def test_settings_share_one_library():
    """Two MPCs of one model that differ only in P_max, T_amb and the weights load ONE compiled
    library (the same file, its digest in the name), and each still gives its "gn" twin's
    commands on a closed loop."""
    kw_a = dict(P_max=0.55, T_amb=296.0, w_du=4e-3, y_scale=2.5e-3, rho=2e3)
    kw_b = dict(P_max=0.42, T_amb=301.0, w_du=1e-3, y_scale=1.5e-3, rho=5e2)
    rows_a, cm_a = side_by_side(40.0, **kw_a)
    rows_b, cm_b = side_by_side(40.0, **kw_b)
    assert cm_a.s.P_max == 0.55 and cm_b.s.T_amb == 301.0 and cm_b.s.w_du == 1e-3
    assert cm_a._core.lib._name == cm_b._core.lib._name
    assert cm_a._core.tuning.P_max != cm_b._core.tuning.P_max
    assert_same(rows_a, "P_max 0.55 W, T_amb 296 K")
    assert_same(rows_b, "P_max 0.42 W, T_amb 301 K")
    # the two runs differ (the settings reach the solve)
    assert max(abs(ra.power - rb.power)
               for (ra, *_), (rb, *_) in zip(rows_a, rows_b, strict=True)) > 1e-3


def test_core_is_c99_without_warnings(tmp_path, cmpc):
    """mpc_core.c compiles as C99 (-pedantic, -Wall -Wextra, warnings as errors) against the
    generated headers and DAQP's: the code the controller FMU compiles for five platforms."""
    write_mpc_sources(cmpc, tmp_path)
    dq = daqp_mod.daqp_sources()
    r = subprocess.run(["cc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
                        "-Wno-unused-parameter", "-Wno-unused-variable",
                        "-Wno-unused-const-variable", "-c", str(core_dir() / "mpc_core.c"),
                        f"-I{tmp_path}", f"-I{dq.include_dir}", "-o",
                        str(tmp_path / "mpc_core.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_core_allocates_nothing_in_a_solve(cmpc):
    """No malloc/calloc/realloc in mpc_core.c outside tcpm_mpc_work_init (by its text)."""
    src = (core_dir() / "mpc_core.c").read_text()
    body = src.split("int tcpm_mpc_solve(")[1]
    helpers = src.split("static void slot_free")[0]
    for name in ("malloc(", "calloc(", "realloc("):
        assert name not in body and name not in helpers


# ------------------------------------------------------------------------ build machinery
def test_daqp_sdist_checked(tmp_path, monkeypatch):
    bad = tmp_path / "daqp-0.11.0.tar.gz"
    bad.write_bytes(b"not the sdist")
    monkeypatch.setenv(daqp_mod.ENV_VAR, str(bad))
    with pytest.raises(RuntimeError, match=daqp_mod.ENV_VAR) as e:
        daqp_mod.daqp_sdist(tmp_path)
    assert "\n" not in str(e.value)
    monkeypatch.setenv(daqp_mod.ENV_VAR, str(tmp_path / "missing.tar.gz"))
    with pytest.raises(RuntimeError, match="is not a file"):
        daqp_mod.daqp_sdist(tmp_path)
    # the real one, named by the variable, unpacks
    monkeypatch.delenv(daqp_mod.ENV_VAR)
    real = daqp_mod.daqp_sdist()
    assert hashlib.sha256(real.read_bytes()).hexdigest() == daqp_mod.SDIST_SHA256
    monkeypatch.setenv(daqp_mod.ENV_VAR, str(real))
    src = daqp_mod.daqp_sources(tmp_path)
    assert src.license.read_text().startswith("MIT") or "MIT" in src.license.read_text()
    assert all(s.is_file() for s in src.sources) and (src.include_dir / "api.h").is_file()


def test_daqp_no_network_names_the_variable(tmp_path, monkeypatch):
    """No copy and no pip download: one line naming TCPM_DAQP_SDIST."""
    monkeypatch.delenv(daqp_mod.ENV_VAR, raising=False)

    def no_pip(*a, **k):
        return subprocess.CompletedProcess(a, 1, "", "ERROR: network unreachable")

    monkeypatch.setattr(daqp_mod.subprocess, "run", no_pip)
    with pytest.raises(RuntimeError, match=daqp_mod.ENV_VAR) as e:
        daqp_mod.daqp_sdist(tmp_path)
    assert "\n" not in str(e.value) and "network unreachable" in str(e.value)


def test_host_library_cache(tmp_path):
    src = tmp_path / "f.c"
    hdr = tmp_path / "f.h"
    hdr.write_text("#define SCALE 3.0\n")
    src.write_text('#include "f.h"\ndouble f_scale(double x) { return SCALE * OFFSET + x; }\n')
    a = build_host_library("t_scale", [src], [], {"OFFSET": 2}, cache_dir=tmp_path / "c")
    assert build_host_library("t_scale", [src], [], {"OFFSET": 2},
                              cache_dir=tmp_path / "c") == a
    lib = load_host_library("t_scale", [src], [], {"OFFSET": 2}, cache_dir=tmp_path / "c")
    lib.f_scale.restype = ctypes.c_double
    lib.f_scale.argtypes = [ctypes.c_double]
    assert lib.f_scale(1.0) == 7.0
    hdr.write_text("#define SCALE 4.0\n")       # a header of the sources' folder: a new key
    b = build_host_library("t_scale", [src], [], {"OFFSET": 2}, cache_dir=tmp_path / "c")
    assert b != a
    assert build_host_library("t_scale", [src], [], {"OFFSET": 3},
                              cache_dir=tmp_path / "c") not in (a, b)
    src.write_text("this is not C\n")
    with pytest.raises(RuntimeError, match="failed"):
        build_host_library("t_bad", [src], cache_dir=tmp_path / "c")
    with pytest.raises(ValueError, match="name"):
        build_host_library("bad name", [src], cache_dir=tmp_path / "c")


def test_core_mpc_result_layout(cmpc):
    core: CoreMPC = cmpc._core
    assert core.lib.tcpm_mpc_result_sizeof() == ctypes.sizeof(core.Result)
    assert len(core.state_bytes()) == core.lib.tcpm_mpc_sizeof()


@pytest.mark.parametrize("options", [{}, dict(thermal_nodes="two"),
                                     dict(heat_loss_model="natural"),
                                     dict(heat_loss_model="natural", thermal_nodes="two")])
def test_generated_trajectories_are_the_pythons(request, options):
    """The C core's trajectory Functions (MX: a call of the step at each sample) give the
    doubles of the Python MPC's (SX: the steps inlined), bit for bit. (The natural heat
    loss's: the natural fixture's MPC, the Functions its construction made.)"""
    import casadi as ca

    if options == dict(heat_loss_model="natural"):
        m = request.getfixturevalue("natural")[1]
        assert m.params == NATURAL
    else:
        m = MPC(dataclasses.replace(presets.paper_3x3(), **options))
    z0, ub = np.full(m.nz, 331.0), np.linspace(0.3, 3.1, m.N)
    pairs = [(m._traj_T.function, m.traj_temperatures_mx, (z0, ub, 298.15, 0.1))]
    if m._lin is not None:        # (z0, T_amb, ub, d)
        pairs.append((m._lin.function, m.linearise_function(ca.MX), (z0, 298.15, ub, 0.1)))
    for f_py, f_c, args in pairs:
        for a, b in zip(f_py(*args), f_c(*args), strict=True):
            assert np.array_equal(np.asarray(a), np.asarray(b))
    assert (m._lin is None) == m.affine
