"""The FMU's equations at a run's time stamps under its measured inputs.

* Temperature: the library's lumped thermal ODE (:func:`tcp_muscle.model.thermal.thermal_rhs`,
  affine in T) stepped exactly under a zero-order hold of the inputs, as the FMU's
  Co-Simulation step and the controllers' prediction do:
  ``T_{k+1} = a_k T_k + (1 - a_k) U_k``, ``a_k = exp(-(t_{k+1} - t_k) / tau)``, with ``U_k``
  the steady temperature ``thermal.steady_temperature(p, P, T_amb)`` of the interval's inputs
  and ``tau = thermal.time_constant(p)``. On a uniform time grid the recursion is one linear
  filter (``scipy.signal.lfilter``), otherwise a loop.
* Intersample timing (:func:`held_power`): the power the muscle receives is the logged column
  shifted by a switching delay ``d`` [s], ``P(t) = P_log(t - d)`` (``d < 0``: the switch came
  before the sample that shows it, as with a logger not synchronised with the switch). An
  interval holding a switch at ``t_k + f h_k`` receives ``P_a`` for ``f h_k`` and ``P_b`` for
  the rest; the exact step then uses ``U_k = w T_inf(P_a) + (1 - w) T_inf(P_b)`` with
  ``w = exp(-(1 - f) h_k / tau) (1 - exp(-f h_k / tau)) / (1 - a_k)``. Exact switching times
  given in the file (two rows at one time stamp) are sample times themselves.
* Ambient drift: ``T_amb(t) = T_amb,log(t) + r (t - t_0)`` with ``r`` [K/s]. Its exact step
  adds ``r (t_k - t_0) + r (h_k / (1 - a_k) - tau)`` to ``U_k`` (the response to a ramp lags
  it by ``tau``).
* Length: the isotonic coil equilibrium at every sample, vectorised
  (:func:`tcp_muscle.model.coil_equilibrium_batch`).

* Two linear nodes (``thermal_nodes = "two"``, :func:`temperature_modal`): the ODE is
  linear, ``dx/dt = A x + b(P, T_amb)``, with ``A`` the Jacobian of
  :func:`tcp_muscle.model.thermal.state_rhs` (exact by central differences, the right-hand side
  being affine) and the steady state ``x_inf = thermal.steady_state(p, P, T_amb)``. In the
  modal coordinates ``z = V^-1 x`` of ``A = V diag(lambda) V^-1`` every mode is a first-order
  lag with ``tau_i = -1/lambda_i`` towards ``V^-1 x_inf``: each is stepped exactly as above
  (the same switch weights and ramp terms, the ramp entering through ``V^-1 dx_inf/dT_amb``).
* The natural-convection heat loss (``heat_loss_model = "natural"``, nonlinear):
  :func:`temperature_rk4` integrates ``thermal.state_rhs`` with classical fixed-step
  Runge-Kutta 4 (steps of at most a third of the fastest time constant, at least one per part
  of an interval) as one CasADi map over the samples, under the same held inputs, switching
  delay and drift. The map is built once with the thermal parameters as symbols and reused
  for every evaluation of a fit. Fixed steps keep the residuals a smooth function of the
  parameters (finite-difference Jacobians).
* The core temperature (``x[0]``) carries the mechanics and is the measured ``T``.

:func:`simulate_ivp` is the same model with the ODE integrated by
``scipy.integrate.solve_ivp`` segment by segment (the benchmark's baseline and an independent
check of the exact step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.signal import lfilter

from tcp_muscle.model import Params, TCPModelError, coil_equilibrium_batch, thermal
from tcp_muscle.model.coil import T_MAX, T_MIN

from .data import Run


@dataclass(frozen=True)
class Simulation:
    """Model response of one run: (core) temperature [K] and length [m] at the run's samples,
    the surface temperature [K] of a two-node model (else ``None``) and the contraction [1]
    (``None`` when the simulator did not give it)."""

    T: np.ndarray
    length: np.ndarray
    T_surface: np.ndarray | None = None
    contraction: np.ndarray | None = None
    T_core: np.ndarray | None = None       # the core when ``T`` is another node's reading


class TemperatureRangeError(ValueError):
    """The simulated temperature leaves the model's range [T_MIN, T_MAX]."""


