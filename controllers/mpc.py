"""Nonlinear MPC of the contraction of a TCP muscle under an isotonic (hanging) load.

Problem (one solve per sample, ``dt`` <= 0.2 s)::

    min_{P, s}  sum_j  w_j ((c(T_{j+1}, F) - r(t + t_{j+1})) / y_scale)^2          tracking
              + w_du   sum_j ((P_j - P_{j-1}) / P_max)^2                          move size
              + rho    sum_j s_j                                                  exact L1 penalty
    s.t.  T_{j+1} = step(T_j, P_j + d, T_amb, h_j)    (exact ZOH of the library's thermal ODE;
                                                        d the estimated heat-flow error)
          0 <= P_j <= min(P_max, P_up,j),  |P_j - P_{j-1}| <= slew * h   (optional slew, W/s)
          T_{j+1} <= T_lim,j + s_j,  s_j >= 0          (soft temperature limit)

with ``P_up,j`` (a voltage limit's power, :mod:`.drive`) and ``T_lim,j`` given per call
(default ``T_max - T_margin``; :class:`MPCController` backs it
off by the estimate's uncertainty and caps it at the strain limit's temperature)

and c(T, F) the library's coil equilibrium (:mod:`.prediction`, the unrolled Newton) at the
estimated load F. The control grid is non-uniform (blocked): the first intervals are the sample
time, later ones grow, so the horizon covers >= 2 thermal time constants with few variables
(default: 10 x dt, 5 x 2 dt, 8 x 1 s, 9 x 2 s = 30 s in 32 moves at dt = 0.2 s). The weights
w_j are the interval lengths (a quadrature of the tracking integral). Between nodes the
temperature moves monotonically (first-order response to a constant power), so the node
constraints bound the whole trajectory. The exact penalty ``rho`` is far above the
constraint's multiplier, so the soft limit is met whenever it can be; the slack only keeps the
QP feasible after an estimation error or a disturbance.

Solver (chosen by measurement, ``benchmarks/bench_mpc.py``, on the standard scenario): with
the linear heat loss the thermal model is affine in P, so T(P) is exactly affine and only the
output is nonlinear (with the natural heat loss the temperature rows are linearised along the
plan as well, :meth:`MPC.trajectory_sensitivities`).
The default ``solver="gn"`` is a Gauss-Newton SQP on the condensed problem in the
real-time-iteration form (Diehl, Bock & Schloeder, SIAM J. Control Optim. 43 (2005)
1714-1736): each sample linearises the prediction once along the previous plan shifted by
one sample (:meth:`MPC._linearise`: the contraction's slopes by implicit differentiation of
the equilibrium, :attr:`Prediction.contraction_slopes`), assembles the dense QP in (P, s)
(:meth:`MPC._qp_data`) and solves it with qpOASES, hot-started from the previous sample's
active set. A second iteration follows only a large step (``tol``: max |dP| above 10 % of
P_max, as after a reference or load step; ``max_iter`` = 2): on the standard scenario one
sample in five, and the converged iterations (``max_iter=10, tol=1e-8``, 3-8 per sample)
change the RMSE by 2e-6 of itself (linear and natural heat loss alike); the remaining
linearisation error is that of a plan that is re-linearised one sample later. The same NLP
through CasADi ``sqpmethod`` + qpOASES is ~10x slower per solve (its per-call setup
dominates), IPOPT ~50x slower; all reach the same RMSE (the output nonlinearity is mild).
``solver`` can be "gn", "sqpmethod" or "ipopt" to reproduce the comparison
(``benchmarks/bench_mpc.py`` has the timings).

``solver="c"`` runs the same Gauss-Newton solve in C (the core of the controller FMU,
``fmu_build/cores/controller/mpc_core.c``, through ctypes): the formulas are CasADi's C of this
object's Functions (:mod:`.mpc_codegen`), the NumPy steps of :meth:`MPC.solve` are written
again in C, and the QP is solved by DAQP (Arnstrom, Bemporad & Axehill, IEEE TAC 67 (2022)),
hot-started from the last solution's active set. The settings' scalars (P_max, T_amb, the
weights, the stop rule, ``G_low``) are the solve's run-time data, not compiled in: MPCs of one
model and grid share one host library. DAQP solves these QPs to about 1e-12 W of
the exact KKT solution, qpOASES (with its regularisation) to about 1e-7 W; ``qp="daqp"``
makes the Python solve use DAQP too (the ``daqp`` binding of the same version), which the C
core then equals to about 1e-12 W (``tests/test_mpc_c.py``, ``benchmarks/bench_mpc_c.py``).
"""

from __future__ import annotations

import contextlib
import io
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from tcp_muscle.model import Params, thermal
from tcp_muscle.model.coil import NEWTON_TOL, RESIDUAL_GUARANTEE

from .buffered import BufferedFunction
from .mpc_codegen import DAQP_INF, QP_ITER_LIMIT, SLACK_SCALE
from .prediction import (
    NEWTON_ITERATIONS,
    Prediction,
    exponential_euler_2,
    is_affine,
    prediction,
)
from .settings import (
    MPC_RANGES,
    check_fields,
    check_sample_time,
    default_power_limit,
    with_overrides,
)


def default_grid(dt: float = 0.2, horizon_min: float | None = None,
                 tau: float = 12.0) -> np.ndarray:
    """Interval lengths [s] of the blocked control grid: 10 x dt, 5 x 2 dt, then 1 s and 2 s
    intervals until the horizon covers ``horizon_min`` (default 2.5 thermal time constants,
    at least 24 s)."""
    check_sample_time(dt)
    hmin = max(24.0, 2.5 * tau) if horizon_min is None else float(horizon_min)
    h = [dt] * 10 + [2 * dt] * 5
    one, two = max(1, round(1.0 / dt)) * dt, max(1, round(2.0 / dt)) * dt
    h += [one] * 8
    while sum(h) < hmin - 1e-9:
        h.append(two)
    return np.asarray(h, dtype=float)


