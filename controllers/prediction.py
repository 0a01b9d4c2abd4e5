"""The controllers' prediction model, built from the library so that the controller, the
estimator and the FMU share one source of truth.

* Thermal part: :func:`tcp_muscle.model.thermal.thermal_rhs` (the lumped capacitance),
  stepped under a zero-order hold (:func:`thermal_step`): exactly for the ``linear`` heat loss
  (the ODE is affine in T), by one classical Runge-Kutta step for the ``natural`` one (one
  node).
* Output: the isotonic coil equilibrium written as an **unrolled fixed-iteration Newton** on the
  library's residual and analytic Jacobian (:func:`tcp_muscle.model.coil.residual_jacobian`,
  :func:`~tcp_muscle.model.coil.solve3`) from the unloaded reference state
  ``(0, theta_c0, R_c0)``. For ``paper_3x3`` the error in contraction against
  :func:`~tcp_muscle.model.coil.coil_equilibrium` after k iterations over T in [298, 400] K,
  F in [0, 2] N is 4e-2, 1.3e-3, 1.6e-6, 2.1e-12 for k = 1..4 and 1.6e-13 (round-off) from
  k = 5 on; :data:`NEWTON_ITERATIONS` = 6 keeps one iteration of margin for other presets.
  The result is an explicit SX expression, so CasADi AD gives exact derivatives
  dcontraction/dT and dcontraction/dF (to the Newton tolerance) for the MPC and the EKF.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import expm

from tcp_muscle.model import Params, section_constants, thermal
from tcp_muscle.model.coil import (
    length_sensitivity_of,
    residual_jacobian,
    solve3,
    state_sensitivity_of,
)
from tcp_muscle.model.section import rope_thermal_strains

from .limits import params_key

#: Unrolled Newton iterations (see the module docstring for the convergence table).
NEWTON_ITERATIONS = 6
#: Newton iterations of :meth:`Prediction.contraction_continuation` from a predicted start.
CONTINUATION_ITERATIONS = 2


def contraction_expr(p: Params, T, F, iterations: int = NEWTON_ITERATIONS, start=None):
    """Contraction (L0 - L(T, F)) / L0 [1] as an expression in ``T`` [K] and ``F`` [N].

    Works on CasADi SX/MX symbols and on floats. Also returns the Newton iterate
    ``(eps_r, theta_c, R_c)`` and the final scaled residual (a 3-tuple). ``start`` is the
    first iterate (default: the unloaded reference state).
    """
    c = section_constants(p)
    eth, tth, e2 = rope_thermal_strains(c, T)
    x = (0.0, p.coil_angle, p.coil_radius) if start is None else tuple(start)
    for _ in range(iterations):
        r, J, _ = residual_jacobian(c, x[0], x[1], x[2], F, eth, tth, e2, xp=ca)
        dx = solve3(J, r)
        x = (x[0] - dx[0], x[1] - dx[1], x[2] - dx[2])
    r, _, _ = residual_jacobian(c, x[0], x[1], x[2], F, eth, tth, e2, xp=ca)
    length = c.length_rope * (1.0 + x[0]) * ca.sin(x[1])
    return (c.L0 - length) / c.L0, x, r


@dataclass(frozen=True)
class Prediction:
    """CasADi Functions of one parameter set.

    ``contraction(T, F)``, ``length(T, F)``, ``residual(T, F)`` (max |scaled residual|),
    ``contraction_slopes(T, F)`` (the contraction and its partial derivatives dc/dT [1/K] and
    dc/dF [1/N] by implicit differentiation at the Newton iterate,
    :func:`~tcp_muscle.model.coil.length_sensitivity_of`: the derivatives of the equilibrium
    itself, at the cost of one more residual evaluation where differentiating the unrolled
    iterations costs about as much again as the iterations),
    ``step(T, P, T_amb, h)`` (exact ZOH step of the thermal ODE over ``h`` [s]) and the
    constants ``L0`` [m], ``C`` [J/K], ``G`` [W/K], ``tau`` [s].
    """

    params: Params
    contraction: ca.Function
    contraction_slopes: ca.Function
    length: ca.Function
    residual: ca.Function
    step: ca.Function
    L0: float
    C: float
    G: float
    tau: float

    def power_for_temperature(self, T: float, T_amb: float) -> float:
        """Steady heating power [W] holding ``T`` at ambient ``T_amb``."""
        return float(thermal.power_for_temperature(self.params, T, T_amb))

    def contraction_continuation(self, iterations: int = CONTINUATION_ITERATIONS
                                 ) -> ca.Function:
        """The equilibrium continued from a neighbouring one (an Euler predictor along the
        implicit-function slopes, then ``iterations`` Newton corrections):

            x_start = x_prev + dx/dT_prev (T - T_prev) + dx/dF_prev (F - F_prev),

        ``(T, F, T_prev, F_prev, x_prev, dxdT_prev, dxdF_prev) -> (contraction, dc/dT, x, dx/dT,
        dx/dF, residual)`` (x the 3-vector (eps_r, theta_c, R_c); residual the largest scaled
        residual at the result, which the caller compares with
        :data:`~tcp_muscle.model.coil.RESIDUAL_GUARANTEE` before trusting it). From the
        reference state (``T_prev = T``, ``F_prev = F``, zero slopes) with
        :data:`NEWTON_ITERATIONS` it is :attr:`contraction` with its slopes and iterate.
        Newton converges quadratically, so from a neighbour a few kelvin away the predictor's
        O(dT^2) start needs two corrections where the reference state needs five.
        """
        key = ("continuation", int(iterations))
        cache = _STEPS.setdefault(id(self), {})
        f = cache.get(key)
        if f is None:
            p = self.params
            c = section_constants(p)
            T, F, Tp, Fp = (ca.SX.sym(n) for n in ("T", "F", "T_prev", "F_prev"))
            xp, sT, sF = (ca.SX.sym(n, 3) for n in ("x_prev", "dxdT_prev", "dxdF_prev"))
            x0 = xp + sT * (T - Tp) + sF * (F - Fp)
            y, x, r = contraction_expr(p, T, F, int(iterations), (x0[0], x0[1], x0[2]))
            dLdT, _ = length_sensitivity_of(c, x, T, F, xp=ca)
            dxdT, dxdF = state_sensitivity_of(c, x, T, F, xp=ca)
            res = ca.fmax(ca.fmax(ca.fabs(r[0]), ca.fabs(r[1])), ca.fabs(r[2]))
            f = ca.Function("contraction_continuation", [T, F, Tp, Fp, xp, sT, sF],
                            [y, -dLdT / c.L0, ca.vertcat(*x), ca.vertcat(*dxdT),
                             ca.vertcat(*dxdF), res],
                            ["T", "F", "T_prev", "F_prev", "x_prev", "dxdT_prev", "dxdF_prev"],
                            ["contraction", "dc_dT", "x", "dxdT", "dxdF", "residual"],
                            {"cse": True})
            cache[key] = f
        return f

    @property
    def reference_state(self) -> tuple[float, float, float]:
        """The unloaded reference state (eps_r, theta_c, R_c) the Newton iterations start
        from."""
        return (0.0, float(self.params.coil_angle), float(self.params.coil_radius))

    def contraction_of_length(self, length):
        """Contraction from a measured length [m]."""
        return (self.L0 - length) / self.L0

    @property
    def n_nodes(self) -> int:
        """Thermal nodes of the model (1, or 2: core and surface)."""
        return int(thermal.n_states(self.params))

    def state_step(self, h: float) -> ca.Function:
        """``z+ = f(z, P, T_amb)``: the ZOH step over ``h`` [s] of every thermal node (``z`` of
        length :attr:`n_nodes`, the core first); for one node the same as :attr:`step`. Two
        nodes: exact (matrix exponential) for the linear heat loss, the exponential-Euler
        step :func:`exponential_euler_2` for the natural one."""
        key = round(float(h), 12)
        cache = _STEPS.setdefault(id(self), {})
        f = cache.get(key)
        if f is None:
            z, P, Ta = ca.SX.sym("z", self.n_nodes), ca.SX.sym("P"), ca.SX.sym("T_amb")
            if self.n_nodes == 1:
                zn = self.step(z[0], P, Ta, float(h))
            elif not is_affine(self.params):
                zn, _, _ = exponential_euler_2(self.params, z, P, Ta, float(h))
            else:
                Ad, bd, ed = state_matrices(self.params, float(h))
                zn = ca.mtimes(ca.DM(Ad), z) + ca.DM(bd) * P + ca.DM(ed) * Ta
            f = ca.Function("state_step", [z, P, Ta], [zn], ["z", "P", "T_amb"], ["z_next"])
            cache[key] = f
        return f


def is_affine(p: Params) -> bool:
    """Whether the thermal model is affine in the temperatures (the ``linear`` heat loss)."""
    return getattr(p, "heat_loss_model", "linear") == "linear"


def check_linear(p: Params) -> None:
    """The exact two-node discretisation (:func:`state_matrices`) needs an affine thermal
    model: ``ValueError`` for one whose heat loss is not."""
    if not is_affine(p) and thermal.n_states(p) != 1:
        raise ValueError(f"heat_loss_model = {p.heat_loss_model!r} with thermal_nodes = "
                         f"{p.thermal_nodes!r}: the exact two-node discretisation needs an "
                         "affine thermal model; allowed: heat_loss_model 'linear'")


def exponential_euler_2(p: Params, z, P, T_amb, h: float):
    """The exponential-Euler step of the two-node :func:`thermal.state_rhs` over ``h`` [s]
    (CasADi symbols or floats), with its sensitivities: ``(z+, d z+/d z, d z+/d P)``,

        z+ = z + J^-1 (exp(h J) - I) f(z),
        d z+/d z ~ exp(h J),   d z+/d P ~ J^-1 (exp(h J) - I) b,

    J = df/dz and b = df/dP at z (CasADi AD of the library's right-hand side). Exact for an
    affine f (the linear heat loss) and second-order accurate otherwise; stable for the stiff
    core-surface mode (tens of milliseconds), which an explicit step of 0.2 s is not. The
    2x2 matrix exponential in closed form: with s = tr(X)/2 and q = (s^2 - det X)^(1/2) (the
    eigenvalues s +- q of X = h J are real and distinct for two nodes coupled by a
    conductance), exp(X) = e^s (cosh(q) I + sinh(q)/q (X - s I)) (Putzer, Am. Math. Monthly
    73 (1966) 2-7)."""
    zs, Ps, Tas = ca.SX.sym("z", 2), ca.SX.sym("P"), ca.SX.sym("Ta")
    fz = ca.vertcat(*thermal.state_rhs(p, [zs[0], zs[1]], Ps, Tas))
    J, b = ca.jacobian(fz, zs), ca.jacobian(fz, Ps)
    X = h * J
    sm = 0.5 * (X[0, 0] + X[1, 1])
    det = X[0, 0] * X[1, 1] - X[0, 1] * X[1, 0]
    q = ca.sqrt(sm * sm - det)
    E = ca.exp(sm) * (ca.cosh(q) * ca.SX.eye(2) + ca.sinh(q) / q * (X - sm * ca.SX.eye(2)))
    adj = ca.vertcat(ca.horzcat(J[1, 1], -J[0, 1]), ca.horzcat(-J[1, 0], J[0, 0]))
    Phi = ca.mtimes(adj / (J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]), E - ca.SX.eye(2))
    step = ca.Function("exp_euler_2", [zs, Ps, Tas],
                       [zs + ca.mtimes(Phi, fz), E, ca.mtimes(Phi, b)])
    return step(z, P, T_amb)


def thermal_step(p: Params, T, P, T_amb, h):
    """Zero-order-hold step of the lumped thermal model over ``h`` [s].

    One node, linear heat loss: :func:`thermal.thermal_rhs`, affine in T (a = df/dT constant,
    taken by CasADi AD of the library function), so T(h) = T + f(T) (exp(a h) - 1) / a
    exactly, for any step length. Natural heat loss (one node): one classical fourth-order
    Runge-Kutta step of :func:`thermal.thermal_rhs` (for ``paper_3x3`` over h = 0.2 s within
    1.1e-5 K of an adaptive integration from ambient to 400 K and 0-5 W; stable for h up to
    2.8 time constants, the controllers' h is at most 0.2 s against about 8 s).
    Two nodes: the lumped equivalent (total heat capacity, core-to-ambient series
    conductance :func:`thermal.conductance`), used where one temperature suffices (the PID's
    model temperature, the tracking bound's initial guess); the MPC and the estimator step
    both nodes (:meth:`Prediction.state_step`).
    """
    if thermal.n_states(p) == 1 and not is_affine(p):
        def f(x):
            return thermal.thermal_rhs(p, x, P, T_amb)

        k1 = f(T)
        k2 = f(T + 0.5 * h * k1)
        k3 = f(T + 0.5 * h * k2)
        k4 = f(T + h * k3)
        return T + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if thermal.n_states(p) == 1:
        Ts = ca.SX.sym("T")
        a = float(ca.evalf(ca.jacobian(thermal.thermal_rhs(p, Ts, 0.0, 0.0), Ts)))
        return T + thermal.thermal_rhs(p, T, P, T_amb) * (ca.exp(a * h) - 1.0) / a
    C, G = thermal.heat_capacity(p), thermal.conductance(p)
    a = -G / C
    return T + (P - G * (T - T_amb)) / C * (ca.exp(a * h) - 1.0) / a


def state_matrices(p: Params, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of :func:`thermal.state_rhs` over ``h`` [s]:
    ``(Ad, bd, ed)`` with z+ = Ad z + bd P + ed T_amb (z the node temperatures [K], P [W]);
    from the matrix exponential of the augmented [[A, b, e], [0, 0, 0]] h, with A, b, e
    CasADi AD of the library's (affine) right-hand side."""
    check_linear(p)
    n = thermal.n_states(p)
    z, P, Ta = ca.SX.sym("z", n), ca.SX.sym("P"), ca.SX.sym("Ta")
    f = ca.vertcat(*thermal.state_rhs(p, [z[i] for i in range(n)], P, Ta))
    jac = ca.Function("thermal_jacobian", [z, P, Ta], [ca.jacobian(f, z), ca.jacobian(f, P),
                                          ca.jacobian(f, Ta)])
    A, b, e = (np.asarray(v, dtype=float) for v in jac(np.full(n, 300.0), 0.0, 300.0))
    M = np.zeros((n + 2, n + 2))
    M[:n, :n], M[:n, n], M[:n, n + 1] = A, b.ravel(), e.ravel()
    E = expm(M * float(h))
    return E[:n, :n], E[:n, n], E[:n, n + 1]


def _build(p: Params) -> Prediction:
    T, F = ca.SX.sym("T"), ca.SX.sym("F")
    y, x, r = contraction_expr(p, T, F)
    c = section_constants(p)
    length = c.length_rope * (1.0 + x[0]) * ca.sin(x[1])
    res = ca.fmax(ca.fmax(ca.fabs(r[0]), ca.fabs(r[1])), ca.fabs(r[2]))
    fc = ca.Function("contraction", [T, F], [y], ["T", "F"], ["contraction"])
    dLdT, dLdF = length_sensitivity_of(c, x, T, F, xp=ca)
    fd = ca.Function("contraction_slopes", [T, F], [y, -dLdT / c.L0, -dLdF / c.L0],
                     ["T", "F"], ["contraction", "dc_dT", "dc_dF"], {"cse": True})
    fl = ca.Function("length", [T, F], [length], ["T", "F"], ["length"])
    fr = ca.Function("residual", [T, F], [res], ["T", "F"], ["residual"])
    P, Ta, h = ca.SX.sym("P"), ca.SX.sym("T_amb"), ca.SX.sym("h")
    tau = thermal.time_constant(p)
    fs = ca.Function("thermal_step", [T, P, Ta, h], [thermal_step(p, T, P, Ta, h)],
                     ["T", "P", "T_amb", "h"], ["T_next"])
    return Prediction(p, fc, fd, fl, fr, fs, c.L0, thermal.heat_capacity(p), thermal.conductance(p),
                      tau)


_CACHE: dict[tuple, Prediction] = {}
_STEPS: dict[int, dict] = {}


def prediction(p: Params) -> Prediction:
    """The :class:`Prediction` of a parameter set, cached by value: equal sets (every field
    equal in type and bits, :func:`.limits.params_key`) share one; a set that cannot be a key
    is cached per object."""
    value_key = params_key(p)
    key = ("value", value_key) if value_key is not None else ("object", id(p))
    pred = _CACHE.get(key)
    if pred is None or (value_key is None and pred.params is not p):
        pred = _build(p)
        if len(_CACHE) > 32:
            _CACHE.clear()
            _STEPS.clear()
        _CACHE[key] = pred
    return pred