def held_power(run: Run, delay: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The power each sample interval receives under a switching delay ``delay`` [s].

    Returns
    -------
    P_a, P_b : numpy.ndarray
        Power [W] at the start and at the end of each interval ``[t_k, t_{k+1})`` (N - 1).
    f : numpy.ndarray
        Fraction of the interval [1] at which ``P_a`` switches to ``P_b`` (1 when it does
        not switch). An interval holding more than one switch gets its last one.
    """
    t, P = run.time, run.P_heat
    N = t.size
    if delay == 0.0:
        return P[:-1], P[:-1], np.ones(N - 1)
    i_a = np.clip(np.searchsorted(t, t[:-1] - delay, side="right") - 1, 0, N - 1)
    i_b = np.clip(np.searchsorted(t, t[1:] - delay, side="left") - 1, 0, N - 1)
    Pa, Pb = P[i_a], P[i_b]
    h = np.diff(t)
    f = np.where(Pa != Pb, np.clip((t[i_b] + delay - t[:-1]) / h, 0.0, 1.0), 1.0)
    return Pa, Pb, f


def temperature_zoh(p: Params, time: np.ndarray, P_heat: np.ndarray, T_amb: np.ndarray,
                    T0: float, *, P_end: np.ndarray | None = None,
                    switch: np.ndarray | None = None, drift: float = 0.0) -> np.ndarray:
    """Temperature [K] at ``time`` [s] from ``T0`` [K] under held ``P_heat`` [W], ``T_amb`` [K]
    (exact step of the thermal ODE, see the module docstring).

    ``P_heat`` has one entry per sample (the last is unused) or per interval; ``P_end`` and
    ``switch`` (per interval) describe a switch inside an interval (:func:`held_power`);
    ``drift`` [K/s] is a linear ambient drift from ``time[0]``.
    """
    tau = thermal.time_constant(p)
    G = thermal.conductance(p)
    h = np.diff(time)
    n = h.size
    out = np.empty(time.size)
    out[0] = T0
    if n == 0:
        return out
    Ta = np.asarray(T_amb, dtype=float)[:n]
    Pa = np.asarray(P_heat, dtype=float)[:n]
    a = np.exp(-h / tau)
    U = Ta + Pa / G
    if P_end is not None and switch is not None:
        f = np.asarray(switch, dtype=float)
        w = np.exp(-(1.0 - f) * h / tau) * (1.0 - np.exp(-f * h / tau)) / (1.0 - a)
        U = Ta + (w * Pa + (1.0 - w) * np.asarray(P_end, dtype=float)) / G
    if drift != 0.0:
        U = U + drift * (time[:-1] - time[0]) + drift * (h / (1.0 - a) - tau)
    if np.ptp(h) <= 1e-9 * h[0]:
        # uniform grid: y_j = a y_{j-1} + (1 - a) U_j with y_j = T_{j+1}, y_{-1} = T0
        a0 = float(a[0])
        out[1:], _ = lfilter([1.0 - a0], [1.0, -a0], U, zi=[a0 * T0])
        return out
    T = T0
    for k in range(n):
        T = a[k] * T + (1.0 - a[k]) * U[k]
        out[k + 1] = T
    return out


def is_exact(p: Params) -> bool:
    """Whether the exact step applies: one thermal node with the linear heat loss."""
    return p.thermal_nodes == "one" and p.heat_loss_model == "linear"


def _first_order(a: np.ndarray, U: np.ndarray, z0: float, uniform: bool) -> np.ndarray:
    """``z_{k+1} = a_k z_k + (1 - a_k) U_k`` from ``z0`` (N - 1 steps): ``lfilter`` on a
    uniform grid, else a loop."""
    out = np.empty(U.size + 1)
    out[0] = z0
    if uniform:
        a0 = float(a[0])
        out[1:], _ = lfilter([1.0 - a0], [1.0, -a0], U, zi=[a0 * z0])
        return out
    z = z0
    for k in range(U.size):
        z = a[k] * z + (1.0 - a[k]) * U[k]
        out[k + 1] = z
    return out


def _rhs_array(p: Params, x: np.ndarray, P: float, Ta: float) -> np.ndarray:
    return np.array([float(v) for v in thermal.state_rhs(p, list(x), P, Ta)])


def temperature_modal(p: Params, time: np.ndarray, P_a: np.ndarray, T_amb: np.ndarray,
                      T0: float, *, P_end: np.ndarray | None = None,
                      switch: np.ndarray | None = None, drift: float = 0.0) -> np.ndarray:
    """States [K] (N x n_states) of a linear thermal structure (one or two nodes) from every
    node at ``T0``, stepped exactly mode by mode (module docstring); inputs as
    :func:`temperature_zoh`."""
    if p.heat_loss_model != "linear":
        raise ValueError(f"heat_loss_model = {p.heat_loss_model!r}: the modal step needs the "
                         "linear heat loss; use temperature_rk4")
    n = thermal.n_states(p)
    x0 = np.array(thermal.initial_state(p, T0), dtype=float)
    A = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        A[:, j] = (_rhs_array(p, x0 + e, 0.0, T0) - _rhs_array(p, x0 - e, 0.0, T0)) / 2.0
    lam, V = np.linalg.eig(A)
    lam, V = np.real(lam), np.real(V)
    Vinv = np.linalg.inv(V)
    h = np.diff(time)
    N = h.size
    Ta = np.asarray(T_amb, dtype=float)[:N]
    Pa = np.asarray(P_a, dtype=float)[:N]
    Pb = Pa if P_end is None else np.asarray(P_end, dtype=float)[:N]
    f = np.ones(N) if switch is None else np.asarray(switch, dtype=float)
    za = Vinv @ np.array(thermal.steady_state(p, Pa, Ta), dtype=float).reshape(n, -1)
    zb = za if P_end is None else Vinv @ np.array(thermal.steady_state(p, Pb, Ta),
                                                   dtype=float).reshape(n, -1)
    ramp = Vinv @ np.ones(n)               # d x_inf / d T_amb = 1 at every node (linear)
    z0 = Vinv @ x0
    uniform = N > 0 and float(np.ptp(h)) <= 1e-9 * float(h[0])
    Z = np.empty((n, N + 1))
    for i in range(n):
        tau = -1.0 / lam[i]
        a = np.exp(-h / tau)
        w = np.exp(-(1.0 - f) * h / tau) * (1.0 - np.exp(-f * h / tau)) / (1.0 - a)
        U = w * za[i] + (1.0 - w) * zb[i]
        if drift != 0.0:
            U = U + ramp[i] * drift * ((time[:-1] - time[0]) + h / (1.0 - a) - tau)
        Z[i] = _first_order(a, U, float(z0[i]), uniform)
    return (V @ Z).T


#: thermal parameters the RK4 map takes as symbols (the others are built into it)
SYMBOLIC = ("specific_heat", "h_conv", "surface_factor", "convection_factor", "emissivity",
            "core_fraction", "internal_conductance")
_THERMAL_NAMES: dict[tuple, tuple[str, ...]] = {}


class _Reads:
    """``p`` seen through a recorder of the attribute names the thermal model reads."""

    def __init__(self, p: Params) -> None:
        object.__setattr__(self, "_p", p)
        object.__setattr__(self, "names", set())

    def __getattr__(self, name: str) -> Any:
        self.names.add(name)
        return getattr(self._p, name)


def thermal_names(p: Params) -> tuple[str, ...]:
    """The parameters the thermal model of ``p``'s options reads (the cache keys of the
    thermal response and of the RK4 map), found by evaluating every thermal function this
    module calls (right-hand side, steady state, conductance, time constants) on a recorder
    of ``p``'s attributes; cached on the options (the text-valued fields), which are the only
    branches on the parameters' values that change what is read."""
    opts = tuple((f.name, getattr(p, f.name)) for f in fields(p)
                 if isinstance(getattr(p, f.name), str))
    hit = _THERMAL_NAMES.get(opts)
    if hit is not None:
        return hit
    r: Any = _Reads(p)
    T = p.T_ref + 20.0
    try:
        x = thermal.initial_state(r, T)
        thermal.state_rhs(r, [T + 5.0 * i for i in range(len(x))], 0.1, p.T_ref)
        thermal.steady_state(r, 0.1, p.T_ref)
        thermal.conductance(r)
        thermal.time_constants(r)
        thermal.time_constant(r)
    except (ArithmeticError, ValueError, TCPModelError):
        # a recording cut short is incomplete: every parameter, not cached
        return tuple(f.name for f in fields(p))
    names = tuple(f.name for f in fields(p) if f.name in r.names)
    _THERMAL_NAMES[opts] = names
    return names