@dataclass
class MPCSettings:
    """Tuning of :class:`MPC` (SI units; see the module docstring for the cost)."""

    dt: float = 0.2
    grid: Sequence[float] | None = None
    T_max: float = 393.15
    T_margin: float = 1.5          # least back-off of the limit inside the MPC (estimate and
                                   # transient model error) [K]
    P_max: float | None = None     # default: 1.5 x the power holding T_max at T_amb
    slew: float | None = None      # [W/s], None = no slew limit
    y_scale: float = 2e-3          # contraction error scale [1]
    w_du: float = 2e-3             # move penalty
    rho: float = 1e3               # L1 penalty per K of violation per node
    solver: str = "gn"             # "gn" | "c" | "sqpmethod" | "ipopt"
    max_iter: int = 2              # Gauss-Newton iterations per sample (solver="gn")
    qp: str = "qpoases"            # the QP solver of solver="gn": "qpoases" | "daqp" (the C
                                   # core's, solver="c")
    tol: float = 0.1               # GN stop: max |dP| / P_max (module docstring)
    T_amb: float = 298.15

    def __post_init__(self):
        check_fields(self, MPC_RANGES)      # type, range and shape of every field


@dataclass
class MPCResult:
    power: float
    plan: np.ndarray
    temperatures: np.ndarray
    outputs: np.ndarray
    iterations: int
    solve_time: float
    status: str
    slack_max: float = 0.0


