"""The identified muscle as a linear time-invariant model for control design (python-control).

At an operating point (heating power ``P`` [W], load ``F`` [N], ambient ``T_amb`` [K]) the
thermal states sit at their steady state ``x*``; the thermal ODE ``dx/dt = f(x, P, T_amb)``
(:func:`tcp_muscle.model.thermal.state_rhs`) is linearised there by the complex step
(``A = df/dx``, ``B = df/d[P, T_amb]``, exact to rounding), and the length, the coil
equilibrium at the core temperature ``x[0]``, by its sensitivity ``dL/dT``
(:func:`tcp_muscle.model.coil_sensitivity`): outputs ``y = [T, length]`` with
``C = [[1, 0...], [dL/dT, 0...]]``, ``D = 0``. The result is a ``control.StateSpace`` with
named inputs ``P_heat``, ``T_amb`` and outputs ``T``, ``length``; its transfer functions from
the power, DC gains and time constants go into the JSON and the report.
"""

from __future__ import annotations

import math

import numpy as np

from tcp_muscle.model import Params, coil_equilibrium, coil_sensitivity, thermal

#: step of the complex-step derivatives (any tiny step: no subtraction, no cancellation)
_COMPLEX_STEP = 1e-30


def _rhs_slope(p: Params, x: np.ndarray, P: float, Ta: float, dx: np.ndarray, dP: float,
               dTa: float) -> np.ndarray:
    """Directional derivative of the thermal ODE at (x, P, Ta) along (dx, dP, dTa), by the
    complex step (the library's formulas are analytic in their arguments)."""
    h = _COMPLEX_STEP
    z = [complex(v, h * d) for v, d in zip(x, dx, strict=True)]
    f = thermal.state_rhs(p, z, complex(P, h * dP), complex(Ta, h * dTa))
    return np.array([complex(v).imag / h for v in f])


def check_operating_point(power: float, load: float, ambient: float = 298.15) -> None:
    """``ValueError`` naming the value and the range unless power >= 0 W, load >= 0 N and
    ambient > 0 K are finite."""
    for name, v, lo in (("power", power, 0.0), ("load", load, 0.0), ("ambient", ambient, 1.0)):
        if not (math.isfinite(v) and v >= lo):
            raise ValueError(f"operating point {name} = {v:g} is out of range; allowed: "
                             f"[{lo:g}, inf)")


def linearise(p: Params, power: float, load: float, ambient: float):
    """The ``control.StateSpace`` at the operating point and a JSON-ready description.

    Parameters
    ----------
    p : Params
        The (fitted) parameters.
    power, load, ambient : float
        Operating point: heating power [W] (>= 0), load [N] (>= 0), ambient [K].

    Returns
    -------
    (control.StateSpace, dict)
        The model and ``{operating_point, A, B, C, D, time_constants, thermal, length}``
        (``thermal`` and ``length``: numerator and denominator of the transfer function from
        ``P_heat`` in powers of s, and the DC gain [K/W] or [m/W]).
    """
    import control

    check_operating_point(power, load, ambient)
    x0 = np.array([float(v) for v in thermal.steady_state(p, power, ambient)])
    n = x0.size
    A = np.empty((n, n))
    B = np.empty((n, 2))
    for j in range(n):
        A[:, j] = _rhs_slope(p, x0, power, ambient, np.eye(n)[j], 0.0, 0.0)
    B[:, 0] = _rhs_slope(p, x0, power, ambient, np.zeros(n), 1.0, 0.0)
    B[:, 1] = _rhs_slope(p, x0, power, ambient, np.zeros(n), 0.0, 1.0)
    state = coil_equilibrium(p, float(x0[0]), load)
    dLdT, _ = coil_sensitivity(p, state)
    C = np.zeros((2, n))
    C[0, 0], C[1, 0] = 1.0, dLdT
    D = np.zeros((2, 2))
    sys = control.ss(A, B, C, D, inputs=["P_heat", "T_amb"], outputs=["T", "length"])
    eig = np.linalg.eigvals(A)
    taus = sorted((-1.0 / float(np.real(w)) for w in eig if np.real(w) < 0), reverse=True)
    out = dict(operating_point=dict(P_heat=power, F_load=load, T_amb=ambient,
                                    T=x0.tolist(), length=state.length),
               A=A.tolist(), B=B.tolist(), C=C.tolist(), D=D.tolist(), time_constants=taus,
               inputs=["P_heat [W]", "T_amb [K]"], outputs=["T [K]", "length [m]"])
    for key, i, unit in (("thermal", 0, "K/W"), ("length", 1, "m/W")):
        g = control.ss2tf(sys[i, 0])
        num = np.atleast_1d(np.squeeze(g.num[0][0])).tolist()
        den = np.atleast_1d(np.squeeze(g.den[0][0])).tolist()
        out[key] = dict(num=num, den=den, gain=float(np.real(control.dcgain(g))), unit=unit)
    return sys, out


def export(p: Params, power: float, load: float, ambient: float) -> dict:
    """The JSON section ``lti`` with printable ``summary`` lines and report ``markdown``."""
    _, d = linearise(p, power, load, ambient)
    op = d["operating_point"]
    taus = ", ".join(f"{t:.4g}" for t in d["time_constants"])
    d["summary"] = [
        f"LTI model at P_heat {power:g} W, F_load {load:g} N, T_amb {ambient:g} K "
        f"(T {op['T'][0]:.2f} K, length {op['length']:.6g} m): T/P_heat gain "
        f"{d['thermal']['gain']:.4g} K/W, length/P_heat gain {d['length']['gain']:.4g} m/W, "
        f"time constant(s) {taus} s"]
    d["markdown"] = [
        "## Linear model for control (python-control)", "",
        f"Operating point: P_heat = {power:g} W, F_load = {load:g} N, T_amb = {ambient:g} K; "
        f"T = {op['T'][0]:.2f} K, length = {op['length']:.6g} m.", "",
        "| transfer function from P_heat | gain | numerator | denominator |",
        "|---|---|---|---|",
        *(f"| {k} | {d[k]['gain']:.4g} {d[k]['unit']} | "
          f"{', '.join(f'{c:.4g}' for c in d[k]['num'])} | "
          f"{', '.join(f'{c:.4g}' for c in d[k]['den'])} |" for k in ("thermal", "length")),
        "", f"Time constant(s): {taus} s. Rebuild with `control.ss(A, B, C, D)` from the "
        "`lti` entry of fit.json (inputs P_heat [W], T_amb [K]; outputs T [K], length [m])."]
    return d