_MAPS: dict[tuple, object] = {}


def _rk4_map(p: Params, n: int, m: int, N: int, split: bool = True):
    """The CasADi map of ``N`` RK4 interval steps (``m`` sub-steps per part of an interval;
    one part when no interval holds a switch, ``split=False``) for the structure of ``p``,
    with the :data:`SYMBOLIC` parameters and the drift as inputs; cached."""
    import casadi as ca

    key = (tuple((name, getattr(p, name)) for name in thermal_names(p)
                 if name not in SYMBOLIC), n, m, N, split)
    if key in _MAPS:
        return _MAPS[key]
    theta = ca.SX.sym("theta", len(SYMBOLIC) + 1)
    proxy: Any = SimpleNamespace(**{f.name: getattr(p, f.name) for f in fields(p)})
    for i, name in enumerate(SYMBOLIC):
        setattr(proxy, name, theta[i])
    drift = theta[len(SYMBOLIC)]
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", 6)           # P_a, P_b, f, T_amb at the interval's start, h, t - t0
    Pa_, Pb_, f_, Ta_, h_, t_ = (u[i] for i in range(6))

    def rhs(y, P, tt):
        return ca.vertcat(*thermal.state_rhs(proxy, [y[i] for i in range(n)], P,
                                             Ta_ + drift * tt))

    y = x
    parts = ((Pa_, 0.0, f_ * h_), (Pb_, f_ * h_, (1.0 - f_) * h_)) if split else ((Pa_, 0.0, h_),)
    for P, t_start, dur in parts:
        hh = dur / m
        for j in range(m):
            tt = t_ + t_start + j * hh
            k1 = rhs(y, P, tt)
            k2 = rhs(y + 0.5 * hh * k1, P, tt + 0.5 * hh)
            k3 = rhs(y + 0.5 * hh * k2, P, tt + 0.5 * hh)
            k4 = rhs(y + hh * k3, P, tt + hh)
            y = y + hh / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("thermal_step", [x, u, theta], [y])
    fmap = step.mapaccum("thermal_run", N, [0], [0])
    if len(_MAPS) > 16:
        _MAPS.clear()
    _MAPS[key] = fmap
    return fmap