class MPC:
    """Condensed NMPC of contraction (see the module docstring).

    ``solve(T0, F, ref, P_prev)`` takes the current (estimated) temperature [K], load [N], the
    reference at the output points of the horizon ``t + self.out_times`` and the previously
    applied power, and
    returns an :class:`MPCResult`; the plan is kept and shifted for the next warm start.
    """

    def __init__(self, params: Params, settings: MPCSettings | None = None, **kw):
        s = with_overrides(settings or MPCSettings(), kw, "MPC")
        self.s = s
        self.params = params
        self.pred: Prediction = prediction(params)
        if s.P_max is None:
            s.P_max = default_power_limit(params, s.T_max, s.T_amb)
        if not s.P_max > 0:
            raise ValueError(f"P_max = {s.P_max!r} W is out of range; allowed: > 0")
        h = np.asarray(s.grid if s.grid is not None else default_grid(s.dt, tau=self.pred.tau),
                       dtype=float)
        if abs(h[0] - s.dt) > 1e-12:
            raise ValueError("the first control interval must equal the sample time dt")
        if h.sum() < 2 * self.pred.tau - 1e-9:
            raise ValueError(f"horizon {h.sum():.3g} s is shorter than two thermal time "
                             f"constants ({2 * self.pred.tau:.3g} s)")
        m = np.round(h / s.dt).astype(int)
        if np.any(m < 1) or np.any(np.abs(m * s.dt - h) > 1e-9):
            raise ValueError("control intervals must be whole multiples of the sample time dt")
        self.h = m * s.dt
        h = self.h
        self.N = len(h)
        self.M = int(m.sum())
        self.block = np.repeat(np.arange(self.N), m)      # move index of each sample
        self.node_idx = np.cumsum(m) - 1                   # sample index of each block end
        # output (cost) points: every sample for the first 8 s, every 0.4 s to 16 s, then 1 s;
        # each weighted by the time it stands for (a quadrature of the tracking integral)
        ts = s.dt * np.arange(1, self.M + 1)
        keep, last = [], -np.inf
        for i, ti in enumerate(ts):
            spacing = s.dt if ti <= 8.0 + 1e-9 else (0.4 if ti <= 16.0 + 1e-9 else 1.0)
            if ti - last >= spacing - 1e-9 or i == self.M - 1:
                keep.append(i)
                last = ti
        self.out_idx = np.asarray(keep)
        self.K = len(keep)
        self.out_times = ts[self.out_idx]
        self.out_w = np.diff(np.concatenate([[0.0], self.out_times]))
        self.node_times = np.cumsum(h)            # times of T_{j+1} relative to now
        self.move_times = np.concatenate([[0.0], self.node_times[:-1]])  # start of move j
        self._plan: np.ndarray | None = None
        self._lam: dict[bool, np.ndarray | None] = {}
        self.nz = self.pred.n_nodes
        self._zstep = self.pred.state_step(s.dt)
        #: the thermal model is affine (linear heat loss): constant condensed matrices
        self.affine = is_affine(params)
        # zero power cools towards T_amb + d / G_low at most (G_low the smallest secant
        # conductance: the loss is convex in T, so its tangent at ambient)
        self.G_low = self.pred.G if self.affine else float(
            thermal.conductance_at(params, s.T_amb + 0.5, s.T_amb))
        with _quiet_stdout():
            self._build()
            # the first call creates qpOASES' memory (and prints its banner): do it here
            lin = self._linearise(np.full(self.nz, 300.0), 1.0, 300.0, np.zeros(self.N), 0.0)
            for soft, f in self._qp.items():
                f(*self._qp_data(lin, np.zeros(self.N), np.zeros(self.K), 0.0,
                                 np.full(self.N, 390.0), np.full(self.N, s.P_max), soft),
                  np.zeros((2 if soft else 1) * self.N), np.zeros(self._nA[soft]))
        #: the C core (solver "c": :class:`~.mpc_codegen.CoreMPC`), else None
        self._core = None
        if s.solver == "c":
            from .mpc_codegen import CoreMPC

            self._core = CoreMPC(self)
        self._core_restarts = 0

    # ----------------------------------------------------------------------------- model
    def _trajectory(self, z0, u, Tamb, d=0.0):
        """Core temperatures at every sample of the horizon from the node temperatures ``z0``
        (moves held over their blocks; ``d`` the heat-flow disturbance [W] added to every
        move)."""
        z = z0
        Ts = []
        for i in range(self.M):
            z = self._zstep(z, u[int(self.block[i])] + d, Tamb)
            Ts.append(z[0])
        return ca.vertcat(*Ts)

    def trajectory_sensitivities(self, sym: Any = ca.SX) -> ca.Function:
        """``(T, dT/du)``: the core temperatures at every sample of the horizon from ``z0``
        under the moves ``u`` (+ ``d``) by the library's (nonlinear) one-node step, and their
        sensitivities to the moves, for a heat loss that is not affine (whose sensitivities
        change along the plan).

        Only the samples the QP uses are computed (the output points and the block ends; the
        others are zero): one step of :attr:`Prediction.step` from each to the next, within
        one move (block ends are among them), of at most 1 s against a time constant of
        several seconds. The sensitivities follow S_{k+1} = A_k S_k + B_k e_j, with
        A_k = exp(a_k h_k), B_k = (A_k - 1) / (a_k C) the zero-order-hold derivatives of the
        ODE linearised at the start of the step (a_k = df/dT there, CasADi AD of
        :func:`thermal.thermal_rhs`): cheaper than differentiating the step, they agree with
        its derivatives to O(h^2 a' f) and only steer the Gauss-Newton iterations (the
        temperatures themselves are the step's). Two nodes: every sample, by the
        exponential-Euler step of both nodes and its sensitivities
        (:func:`~.prediction.exponential_euler_2`; S a 2 x N matrix, the core's row kept).

        ``sym=casadi.MX``: the same operations with each step a call of the step's Function
        (compact generated C: the C core's ``mpc_lin``) instead of the steps inlined."""
        if self.nz == 2:
            return self._two_node_sensitivities(sym)
        N, p = self.N, self.params
        z, P, Ta, h = ca.SX.sym("z"), ca.SX.sym("P"), ca.SX.sym("Ta"), ca.SX.sym("h")
        a = ca.jacobian(thermal.thermal_rhs(p, z, P, Ta), z)
        Ad = ca.exp(a * h)
        gs = ca.Function("step_sens", [z, P, Ta, h],
                         [self.pred.step(z, P, Ta, h), Ad, (Ad - 1.0) / (a * self.pred.C)])
        z0, u = sym.sym("z0"), sym.sym("u", N)
        Tamb, d = sym.sym("Tamb"), sym.sym("d")
        needed = sorted(set(self.out_idx.tolist()) | set(self.node_idx.tolist()))
        zk = z0
        S = sym(1, N)
        Ts = [sym(1, 1)] * self.M
        rows = [sym(1, N)] * self.M
        last = -1
        for i in needed:
            j = int(self.block[i])
            zk, A, B = gs(zk, u[j] + d, Tamb, (i - last) * self.s.dt)
            S = A * S
            S[0, j] = S[0, j] + B
            Ts[i], rows[i] = zk, S
            last = i
        return ca.Function("trajectory_sens", [z0, u, Tamb, d],
                           [ca.vertcat(*Ts), ca.vertcat(*rows)])

    def linearise_function(self, sym: Any = ca.SX) -> ca.Function:
        """``(z0, T_amb, ub, d) -> (Tb, Gb, To, Go)`` of :meth:`_linearise` for a heat loss that
        is not affine: :meth:`trajectory_sensitivities` (``sym``) at the block ends and the
        output points."""
        oi = self.out_idx.tolist()
        T0x = ca.MX.sym("T0", self.nz)
        Tax, dx = ca.MX.sym("Tamb"), ca.MX.sym("d")
        ubx_ = ca.MX.sym("ub", self.N)
        Tbf, Gf = self.trajectory_sensitivities(sym)(T0x, ubx_, Tax, dx)
        Gf = ca.densify(Gf)
        return ca.Function(
            "linearise", [T0x, Tax, ubx_, dx],
            [ca.densify(v) for v in (Tbf[self.node_idx.tolist()],
                                     Gf[self.node_idx.tolist(), :], Tbf[oi], Gf[oi, :])],
            ["z0", "T_amb", "ub", "d"], ["Tb", "Gb", "To", "Go"])

    def _two_node_sensitivities(self, sym: Any = ca.SX) -> ca.Function:
        N, dt = self.N, self.s.dt
        z0, u = sym.sym("z0", 2), sym.sym("u", N)
        Tamb, d = sym.sym("Tamb"), sym.sym("d")
        zk = z0
        S = sym(2, N)
        Ts, rows = [], []
        step = None
        if sym is ca.MX:          # one step Function, called at every sample
            zs, Ps, Tas = ca.SX.sym("z", 2), ca.SX.sym("P"), ca.SX.sym("Ta")
            step = ca.Function("exp_euler_2_step", [zs, Ps, Tas],
                               list(exponential_euler_2(self.params, zs, Ps, Tas, dt)))
        for i in range(self.M):
            j = int(self.block[i])
            if step is not None:
                zk, E, B = step(zk, u[j] + d, Tamb)
            else:
                zk, E, B = exponential_euler_2(self.params, zk, u[j] + d, Tamb, dt)
            S = ca.mtimes(E, S)
            S[:, j] = S[:, j] + B
            Ts.append(zk[0])
            rows.append(S[0, :])
        return ca.Function("trajectory_sens", [z0, u, Tamb, d],
                           [ca.vertcat(*Ts), ca.vertcat(*rows)])

    def _build(self):
        s, N, K = self.s, self.N, self.K
        w = self.out_w * N / self.h.sum()            # tracking weight (sum N, per second N/H)
        oi = self.out_idx.tolist()
        u = ca.SX.sym("u", N)
        T0, F, Tamb, up = (ca.SX.sym("T0", self.nz), ca.SX.sym("F"), ca.SX.sym("Tamb"),
                           ca.SX.sym("up"))
        dd = ca.SX.sym("d")
        r = ca.SX.sym("r", K)
        Tf = self._trajectory(T0, u, Tamb, dd)       # every sample
        Tt = Tf[self.node_idx.tolist()]              # block ends (constraint nodes)
        dcf = self.pred.contraction.map(K, "serial")
        y = dcf(Tf[oi].T, F).T
        e = (y - r) / s.y_scale
        du = (u - ca.vertcat(up, u[:-1])) / s.P_max
        # the result's trajectory along the final plan (:meth:`_planned_outputs`): the
        # temperatures at the block ends and the output points, the outputs from them
        self._traj_T = BufferedFunction(ca.Function(
            "traj_temperatures", [T0, u, Tamb, dd], [ca.densify(Tt), ca.densify(Tf[oi])]))
        #: the same with each sample's step a call (compact generated C: the C core's)
        T0m, um, Tam, dm = (ca.MX.sym("T0", self.nz), ca.MX.sym("u", N), ca.MX.sym("Tamb"),
                            ca.MX.sym("d"))
        Tfm = self._trajectory(T0m, um, Tam, dm)
        self.traj_temperatures_mx = ca.Function(
            "traj_temperatures", [T0m, um, Tam, dm],
            [ca.densify(Tfm[self.node_idx.tolist()]), ca.densify(Tfm[oi])])
        self._traj_cold = BufferedFunction(dcf)
        slew_rows = s.slew is not None
        # slew: |u_j - u_{j-1}| <= slew * max(dt, h_{j-1})
        if slew_rows:
            dmax = s.slew * np.maximum(s.dt, np.concatenate([[s.dt], self.h[:-1]]))
        # ---- Gauss-Newton condensed QP (variables d = u - ubar, slack sl), assembled in MX
        # from constant matrices: the thermal model is affine, T = phi T0 + Gam u + psi T_amb.
        ztraj = ca.Function("ztraj", [T0, u, Tamb, dd],
                            [ca.jacobian(Tf, T0), ca.jacobian(Tf, u), ca.jacobian(Tf, Tamb)])
        if self.affine:
            z_op, u_op, Ta_op = np.full(self.nz, 300.0), np.ones(N), 300.0
        else:
            # the sensitivities that size the back-off, at a hot operating point
            T_op = s.T_max - 10.0
            z_op, Ta_op = np.full(self.nz, T_op), s.T_amb
            u_op = np.full(N, self.pred.power_for_temperature(T_op, s.T_amb))
        phi, Gamf, psi = (np.asarray(v) for v in ztraj(z_op, u_op, Ta_op, 0.0))
        phi = phi.reshape(self.M, self.nz)
        Gam = Gamf[self.node_idx, :]
        self.Gam = Gam
        # sensitivities of the block-end core temperatures to the initial nodes (N, nz) and
        # to d (N,) (for the back-off tube)
        self.dT_dz0 = phi[self.node_idx, :]
        self.dT_dT0 = self.dT_dz0.sum(axis=1)
        self.dT_dd = Gam.sum(axis=1)
        Dm = np.eye(N) - np.eye(N, k=-1)             # du = (Dm u - e1 up) / P_max
        self._Dm = Dm
        self._w = w
        self._Hdu = 2 * s.w_du * (Dm.T @ Dm) / s.P_max**2
        self._dmax = dmax if slew_rows else None
        # ---- Gauss-Newton: :meth:`_linearise` gives the block-end temperatures and the
        # outputs along a plan with their sensitivities to the moves, :meth:`_qp_data`
        # assembles the condensed QP from them in NumPy, qpOASES solves it (hot-started).
        # The outputs and their slopes: each point's equilibrium continued from the previous
        # linearisation's (two Newton corrections), or solved from the reference state (the
        # first call, or when the continuation's residual is not small enough).
        self._warm = BufferedFunction(self.pred.contraction_continuation().map(K, "serial"))
        # the same continuation for the final plan's outputs, the contraction and the residual
        # only (the slopes and iterates pruned)
        self._traj_warm = BufferedFunction(_values_and_residual(
            self.pred.contraction_continuation()).map(K, "serial"))
        self._cold = BufferedFunction(
            self.pred.contraction_continuation(NEWTON_ITERATIONS).map(K, "serial"))
        self._x_ref = np.tile(np.asarray(self.pred.reference_state)[:, None], (1, K))
        self._path: tuple[np.ndarray, ...] | None = None
        #: how often the continuation fell back to the reference start (diagnostics)
        self.newton_restarts = 0
        if self.affine:
            # T = phi z0 + Gam (u + d) + psi T_amb with constant matrices: the block ends'
            # and the output points' rows (:meth:`_linearise`)
            rows = np.concatenate([self.node_idx, self.out_idx])
            self._affine_rows = (phi[rows, :], Gamf[rows, :], np.asarray(psi).ravel()[rows])
            self._lin = None
        else:
            # the temperatures along the plan ub and their sensitivity to the moves, from the
            # library's (nonlinear) thermal step: Gauss-Newton on the temperatures as well
            self._lin = BufferedFunction(self.linearise_function())
        self._qp = {}
        self._nA = {}
        for soft in (False, True):
            # soft: variables (d, slack), L1 penalty rho * sum(slack); hard: variables d only.
            # With T0 <= T_lim (and no slew limit) the hard QP is feasible (P = 0 cools
            # monotonically) and, the penalty being exact, has the same solution as the soft
            # one at half the size; otherwise the soft QP is solved.
            nv = 2 * N if soft else N
            nA = N * (2 if slew_rows else 1)
            qp = ca.conic("qp_soft" if soft else "qp_hard", "qpoases",
                          {"h": ca.Sparsity.dense(nv, nv), "a": ca.Sparsity.dense(nA, nv)},
                          {"printLevel": "none", "error_on_fail": False, "sparse": False,
                           "hessian_type": "posdef", "enableRegularisation": True})
            names = ("h", "g", "a", "lba", "uba", "lbx", "ubx", "x0", "lam_a0")
            shapes = ((nv, nv), (nv, 1), (nA, nv), (nA, 1), (nA, 1), (nv, 1), (nv, 1),
                      (nv, 1), (nA, 1))
            args = {nm: ca.MX.sym(nm, *sh) for nm, sh in zip(names, shapes, strict=True)}
            sol = qp(**args)
            self._qp[soft] = BufferedFunction(ca.Function(
                "qp", list(args.values()), [sol["x"], sol["lam_a"]], list(names),
                ["x", "lam_a"]))
            self._nA[soft] = nA
        # ---- full NLP for sqpmethod / ipopt
        if s.solver in ("sqpmethod", "ipopt"):
            sl = ca.SX.sym("s", N)
            x = ca.vertcat(u, sl)
            pp = ca.vertcat(T0, F, Tamb, up, dd, r)
            f = ca.sum1(w * e**2) + s.w_du * ca.sumsqr(du) + s.rho * ca.sum1(sl)
            gg = Tt - sl
            self._lbg = [-np.inf] * N
            self._ubg = [s.T_max - s.T_margin] * N
            if slew_rows:
                gg = ca.vertcat(gg, du * s.P_max)
                self._lbg += list(-dmax)
                self._ubg += list(dmax)
            nlp = {"x": x, "p": pp, "f": f, "g": gg}
            if s.solver == "ipopt":
                opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.warm_start_init_point": "yes", "ipopt.tol": 1e-8,
                        "ipopt.mu_init": 1e-3}
            else:
                opts = {"qpsol": "qpoases", "print_time": False, "print_header": False,
                        "print_iteration": False, "print_status": False, "max_iter": 20,
                        "hessian_approximation": "exact", "error_on_fail": False,
                        "qpsol_options": {"printLevel": "none", "error_on_fail": False,
                                          "sparse": False, "enableRegularisation": True}}
            self._nlp = ca.nlpsol("mpc", s.solver, nlp, opts)
            self._lbx = [0.0] * N + [0.0] * N
            self._ubx = [s.P_max] * N + [np.inf] * N
        elif s.solver not in ("gn", "c"):
            raise ValueError(f"solver = {s.solver!r} is unknown; allowed: gn, c, sqpmethod, "
                             "ipopt")

    def _linearise(self, z0: np.ndarray, F: float, Tamb: float, ub: np.ndarray, d: float
                   ) -> tuple[np.ndarray, ...]:
        """The prediction along the plan ``ub`` and its sensitivities to the moves:
        ``(Tb, Gb, y, dy, Go)``: block-end core temperatures [K] (N,) and dTb/du (N, N), the
        outputs [1] (K,), their slopes dc/dT [1/K] (K,) and the output points' dT/du (K, N)."""
        if self._lin is not None:
            Tb, Gb, To, Go = self._lin(z0, Tamb, ub, d)
        else:
            phi, Gam, psi = self._affine_rows
            T = phi @ z0 + Gam @ (ub + d) + psi * Tamb
            N = self.N
            Tb, Gb, To, Go = T[:N], Gam[:N], T[N:], Gam[N:]
        y, dy = self._output_slopes(To, F)
        return Tb, Gb, y, dy, Go

    def _output_slopes(self, To: np.ndarray, F: float) -> tuple[np.ndarray, np.ndarray]:
        """Contraction [1] and dc/dT [1/K] at the output points' temperatures ``To`` [K]
        (:meth:`Prediction.contraction_continuation` from the previous call's equilibria,
        checked against the library's residual guarantee, else from the reference state)."""
        Fv = np.full(self.K, float(F))
        if self._path is not None:
            y, dy, X, ST, SF, res = self._warm(To, Fv, *self._path)
            if np.all(res <= RESIDUAL_GUARANTEE):      # also refuses NaN
                self._path = (To.copy(), Fv, X.copy(), ST.copy(), SF.copy())
                return y, dy
            self.newton_restarts += 1
        zero = np.zeros_like(self._x_ref)
        y, dy, X, ST, SF, _ = self._cold(To, Fv, To, Fv, self._x_ref, zero, zero)
        self._path = (To.copy(), Fv, X.copy(), ST.copy(), SF.copy())
        return y, dy

    def _planned_outputs(self, z0: np.ndarray, ub: np.ndarray, Tamb: float, F: float,
                         d: float, continue_path: bool) -> tuple[np.ndarray, np.ndarray]:
        """The result's trajectory along the plan ``ub``: the block-end core temperatures [K]
        (N,) by the thermal step of every sample, and the contraction [1] (K,) at the output
        points.

        With ``continue_path`` each point's equilibrium is continued from the last
        linearisation's (:meth:`_output_slopes`: the same predictor and two Newton
        corrections, the contraction and residual only). A point keeps it only if its residual
        is within the library's Newton tolerance (:data:`~tcp_muscle.model.coil.NEWTON_TOL`,
        what the cold solve reaches): a residual just inside the looser guarantee
        (:data:`~tcp_muscle.model.coil.RESIDUAL_GUARANTEE`) still moves the contraction by
        about 1e-10, which the result would show. The other points (or NaN) are solved from
        the reference state, once per call counted in :attr:`newton_restarts`. Without
        ``continue_path`` (no linearisation this sample) every point is solved from the
        reference state."""
        Tt, To = (v.copy() for v in self._traj_T(z0, ub, Tamb, d))
        Fv = np.full(self.K, float(F))
        if continue_path and self._path is not None:
            y, res = (v.copy() for v in self._traj_warm(To, Fv, *self._path))
            bad = ~(res <= NEWTON_TOL)                  # also catches NaN
            if not bad.any():
                return Tt, y
            self.newton_restarts += 1
            y[bad] = self._traj_cold(To, Fv)[0][bad]
            return Tt, y
        return Tt, self._traj_cold(To, Fv)[0].copy()

    def _qp_data(self, lin: tuple[np.ndarray, ...], ub: np.ndarray, ref: np.ndarray,
                 P_prev: float, Tlim: np.ndarray, Pu: np.ndarray, soft: bool
                 ) -> tuple[np.ndarray, ...]:
        """The condensed Gauss-Newton QP in the step dP = u - ub (and the slacks if ``soft``)
        from the linearisation ``lin`` = (Tb, Gb, y, dy, Go) along ``ub``: ``(h, g, a, lba,
        uba, lbx, ubx)``, the inputs of :attr:`_qp`."""
        s = self.s
        assert s.P_max is not None
        N = self.N
        Tb, Gb, y, dy, Go = lin
        J = Go * (dy / s.y_scale)[:, None]            # d(tracking error)/dP at the outputs
        wJ = self._w[:, None] * J
        du0 = self._Dm @ ub
        du0[0] -= P_prev                              # the first move's change [W]
        H = 2.0 * (J.T @ wJ) + self._Hdu
        g = 2.0 * (wJ.T @ ((y - ref) / s.y_scale)) + 2.0 * s.w_du * (self._Dm.T @ du0) / s.P_max**2
        A, uba, lba = Gb, Tlim - Tb, np.full(N, -np.inf)
        lbx, ubx = -ub, Pu - ub
        if soft:
            eps_s = 1e-8                              # tiny curvature for the slacks
            H = np.block([[H, np.zeros((N, N))], [np.zeros((N, N)), eps_s * np.eye(N)]])
            g = np.concatenate([g, np.full(N, s.rho)])
            A = np.hstack([Gb, -np.eye(N)])
            lbx = np.concatenate([lbx, np.zeros(N)])
            ubx = np.concatenate([ubx, np.full(N, np.inf)])
        if self._dmax is not None:
            # slew: |u_j - u_{j-1}| <= slew * max(dt, h_{j-1})
            A = np.vstack([A, np.hstack([self._Dm, np.zeros((N, A.shape[1] - N))])])
            uba = np.concatenate([uba, self._dmax - du0])
            lba = np.concatenate([lba, -self._dmax - du0])
        return H, g, A, lba, uba, lbx, ubx

    def _daqp_solve(self, data: tuple[np.ndarray, ...], lam: np.ndarray, soft: bool
                    ) -> tuple[np.ndarray, np.ndarray]:
        """The QP ``data`` of :meth:`_qp_data` by DAQP (``qp="daqp"``, what the C core solves):
        the variables' bounds first, then the rows; the soft QP's slacks in units of
        :data:`SLACK_SCALE`; hot-started from the active set of ``lam`` (the duals of the last
        solution: nonzero = active, negative = at the lower bound). Returns (x, duals), x NaN
        when DAQP fails."""
        import daqp

        H, g, A, lba, uba, lbx, ubx = data
        N = self.N
        if soft:
            sc = SLACK_SCALE
            H = H.copy()
            H[N:, N:] = np.eye(N) * (1e-8 * (sc * sc))
            g = g.copy()
            g[N:] = self.s.rho * sc
            A = A.copy()
            A[:, N:] = np.eye(N) * -sc
        bu = np.minimum(np.concatenate([ubx, uba]), DAQP_INF)
        bl = np.maximum(np.concatenate([lbx, lba]), -DAQP_INF)
        sense = np.where(lam != 0.0, np.where(lam < 0.0, 3, 1), 0).astype(np.intc)
        x, _, flag, info = daqp.solve(np.ascontiguousarray(H), np.ascontiguousarray(g),
                                      np.ascontiguousarray(A), bu, bl, sense,
                                      iter_limit=QP_ITER_LIMIT, eq_reduction=-1)
        if flag < 0:
            return np.full(len(g), np.nan), np.zeros(len(bu))
        return np.asarray(x), np.asarray(info["lam"])

    # ----------------------------------------------------------------------------- solve
    def reset(self):
        if getattr(self, "_core", None) is not None:
            self._core.reset()
            self._core_restarts = 0
        self._plan = None
        self._path = None
        self._lam = {}
        self._nlp_x = None
        self._nlp_lam = None

    def _warm_plan(self, P_prev: float) -> np.ndarray:
        Pu = getattr(self, "_Pu", None)
        assert self.s.P_max is not None          # set by __init__
        cap: float | np.ndarray = self.s.P_max if Pu is None else Pu
        if self._plan is None:
            return np.minimum(np.full(self.N, float(np.clip(P_prev, 0.0, self.s.P_max))), cap)
        # previous plan as a piecewise-constant function of time, shifted by dt
        prev_starts = self.move_times
        t_new = self.move_times + self.s.dt
        idx = np.clip(np.searchsorted(prev_starts, t_new, side="right") - 1, 0, self.N - 1)
        return np.minimum(self._plan[idx], cap)

    def solve(self, T0: float | np.ndarray, F: float, ref: np.ndarray, P_prev: float,
              T_amb: float | None = None, d: float = 0.0,
              T_limit: float | np.ndarray | None = None,
              P_upper: float | np.ndarray | None = None) -> MPCResult:
        """One MPC solve.

        Parameters
        ----------
        T0 : float or ndarray
            Current (estimated) temperature [K]: the core, or every thermal node (core
            first) of a two-node model (a float puts every node at it).
        F : float
            (Estimated) load [N].
        ref : ndarray
            Reference contraction [1] at ``t + self.out_times``.
        P_prev : float
            Previously applied power [W].
        T_amb : float, optional
            Ambient temperature the prediction assumes [K] (default: the settings').
        d : float
            Heat-flow disturbance [W] added to the power over the whole horizon.
        T_limit : float or ndarray of shape (N,), optional
            Temperature limit at each block end [K] (default ``T_max - T_margin``); the
            caller's back-off (estimate uncertainty, strain limit) goes here.
        P_upper : float or ndarray of shape (N,), optional
            Power limit of each move [W] below ``P_max`` (a voltage limit's power at the
            predicted resistance, :mod:`.drive`); default ``P_max``.
        """
        s = self.s
        assert s.P_max is not None        # set by __init__
        Tamb = s.T_amb if T_amb is None else float(T_amb)
        z0 = np.atleast_1d(np.asarray(T0, dtype=float)).ravel()
        if z0.size != self.nz:
            z0 = np.full(self.nz, float(z0[0]))      # every node at the one temperature
        ref = np.asarray(ref, dtype=float).reshape(self.K)
        Tlim = np.broadcast_to(np.asarray(s.T_max - s.T_margin if T_limit is None else T_limit,
                                          dtype=float), (self.N,)).copy()
        d = float(d)
        Pu = np.full(self.N, s.P_max) if P_upper is None else np.clip(
            np.broadcast_to(np.asarray(P_upper, dtype=float), (self.N,)), 0.0, s.P_max)
        self._Pu = Pu
        t0 = time.perf_counter()
        if self._core is not None:
            r = self._core.solve(z0, F, ref, P_prev, Tamb, d, Tlim,
                                 None if P_upper is None else Pu)
            elapsed = time.perf_counter() - t0
            n = self._core.newton_restarts
            self.newton_restarts += n - self._core_restarts
            self._core_restarts = n
            ub = np.array(r.plan)
            self._plan = ub
            return MPCResult(float(r.power), ub.copy(), np.array(r.temperatures),
                             np.array(r.outputs), int(r.iterations), elapsed,
                             "ok" if r.status == 0 else "qp_failed", float(r.slack_max))
        ub = self._warm_plan(P_prev)
        it = 0
        status = "ok"
        if s.solver == "gn":
            # zero power cools monotonically towards T_amb + d / G: the hard QP is feasible
            T_inf = Tamb + d / self.G_low
            soft = s.slew is not None or not (z0.max() <= Tlim.min() and T_inf <= Tlim.min())
            for _attempt in range(2):
                lam = self._lam.get(soft)
                if lam is None:
                    lam = np.zeros(self._nA[soft] + (self.N * (2 if soft else 1)
                                                     if s.qp == "daqp" else 0))
                x0 = np.zeros((2 if soft else 1) * self.N)
                ub = self._warm_plan(P_prev)
                failed = False
                for k in range(1, s.max_iter + 1):
                    it = k
                    lin = self._linearise(z0, F, Tamb, ub, d)
                    Tb, Gam = lin[0], lin[1]
                    data = self._qp_data(lin, ub, ref, P_prev, Tlim, Pu, soft)
                    if s.qp == "daqp":
                        x, lam_a = self._daqp_solve(data, lam, soft)
                    else:
                        x, lam_a = self._qp[soft](*data, x0, lam)
                    dP = x[:self.N].copy()
                    if not np.all(np.isfinite(x)):
                        failed = True
                        break
                    if not soft:
                        # the QP's T rows are exact (affine model): check feasibility
                        Tn = Tb + Gam @ dP
                        if np.any(Tn > Tlim + 1e-6) or np.any(ub + dP < -1e-6) or \
                                np.any(ub + dP > Pu + 1e-6):
                            failed = True
                            break
                    ub = np.clip(ub + dP, 0.0, Pu)
                    lam = lam_a.copy()
                    if np.max(np.abs(dP)) <= s.tol * s.P_max:
                        break
                if failed:
                    self._lam[soft] = None
                    if soft:
                        status = "qp_failed"
                        ub = self._warm_plan(P_prev)
                        break
                    soft = True
                    continue
                self._lam[soft] = lam
                break
        else:
            pp = np.concatenate([z0, [F, Tamb, P_prev, d], ref])
            xg = np.concatenate([ub, np.zeros(self.N)])
            kw = {}
            if getattr(self, "_nlp_lam", None) is not None:
                kw = {"lam_x0": self._nlp_lam[0], "lam_g0": self._nlp_lam[1]}
            quiet = _quiet_stdout() if not getattr(self, "_nlp_called", False) \
                else contextlib.nullcontext()
            ubg = np.asarray(self._ubg, dtype=float).copy()
            ubg[:self.N] = Tlim
            ubx = np.concatenate([Pu, np.full(self.N, np.inf)])
            with quiet:
                sol = self._nlp(x0=xg, p=pp, lbx=self._lbx, ubx=ubx, lbg=self._lbg,
                                ubg=ubg, **kw)
            self._nlp_called = True
            st = self._nlp.stats()
            it = int(st.get("iter_count", 0))
            if not st.get("success", False):
                status = str(st.get("return_status", "failed"))
            x = np.asarray(sol["x"]).ravel()
            if np.all(np.isfinite(x)):
                ub = np.clip(x[:self.N], 0.0, Pu)
                self._nlp_lam = (sol["lam_x"], sol["lam_g"])
        elapsed = time.perf_counter() - t0
        self._plan = ub
        Tt, y = self._planned_outputs(z0, ub, Tamb, F, d, s.solver == "gn")
        return MPCResult(float(ub[0]), ub.copy(), Tt, y, it, elapsed,
                         status, float(max(0.0, np.max(Tt - Tlim))))


