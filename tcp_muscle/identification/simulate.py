"""The FMU's equations at a run's time stamps under its measured inputs.

* Temperature: the library's lumped thermal ODE (:func:`tcp_muscle.model.thermal.thermal_rhs`,
  affine in T) stepped exactly under a zero-order hold of the inputs, as the FMU's
  Co-Simulation step and the controllers' prediction do:
  ``T_{k+1} = T_inf,k + (T_k - T_inf,k) exp(-(t_{k+1} - t_k) / tau)`` with
  ``T_inf,k = thermal.steady_temperature(p, P_k, T_amb,k)`` and
  ``tau = thermal.time_constant(p)``. On a uniform time grid the recursion is one linear
  filter (``scipy.signal.lfilter``), otherwise a loop.
* Length: the isotonic coil equilibrium at every sample, vectorised
  (:func:`tcp_muscle.model.coil_equilibrium_batch`).

:func:`simulate_ivp` is the same model with the ODE integrated by
``scipy.integrate.solve_ivp`` segment by segment (the benchmark's baseline).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from tcp_muscle.model import Params, coil_equilibrium_batch, thermal
from tcp_muscle.model.coil import T_MAX, T_MIN

from .data import Run


@dataclass(frozen=True)
class Simulation:
    """Model response of one run: temperature [K] and length [m] at the run's samples."""

    T: np.ndarray
    length: np.ndarray


class TemperatureRangeError(ValueError):
    """The simulated temperature leaves the model's range [T_MIN, T_MAX]."""


def temperature_zoh(p: Params, time: np.ndarray, P_heat: np.ndarray, T_amb: np.ndarray,
                    T0: float) -> np.ndarray:
    """Temperature [K] at ``time`` [s] from ``T0`` [K] under held ``P_heat`` [W], ``T_amb`` [K]
    (exact step of the thermal ODE, see the module docstring)."""
    tau = thermal.time_constant(p)
    T_inf = np.asarray(thermal.steady_temperature(p, P_heat, T_amb), dtype=float)
    h = np.diff(time)
    out = np.empty(time.size)
    out[0] = T0
    if h.size == 0:
        return out
    if np.ptp(h) <= 1e-9 * h[0]:
        # uniform grid: y_j = a y_{j-1} + (1 - a) T_inf,j with y_j = T_{j+1}, y_{-1} = T0
        a = math.exp(-h[0] / tau)
        out[1:], _ = lfilter([1.0 - a], [1.0, -a], T_inf[:-1], zi=[a * T0])
        return out
    a = np.exp(-h / tau)
    T = T0
    for k in range(h.size):
        T = T_inf[k] + (T - T_inf[k]) * a[k]
        out[k + 1] = T
    return out


def simulate(p: Params, run: Run, T0: float) -> Simulation:
    """Temperature and length of ``run`` for parameters ``p`` from initial temperature ``T0``.

    Raises
    ------
    TemperatureRangeError
        The temperature leaves [T_MIN, T_MAX] K.
    TCPModelError
        An equilibrium fails (overload, coil contact, no convergence).
    """
    T = temperature_zoh(p, run.time, run.P_heat, run.T_amb, T0)
    _check_range(T, run)
    b = coil_equilibrium_batch(p, T, run.F_load)
    return Simulation(T, b.length)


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


def simulate_ivp(p: Params, run: Run, T0: float) -> Simulation:
    """:func:`simulate` with the thermal ODE integrated by ``solve_ivp``."""
    T = temperature_ivp(p, run.time, run.P_heat, run.T_amb, T0)
    _check_range(T, run)
    b = coil_equilibrium_batch(p, T, run.F_load)
    return Simulation(T, b.length)
