"""The controllers' prediction model, built from the library so that the controller, the
estimator and the FMU share one source of truth.

* Thermal part: :func:`tcp_muscle.model.thermal.thermal_rhs` (the lumped capacitance),
  stepped exactly under a zero-order hold (:func:`thermal_step`; the ODE is affine in T).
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

from tcp_muscle.model import Params, section_constants, thermal
from tcp_muscle.model.coil import residual_jacobian, solve3
from tcp_muscle.model.section import rope_thermal_strains

#: Unrolled Newton iterations (see the module docstring for the convergence table).
NEWTON_ITERATIONS = 6


def contraction_expr(p: Params, T, F, iterations: int = NEWTON_ITERATIONS):
    """Contraction (L0 - L(T, F)) / L0 [1] as an expression in ``T`` [K] and ``F`` [N].

    Works on CasADi SX/MX symbols and on floats. Also returns the Newton iterate
    ``(eps_r, theta_c, R_c)`` and the final scaled residual (a 3-tuple).
    """
    c = section_constants(p)
    eth, tth, e2 = rope_thermal_strains(c, T)
    x = (0.0, p.coil_angle, p.coil_radius)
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
    ``step(T, P, T_amb, h)`` (exact ZOH step of the thermal ODE over ``h`` [s]) and the
    constants ``L0`` [m], ``C`` [J/K], ``G`` [W/K], ``tau`` [s].
    """

    params: Params
    contraction: ca.Function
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

    def contraction_of_length(self, length):
        """Contraction from a measured length [m]."""
        return (self.L0 - length) / self.L0


def thermal_step(p: Params, T, P, T_amb, h):
    """Exact zero-order-hold step of :func:`thermal.thermal_rhs` over ``h`` [s].

    The right-hand side f(T) is affine in T (a = df/dT constant, taken by CasADi AD of the
    library function), so T(h) = T + f(T) (exp(a h) - 1) / a exactly, for any step length.
    """
    Ts = ca.SX.sym("T")
    a = float(ca.evalf(ca.jacobian(thermal.thermal_rhs(p, Ts, 0.0, 0.0), Ts)))
    return T + thermal.thermal_rhs(p, T, P, T_amb) * (ca.exp(a * h) - 1.0) / a


def _build(p: Params) -> Prediction:
    T, F = ca.SX.sym("T"), ca.SX.sym("F")
    y, x, r = contraction_expr(p, T, F)
    c = section_constants(p)
    length = c.length_rope * (1.0 + x[0]) * ca.sin(x[1])
    res = ca.fmax(ca.fmax(ca.fabs(r[0]), ca.fabs(r[1])), ca.fabs(r[2]))
    fc = ca.Function("contraction", [T, F], [y], ["T", "F"], ["contraction"])
    fl = ca.Function("length", [T, F], [length], ["T", "F"], ["length"])
    fr = ca.Function("residual", [T, F], [res], ["T", "F"], ["residual"])
    P, Ta, h = ca.SX.sym("P"), ca.SX.sym("T_amb"), ca.SX.sym("h")
    tau = thermal.time_constant(p)
    fs = ca.Function("thermal_step", [T, P, Ta, h], [thermal_step(p, T, P, Ta, h)],
                     ["T", "P", "T_amb", "h"], ["T_next"])
    return Prediction(p, fc, fl, fr, fs, c.L0, thermal.heat_capacity(p), thermal.conductance(p),
                      tau)


_CACHE: dict[int, Prediction] = {}


def prediction(p: Params) -> Prediction:
    """The :class:`Prediction` of a parameter set (cached per ``Params`` object)."""
    pred = _CACHE.get(id(p))
    if pred is None or pred.params is not p:
        pred = _build(p)
        if len(_CACHE) > 32:
            _CACHE.clear()
        _CACHE[id(p)] = pred
    return pred