def _values_and_residual(f: ca.Function) -> ca.Function:
    """``(T, F, T_prev, F_prev, x_prev, dxdT_prev, dxdF_prev) -> (contraction, residual)``:
    :meth:`Prediction.contraction_continuation` without the outputs a trajectory does not
    need (CasADi drops the slopes' and iterates' operations)."""
    args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    out = f.call(args, True, False)
    return ca.Function("contraction_residual", args,
                       [out[f.index_out("contraction")], out[f.index_out("residual")]],
                       [f.name_in(i) for i in range(f.n_in())], ["contraction", "residual"],
                       {"cse": True})


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (qpOASES prints its licence banner when a solver is created)."""
    import os
    import sys

    try:
        sys.stdout.flush()
    except (AttributeError, OSError, ValueError):
        pass
    fd = 1                       # the C library's stdout, whatever sys.stdout is now
    try:
        import ctypes

        libc = ctypes.CDLL(None)
    except OSError:
        libc = None
    saved = os.dup(fd)
    try:
        # CasADi forwards C++ output to Python's sys.stdout; C code may write fd 1 directly
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(null.fileno(), fd)
            yield
            if libc is not None:
                libc.fflush(None)        # C stdio buffers a pipe: flush into /dev/null
    finally:
        os.dup2(saved, fd)
        os.close(saved)


# ------------------------------------------------------------------------------ controller
@dataclass
class MPCController:
    """MPC + estimator as a loop controller (a :class:`~.protocols.Controller`): sees only
    the measurement dict.

    Each sample: the estimator's ``T``, ``F`` and heat-flow disturbance ``d`` go into the
    prediction; the temperature limit at each block end is

        T_lim_j = min(T_max, T_strain(F + k_sigma std_F)) - max(T_margin, k_sigma sigma_j)

    with ``sigma_j`` the standard deviation of the predicted temperature at node j from the
    estimate's covariance of (T, d) (a chance constraint: the limit holds for the plant with
    the one-sided probability of ``k_sigma`` standard deviations, as far as the covariance
    describes the error) and ``T_strain`` the strain limit (:class:`~.limits.StrainLimit`).

    With a voltage ``drive`` (:class:`~.drive.VoltageDrive`) the MPC still plans in power:
    each move's power is limited by what the voltage limit delivers at the resistance of the
    temperatures predicted for it (the previous plan's, or the estimate, the higher), and the
    first move is applied as the voltage of the model's resistance at the sample's mid-point
    temperature; ``control`` then returns that voltage (:attr:`drive_input` names the input).
    """

    mpc: MPC
    estimator: Any
    name: str = "mpc"
    solve_times: list = field(default_factory=list)
    last: MPCResult | None = None
    P_prev: float = 0.0
    log: list = field(default_factory=list)
    strain: Any = None               # StrainLimit or None
    k_sigma: float = 2.0             # back-off in standard deviations of the prediction
    backoff_horizon: float = 12.0    # [s] prediction time whose uncertainty sizes the tube
    widen_max: float = 3.0           # largest widening of k_sigma while inconsistent [1]
    inconsistent_margin: float = 1.0  # [K] least extra back-off while inconsistent
    inconsistent_max: float = 10.0   # [K] largest extra back-off while inconsistent
    length_excess_max: float = 40.0  # [K] largest back-off by the length's temperature
    drive: Any = None                # VoltageDrive, or None: the plant takes the power

    @property
    def drive_input(self) -> str:
        """The plant input :meth:`control` returns: ``"P_heat"`` [W] or ``"V"`` [V]."""
        return "P_heat" if self.drive is None else self.drive.input_name

    def reset(self):
        self.mpc.reset()
        self.solve_times.clear()
        self.log.clear()
        self.P_prev = 0.0

    def temperature_limits(self, est: dict) -> tuple[np.ndarray, float]:
        """(limit at each block end [K], the strain limit's temperature [K] or inf)."""
        s = self.mpc.s
        cov = est.get("cov")
        # the tube grows with the prediction time up to backoff_horizon, then stays: an error
        # of d shows in the measured length within about a time constant and is re-planned
        j = np.minimum(np.arange(self.mpc.N),
                       int(np.searchsorted(self.mpc.node_times, self.backoff_horizon)))
        j = np.minimum(j, self.mpc.N - 1)
        a, g = self.mpc.dT_dT0[j], self.mpc.dT_dd[j]
        ctd = est.get("cov_Td")
        czd = est.get("cov_zd")
        if czd is not None and czd.shape[0] == self.mpc.nz + 1:
            # rows: the thermal nodes (core first), then d
            v = np.hstack([self.mpc.dT_dz0[j], g[:, None]])
            var = np.einsum("ij,jk,ik->i", v, czd, v)
        elif ctd is not None:
            var = a * a * ctd[0, 0] + 2 * a * g * ctd[0, 1] + g * g * ctd[1, 1]
        elif cov is None:
            var = (a * est.get("std_T", 0.0)) ** 2
        elif cov.shape[0] >= 3:
            var = a * a * cov[0, 0] + 2 * a * g * cov[0, 2] + g * g * cov[2, 2]
        else:
            var = a * a * cov[0, 0]
        k = self.k_sigma
        if not est.get("consistent", True):
            # the measurements contradict the model: its covariance understates the error
            k *= min(math.sqrt(max(est.get("inconsistency", 1.0), 1.0)), self.widen_max)
        back = np.maximum(s.T_margin, k * np.sqrt(np.maximum(var, 0.0)))
        if not est.get("consistent", True):
            # and by the size of the disagreement itself (a bias, which no covariance holds)
            back = back + min(max(self.inconsistent_margin,
                                  float(est.get("inconsistency_K", 0.0))), self.inconsistent_max)
        if est.get("wary", False):
            # once the measurements have contradicted the model, also respect the temperature
            # the length implies under the reference load, when it is the higher one (a
            # thermometer on the surface or lagging reads low; the length follows the core)
            back = back + min(max(float(est.get("length_temperature_excess", 0.0)), 0.0),
                              self.length_excess_max)
        T_cap = s.T_max
        T_strain = math.inf
        if self.strain is not None:
            F_hi = max(est["F"], 0.0) + self.k_sigma * est.get("std_F", 0.0)
            T_strain = self.strain.temperature(F_hi)
            # below ambient nothing helps: keep the limit at ambient (zero power)
            T_cap = min(T_cap, max(T_strain, self.strain.T_low))
        return T_cap - back, T_strain

    def control(self, t: float, meas: dict, reference: Callable[[np.ndarray], np.ndarray],
                T_amb: float | None = None) -> float:
        est = self.estimator.update(meas)
        ref = reference(t + self.mpc.out_times)
        Tlim, T_strain = self.temperature_limits(est)
        d = float(est.get("d", 0.0))
        z = est.get("z", est["T"])
        F_hat = max(est["F"], 0.0)
        P_upper = c_hat = None
        if self.drive is not None:
            c_hat = float(self.mpc.pred.contraction(est["T"], F_hat))
            T_plan = np.full(self.mpc.N, float(est["T"]))
            if self.last is not None:
                T_plan = np.maximum(T_plan, self.last.temperatures)
            P_upper = self.drive.power_cap(T_plan, c_hat)
        res = self.mpc.solve(z, F_hat, ref, self.P_prev, T_amb, d=d, T_limit=Tlim,
                             P_upper=P_upper)
        self.solve_times.append(res.solve_time)
        self.last = res
        P = float(np.clip(res.power, 0.0, self.mpc.s.P_max))
        if not math.isfinite(P):
            P = 0.0
        u = P
        if self.drive is not None:
            # the model's resistance at the sample's mid-point temperature
            T_mid = 0.5 * (float(est["T"]) + float(res.temperatures[0]))
            u, P = self.drive.voltage(P, T_mid, c_hat)
        self.estimator.predict(P, T_amb)
        self.P_prev = P
        self.log.append({"T_est": est["T"], "F_est": est["F"], "d_est": d,
                         "std_T": est.get("std_T", math.nan), "T_limit": float(Tlim[0]),
                         "T_strain": T_strain, "status": res.status,
                         "consistent": bool(est.get("consistent", True)), "P": P,
                         "u": u})
        return u