def temperature_rk4(p: Params, time: np.ndarray, P_a: np.ndarray, T_amb: np.ndarray,
                    T0: float, *, P_end: np.ndarray | None = None,
                    switch: np.ndarray | None = None, drift: float = 0.0) -> np.ndarray:
    """Thermal states [K] (N x n_states) at ``time`` from every node at ``T0`` under the held
    inputs of :func:`temperature_zoh` (fixed-step RK4 of ``thermal.state_rhs``, module
    docstring); any thermal structure."""
    n = thermal.n_states(p)
    h = np.diff(time)
    N = h.size
    out = np.empty((time.size, n))
    out[0] = thermal.initial_state(p, T0)
    if N == 0:
        return out
    Pb = P_a if P_end is None else P_end
    f = np.ones(N) if switch is None else np.asarray(switch, dtype=float)
    fastest = float(min(thermal.time_constants(p)))
    m = max(1, math.ceil(float(np.max(h)) / (fastest / 3.0)))
    fmap = _rk4_map(p, n, m, N, split=bool(np.any(f < 1.0)))
    U = np.vstack([np.asarray(P_a, dtype=float)[:N], np.asarray(Pb, dtype=float)[:N], f,
                   np.asarray(T_amb, dtype=float)[:N], h, time[:-1] - time[0]])
    theta = [float(getattr(p, name)) for name in SYMBOLIC] + [drift]
    X = fmap(out[0], U, theta)
    out[1:] = np.asarray(X, dtype=float).T
    return out


_THERMAL_CACHE: dict[tuple, tuple] = {}
#: thermal results kept (a fit's Jacobian columns of mechanical parameters reuse them)
THERMAL_CACHE_SIZE = 64


