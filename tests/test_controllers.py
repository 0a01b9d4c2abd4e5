"""Controllers without the FMU: prediction model, EKF, PID tuning and anti-windup, MPC limits.

Plant-free loops use the library stand-in :class:`LibraryPlant` or the prediction's exact
thermal step; every run is deterministic (fixed seeds)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.controllers.estimator import EKF
from tcp_muscle.controllers.mpc import MPC, default_grid
from tcp_muscle.controllers.pid import PID, margins, tune
from tcp_muscle.controllers.prediction import NEWTON_ITERATIONS, contraction_expr, prediction
from tcp_muscle.model import TCPModelError, coil_equilibrium, coil_sensitivity, presets, thermal
from tcp_muscle.runtime.library_plant import LibraryPlant

P = presets.paper_3x3()
PR = prediction(P)
T_AMB = 298.15


# ------------------------------------------------------------------------------ prediction
def test_prediction_equals_coil_equilibrium():
    worst, n = 0.0, 0
    for T in np.linspace(298.0, 400.0, 18):
        for F in np.linspace(0.0, 2.0, 11):
            try:
                ref = coil_equilibrium(P, float(T), float(F))
            except TCPModelError:
                continue                      # overload at the hottest, heaviest corner
            worst = max(worst, abs(float(PR.contraction(T, F)) - ref.contraction),
                        abs(float(PR.length(T, F)) - ref.length) / ref.length)
            assert float(PR.residual(T, F)) < 1e-10
            n += 1
    assert n > 150
    assert worst < 1e-9


def test_fewer_newton_iterations_are_not_enough():
    # the unrolled count matters: 2 iterations miss by > 1e-6, the default meets 1e-12
    T, F = 393.15, 0.981
    ref = coil_equilibrium(P, T, F).contraction
    y2 = float(contraction_expr(P, T, F, iterations=2)[0])
    yd = float(contraction_expr(P, T, F, iterations=NEWTON_ITERATIONS)[0])
    assert abs(y2 - ref) > 1e-6
    assert abs(yd - ref) < 1e-12


def test_prediction_derivatives_equal_implicit_sensitivities():
    T, F = ca.SX.sym("T"), ca.SX.sym("F")
    L = PR.length(T, F)
    dL = ca.Function("dL", [T, F], [ca.jacobian(L, T), ca.jacobian(L, F)])
    for t, f in ((300.0, 0.5), (350.0, 0.981), (390.0, 1.47)):
        s = coil_equilibrium(P, t, f)
        dLdT, dLdF = coil_sensitivity(P, s)
        a, b = (float(v) for v in dL(t, f))
        assert a == pytest.approx(dLdT, rel=1e-7)
        assert b == pytest.approx(dLdF, rel=1e-7)


def test_thermal_step_is_exact():
    for h in (0.2, 2.0, 30.0):
        sol = solve_ivp(lambda t, T: thermal.thermal_rhs(P, T, 2.0, T_AMB), (0.0, h), [310.0],
                        rtol=1e-12, atol=1e-10)
        assert float(PR.step(310.0, 2.0, T_AMB, h)) == pytest.approx(sol.y[0, -1], abs=1e-7)


# ------------------------------------------------------------------------------ estimator
def _open_loop(plant, ekf, powers, dt=0.2, load_at=None):
    est = []
    m = plant.measure()
    for k, Pw in enumerate(powers):
        if load_at is not None:
            plant.set_inputs(F_load=load_at(k * dt))
        e = ekf.update(m)
        est.append((e["T"], e["F"], plant.read("T")["T"]))
        plant.set_inputs(P_heat=Pw)
        ekf.predict(Pw)
        m = plant.step(dt)
    return np.array(est)


def test_ekf_converges_from_wrong_initial_temperature():
    plant = LibraryPlant(P, {"T": T_AMB, "F_load": 0.981}, noise={"length": 1e-5}, seed=1)
    ekf = EKF(P, T0=345.0, F0=0.981)                     # 47 K off
    powers = np.r_[np.full(100, 2.0), np.full(100, 0.5)]
    est = _open_loop(plant, ekf, powers)
    err_T = np.abs(est[:, 0] - est[:, 2])
    # the model alone (no measurement) would still be ~46 K off after one sample
    assert err_T[0] < 5.0
    assert err_T[-20:].max() < 0.3
    assert np.abs(est[-20:, 1] - 0.981).max() < 0.01


def test_ekf_tracks_unannounced_load_change():
    plant = LibraryPlant(P, {"T": T_AMB, "F_load": 0.981}, noise={"length": 1e-5}, seed=2)
    ekf = EKF(P, T0=T_AMB, F0=0.981)
    est = _open_loop(plant, ekf, np.full(300, 2.0), load_at=lambda t: 0.981 if t < 40 else 1.47)
    assert np.abs(est[195:200, 1] - 0.981).max() < 0.01
    # within 2 s of the unannounced step the load estimate is there, the temperature unharmed
    assert np.abs(est[210:, 1] - 1.47).max() < 0.01
    assert np.abs(est[200:, 0] - est[200:, 2]).max() < 0.5


def test_ekf_temperature_noise_grows_with_the_models_step():
    """``q_T_rel``: the temperature's process noise is q_T (+) q_T_rel |dT| with dT the model's
    own change over the sample (a heat-capacity error scales the rate of change); at a held
    steady state it adds nothing."""
    dt = 0.2
    for T0, power in ((300.0, 3.0), (360.0, PR.power_for_temperature(360.0, T_AMB))):
        base = EKF(P, T0=T0, F0=0.981, dt=dt, heat_disturbance=True)
        rel = EKF(P, T0=T0, F0=0.981, dt=dt, heat_disturbance=True, q_T_rel=0.5)
        base.predict(power)
        rel.predict(power)
        dT = float(PR.step(T0, power, T_AMB, dt)) - T0
        assert rel.x[0] == pytest.approx(base.x[0])
        assert rel.P[0, 0] - base.P[0, 0] == pytest.approx((0.5 * dT) ** 2, rel=1e-9, abs=1e-12)
        assert np.array_equal(rel.P[1:, 1:], base.P[1:, 1:])
    assert abs(dT) < 1e-9                               # the second case was a steady state


def test_ekf_with_measured_temperature():
    plant = LibraryPlant(P, {"T": T_AMB, "F_load": 0.981},
                         noise={"length": 1e-5, "T": 0.1}, seed=3)
    ekf = EKF(P, T0=345.0, F0=1.2, use_temperature=True)
    est = _open_loop(plant, ekf, np.full(50, 1.5))
    # with T measured the temperature error is gone within a few samples
    assert np.abs(est[5:, 0] - est[5:, 2]).max() < 0.5
    assert abs(est[-1, 1] - 0.981) < 0.02


# ------------------------------------------------------------------------------ PID
def test_pid_tuning_rule_and_margins():
    tu = tune(P, dt=0.2)
    assert tu.rule == "SIMC"
    assert tu.gain_margin >= 2.5 and tu.phase_margin >= 50.0
    # SIMC formulas on the largest gain
    assert tu.Kp == pytest.approx(tu.tau / (tu.K * (tu.tau_c + tu.theta)))
    assert tu.Ti == pytest.approx(min(tu.tau, 4 * (tu.tau_c + tu.theta)))
    # tau_c is the smallest candidate meeting the margins: the next smaller one fails them
    smaller = tune(P, dt=0.2, tau_c=tu.tau_c / 2)
    assert smaller.gain_margin < 2.5 or smaller.phase_margin < 50.0
    gm, pm = margins(tu.K, tu.tau, tu.Kp, tu.Ti, 0.2)          # at the largest gain
    assert gm == pytest.approx(tu.gain_margin) and pm >= tu.phase_margin


def _pid_step_run(anti_windup: bool, P_max: float = 3.2):
    """Reference step to a contraction that needs ~2.5 W: the output saturates at P_max for
    several seconds on the way."""
    tu = tune(P, dt=0.2)
    pid = PID(tu.Kp, tu.Ti, 0.0, 0.2, 0.0, P_max, anti_windup=anti_windup)
    T, F, r = T_AMB, 0.981, 0.04
    ys, us = [], []
    for _ in range(400):
        y = float(PR.contraction(T, F))
        u = pid.update(r, y)
        ys.append(y)
        us.append(u)
        T = float(PR.step(T, u, T_AMB, 0.2))
    return np.array(ys), np.array(us), r


def test_pid_anti_windup_prevents_overshoot():
    y_aw, u_aw, r = _pid_step_run(True)
    y_no, u_no, _ = _pid_step_run(False)
    assert (u_aw == 3.2).sum() > 20                 # saturated for > 4 s
    over_aw = y_aw.max() - r
    over_no = y_no.max() - r
    assert over_aw < 0.002                           # no windup overshoot
    assert over_no > 0.01                            # the same loop without it overshoots
    assert abs(y_aw[-1] - r) < 1e-4


def test_pid_temperature_guard():
    from tcp_muscle.controllers.pid import make_pid_controller

    c = make_pid_controller(P, use_temperature=True)
    T, F = T_AMB, 0.981
    def ref(t):                                          # beyond T_max: unreachable
        return np.full(np.shape(t), 0.15)

    Tmax_seen = 0.0
    for k in range(600):
        L = float(PR.length(T, F))
        u = c.control(k * 0.2, {"length": L, "T": T}, ref)
        T = float(PR.step(T, u, T_AMB, 0.2))
        Tmax_seen = max(Tmax_seen, T)
    assert Tmax_seen <= 393.15
    assert Tmax_seen > 390.0


# ------------------------------------------------------------------------------ MPC
def test_default_grid_covers_two_time_constants():
    h = default_grid(0.2, tau=PR.tau)
    assert h[0] == 0.2 and h.sum() >= max(24.0, 2 * PR.tau)
    with pytest.raises(ValueError):
        default_grid(0.5)
    with pytest.raises(ValueError):
        MPC(P, grid=[0.2] * 20)                       # 4 s: shorter than 2 tau


def _mpc_model_loop(mpc, ref_fn, n, T0=T_AMB, F=0.981):
    T, Pp = T0, 0.0
    Ts, Ps, ys = [], [], []
    for k in range(n):
        t = k * mpc.s.dt
        res = mpc.solve(T, F, ref_fn(t + mpc.out_times), Pp)
        assert res.status == "ok"
        Pp = res.power
        T = float(PR.step(T, Pp, T_AMB, mpc.s.dt))
        Ts.append(T)
        Ps.append(Pp)
        ys.append(float(PR.contraction(T, F)))
    return np.array(Ts), np.array(Ps), np.array(ys)


def test_mpc_never_exceeds_T_max_on_unreachable_reference():
    mpc = MPC(P)
    Ts, Ps, ys = _mpc_model_loop(mpc, lambda t: np.full(np.shape(t), 0.15), 200)
    assert Ts.max() <= 393.15
    assert Ts.max() > 393.15 - mpc.s.T_margin - 0.05          # rides the (backed-off) limit
    assert Ps.max() == pytest.approx(mpc.s.P_max)


def test_mpc_previews_the_reference():
    mpc = MPC(P)
    # a step 3 s ahead: the MPC starts heating now; a causal controller would wait
    res = mpc.solve(T_AMB + 5, 0.981, np.where(mpc.out_times < 3.0, -0.09, 0.0), 0.0)
    assert res.power > 0.5 * mpc.s.P_max


def test_mpc_soft_limit_starting_above_T_max():
    mpc = MPC(P)
    res = mpc.solve(396.0, 0.981, np.full(mpc.K, 0.1), 3.0)   # already too hot
    assert res.status == "ok"
    assert res.power == pytest.approx(0.0, abs=1e-6)
    assert res.slack_max > 0                                   # the first nodes violate


@pytest.mark.slow
def test_mpc_solvers_agree():
    refs = np.where(np.arange(1, 200) * 0.2 < 5.0, -0.05, 0.02)[:MPC(P).K]
    sols = {}
    for solver in ("gn", "sqpmethod"):
        mpc = MPC(P, solver=solver, max_iter=10, tol=1e-8)
        mpc_ref = np.interp(mpc.out_times, np.arange(1, 200) * 0.2, np.r_[refs, refs[-1:]
                                                                          .repeat(199 - len(refs))])
        sols[solver] = mpc.solve(340.0, 0.981, mpc_ref, 1.0).plan
    assert np.abs(sols["gn"] - sols["sqpmethod"]).max() < 1e-3


def test_mpc_slew_limit():
    mpc = MPC(P, slew=2.0)                                # W/s: 0.4 W per sample
    Ts, Ps, ys = _mpc_model_loop(mpc, lambda t: np.full(np.shape(t), 0.03), 30)
    assert np.abs(np.diff(np.r_[0.0, Ps])).max() <= 0.4 + 1e-6


def test_settings_given_by_the_user_are_not_changed():
    """MPC and EKF work on a copy: overrides and filled-in defaults (P_max) never reach the
    caller's settings object; an unknown setting is named."""
    import dataclasses

    from tcp_muscle.controllers.estimator import EKF, EKFSettings
    from tcp_muscle.controllers.mpc import MPC, MPCSettings
    from tcp_muscle.model import presets

    p = presets.paper_3x3()
    ms, es = MPCSettings(), EKFSettings()
    m0, e0 = dataclasses.asdict(ms), dataclasses.asdict(es)
    mpc = MPC(p, ms, w_du=5e-3)
    ekf = EKF(p, settings=es, q_F=0.02)
    assert mpc.s.w_du == 5e-3 and mpc.s.P_max > 0 and ekf.s.q_F == 0.02
    assert dataclasses.asdict(ms) == m0 and dataclasses.asdict(es) == e0
    with pytest.raises(ValueError, match="'w_dv'"):
        MPC(p, w_dv=1.0)
    with pytest.raises(ValueError, match="'qF'"):
        EKF(p, qF=1.0)


def test_every_controller_setting_has_a_checked_range():
    """A field added to the MPC or estimator settings is checked before any run too: each one
    has a Range (or is named as checked elsewhere), and a value outside it is refused by name."""
    import dataclasses

    from tcp_muscle.controllers.estimator import EKFSettings
    from tcp_muscle.controllers.mpc import MPCSettings
    from tcp_muscle.controllers.settings import EKF_RANGES, MPC_RANGES

    elsewhere = {"dt", "consistency_alpha"}
    for cls, ranges in ((MPCSettings, MPC_RANGES), (EKFSettings, EKF_RANGES)):
        missing = [f.name for f in dataclasses.fields(cls)
                   if f.name not in ranges and f.name not in elsewhere]
        assert missing == [], f"{cls.__name__} fields without a range: {missing}"
    for name, bad in (("gate_persist", 0), ("huber_k", 0.0), ("load_prior_sigma", -1.0),
                      ("gate_sigma", -1.0), ("calibrate_R_ref", 1)):
        with pytest.raises(ValueError, match=name):
            EKFSettings(**{name: bad})