def thermal_response(p: Params, run: Run, T0: float, delay: float = 0.0,
                     drift: float = 0.0) -> tuple[np.ndarray, np.ndarray | None]:
    """Core and (two nodes) surface temperature [K] of ``run`` (the thermal part of
    :func:`simulate`), cached on the thermal parameters: the coil's mechanical parameters do not
    enter it."""
    key = (id(run), tuple((name, getattr(p, name)) for name in thermal_names(p)),
           float(T0), float(delay), float(drift))
    hit = _THERMAL_CACHE.get(key)
    if hit is not None and hit[0] is run:
        return hit[1], hit[2]
    Pa, Pb, f = held_power(run, delay)
    if is_exact(p):
        T = temperature_zoh(p, run.time, Pa, run.T_amb, T0, P_end=Pb, switch=f, drift=drift)
        surface = None
    else:
        integrate = temperature_modal if p.heat_loss_model == "linear" else temperature_rk4
        X = integrate(p, run.time, Pa, run.T_amb, T0, P_end=Pb, switch=f, drift=drift)
        T, surface = X[:, 0], (X[:, 1] if X.shape[1] > 1 else None)
    if len(_THERMAL_CACHE) >= THERMAL_CACHE_SIZE:
        _THERMAL_CACHE.clear()
    _THERMAL_CACHE[key] = (run, T, surface)
    return T, surface


def simulate(p: Params, run: Run, T0: float, *, delay: float = 0.0,
             drift: float = 0.0, stride: int = 1) -> Simulation:
    """Temperature and length of ``run`` for parameters ``p`` from initial temperature ``T0``
    [K], with a switching delay ``delay`` [s] and an ambient drift ``drift`` [K/s]; with
    ``stride`` > 1 at every ``stride``-th sample only (the temperature still integrated over
    every sample interval).

    Raises
    ------
    TemperatureRangeError
        The temperature leaves [T_MIN, T_MAX] K.
    TCPModelError
        An equilibrium fails (overload, coil contact, no convergence).
    """
    T, surface = thermal_response(p, run, T0, delay, drift)
    _check_range(T, run)
    if stride > 1:
        T, surface = T[::stride], (None if surface is None else surface[::stride])
    b = coil_equilibrium_batch(p, T, run.F_load[::stride])
    return Simulation(T, b.length, surface, b.contraction)


def _check_range(T: np.ndarray, run: Run) -> None:
    bad = np.flatnonzero((T < T_MIN) | (T > T_MAX))
    if bad.size:
        i = int(bad[0])
        raise TemperatureRangeError(f"{run.name}: the simulated temperature {T[i]:.6g} K at "
                                    f"t = {run.time[i]:g} s is outside the model's range "
                                    f"[{T_MIN}, {T_MAX}] K")


def temperature_ivp(p: Params, time: np.ndarray, P_heat: np.ndarray, T_amb: np.ndarray,
                    T0: float, rtol: float = 1e-10, atol: float = 1e-8) -> np.ndarray:
    """:func:`temperature_zoh` by ``scipy.integrate.solve_ivp`` (RK45) over each interval of
    constant inputs, sampled at ``time`` (the baseline of the benchmark)."""
    from scipy.integrate import solve_ivp

    out = np.empty(time.size)
    out[0] = T0
    change = np.flatnonzero((np.diff(P_heat) != 0) | (np.diff(T_amb) != 0)) + 1
    edges = [0, *change.tolist(), time.size - 1]
    T = T0
    for i0, i1 in zip(edges[:-1], edges[1:], strict=True):
        if i1 <= i0:
            continue
        P, Ta = float(P_heat[i0]), float(T_amb[i0])
        sol = solve_ivp(lambda _t, y, P=P, Ta=Ta: thermal.thermal_rhs(p, y, P, Ta),
                        (time[i0], time[i1]), [T], t_eval=time[i0:i1 + 1], rtol=rtol,
                        atol=atol)
        out[i0:i1 + 1] = sol.y[0]
        T = float(sol.y[0, -1])
    return out


def simulate_ivp(p: Params, run: Run, T0: float, *, delay: float = 0.0,
                 drift: float = 0.0) -> Simulation:
    """:func:`simulate` with the thermal ODE integrated by ``solve_ivp`` (no delay, no drift:
    other values are refused)."""
    if delay != 0.0 or drift != 0.0:
        raise ValueError(f"simulate_ivp models neither a switching delay ({delay:g} s) nor an "
                         f"ambient drift ({drift:g} K/s); use simulate")
    T = temperature_ivp(p, run.time, run.P_heat, run.T_amb, T0)
    _check_range(T, run)
    b = coil_equilibrium_batch(p, T, run.F_load)
    return Simulation(T, b.length, None, b.contraction)
