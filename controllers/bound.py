"""The best tracking any controller can reach under the same limits: an offline optimum.

Given the reference, the load schedule and the limits (0 <= P <= P_max, T <= T_max), solve the
whole run as one nonlinear program over the sample-and-hold power sequence (the samples of
:func:`~tcp_muscle.experiments.loop.run_loop`, dt each), with the exact temperature and no
estimation error::

    min_P  sum_k (c(T_k, F_k) - r(t_k))^2          k = 0 .. n-1 (the metric's samples)
    s.t.   T_{k+1} = step(T_k, P_k, T_amb, dt),  T_0 given,  0 <= P_k <= P_max,  T_k <= T_max
           P_k R(T_k, c(T_k, F_k)) <= V_max^2          (a voltage-driven muscle, optional)

with ``c`` and ``step`` the controllers' prediction Functions (:mod:`.prediction`, i.e. the
library's equilibrium and thermal ODE) and R the heater's resistance
(:func:`tcp_muscle.model.electrical.resistance`). A voltage limit caps the power at
V_max^2 / R, which falls as the muscle warms; it is imposed at each sample's start
temperature, the lower one of the sample while heating, when the cap binds (so it is a
relaxation: the bound stays a lower bound). Its RMSE is a lower bound for the RMSE of
:func:`~tcp_muscle.experiments.loop.summarize` on the noise-free plant:

* ``load="clairvoyant"``: the load schedule is known in advance (a bound for every controller,
  even one told about load changes).
* ``load="causal"`` (default): the load is known only from the instant it changes: the run is
  solved with the load believed constant, the plan is applied up to the next change, then
  re-solved from the state reached with the new load, and so on. This is the best a
  controller can do that previews the reference but learns of a load change the moment it
  happens (the situation of ``tcp-muscle track``, whose controllers are not told).

The NLP is sparse (temperatures and powers are both variables; the output Function is mapped
over the samples) and solved by IPOPT with exact derivatives; a 240 s run at dt = 0.2 s takes
a few seconds.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tcp_muscle.model import Params, electrical

from .drive import check_voltage_limit
from .limits import strain_temperature
from .prediction import prediction
from .schedule import load_at
from .settings import check_sample_time, default_power_limit

LOAD_MODES = ("causal", "clairvoyant")


@dataclass
class Bound:
    """Result of :func:`tracking_bound`: ``rmse`` [1] and the optimal trajectories on the
    sample grid ``time`` [s] (``T`` [K] and ``contraction`` [1] at the samples, ``P`` [W] held
    from each sample)."""

    rmse: float
    time: np.ndarray
    reference: np.ndarray
    contraction: np.ndarray
    T: np.ndarray
    P: np.ndarray
    load: str


def _strain_caps(params: Params, F: np.ndarray, T_low: float, T_max: float) -> np.ndarray:
    """[K] for each sample k >= 1, the highest temperature the library's strain limit allows
    under the load of that sample and of the one before (both hang at that temperature: the
    state just before and just after a load change); ``T_max`` where the limit does not bind.
    A load that not even ``T_low`` carries gets no cap (a relaxation: no controller keeps that
    plant alive, the bound stays a lower bound)."""
    cache: dict[float, float] = {}

    def cap(f: float) -> float:
        if f not in cache:
            Ts = strain_temperature(params, f, T_low, T_max, tol=1e-4)
            cache[f] = T_max if not math.isfinite(Ts) else min(T_max, Ts)
        return cache[f]

    F = np.asarray(F, dtype=float)
    return np.array([min(cap(float(F[k])), cap(float(F[k - 1]))) for k in range(1, len(F))]
                    + [cap(float(F[-1]))])


def _solve(pr, t, r, F, T0, T_amb, dt, P_max, T_max, P_guess, V_max=None, T_cap=None):
    n = len(t)
    opti = ca.Opti()
    P = opti.variable(n)
    T = opti.variable(n + 1)
    step = pr.step.map(n)
    out = pr.contraction.map(n)
    opti.subject_to(T[0] == T0)
    opti.subject_to(T[1:] == step(T[:-1].T, P.T, T_amb, dt).T)
    opti.subject_to(opti.bounded(0.0, P, P_max))
    opti.subject_to(T[1:] <= (T_max if T_cap is None else ca.DM(T_cap)))
    y = out(T[:-1].T, ca.DM(F).T).T
    if V_max is not None:
        R = electrical.resistance(pr.params, T[:-1], y)
        opti.subject_to(P * R <= V_max**2)
    scale = 1e-2                                   # contraction error scale for conditioning
    opti.minimize(ca.sumsqr((y - ca.DM(r)) / scale))
    Tg = [T0]
    for k in range(n):
        Tg.append(min(float(pr.step(Tg[-1], P_guess[k], T_amb, dt)),
                      T_max if T_cap is None else float(T_cap[k])))
    opti.set_initial(P, P_guess)
    opti.set_initial(T, np.asarray(Tg))
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "max_iter": 1000, "tol": 1e-10, "sb": "yes",
                 "bound_relax_factor": 0.0})
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            sol = opti.solve()
        except RuntimeError as e:
            raise RuntimeError(f"tracking bound: IPOPT failed ({e})") from None
    return np.asarray(sol.value(P)).ravel(), np.asarray(sol.value(T)).ravel(), \
        np.asarray(sol.value(y)).ravel()


def tracking_bound(params: Params, reference, duration: float, dt: float = 0.2,
                   load: float = 0.981, load_steps: Sequence[tuple[float, float]] = (),
                   T_max: float = 393.15, P_max: float | None = None, T_amb: float = 298.15,
                   T0: float | None = None, mode: str = "causal",
                   V_max: float | None = None, strain: bool = True) -> Bound:
    """Lower bound on the tracking RMSE of any controller (see the module docstring).

    Parameters
    ----------
    params : Params
    reference : callable
        r(t) [1] on a time array [s] (a :class:`~.scenarios.Reference`).
    duration, dt : float
        Run length and sample time [s]; the metric's samples are ``k dt``, k < duration/dt.
    load, load_steps : float, sequence of (time [s], load [N])
        Initial hanging load [N] and its changes.
    T_max, P_max, T_amb, T0 : float
        Temperature limit [K], power limit [W] (default 1.5 x the power holding T_max),
        ambient [K] and initial temperature [K] (default ambient).
    mode : {"causal", "clairvoyant"}
        Whether load changes are known only when they happen, or in advance.
    V_max : float, optional
        Voltage limit [V] of a voltage-driven muscle (module docstring); default none.
    strain : bool
        Respect the library's strain limit (``strain_limit`` of ``params``): at each sample
        the temperature stays at or below the highest one the loads of that sample and of the
        one before allow (the plant refuses a state beyond it, so every controller that keeps
        the run alive does the same; imposed at the samples only, a relaxation).

    Returns
    -------
    Bound
    """
    if mode not in LOAD_MODES:
        raise ValueError(f"mode = {mode!r} is unknown; allowed: {', '.join(LOAD_MODES)}")
    check_sample_time(dt)
    n = int(round(duration / dt))
    if n < 1:
        raise ValueError(f"duration = {duration!r} s is shorter than one sample ({dt} s)")
    if V_max is not None:
        V_max = check_voltage_limit(V_max)
    pr = prediction(params)
    if P_max is None:
        P_max = default_power_limit(params, T_max, T_amb)
    T_start = T_amb if T0 is None else float(T0)
    t = dt * np.arange(n)
    r = np.asarray(reference(t), dtype=float)
    steps = sorted((float(a), float(b)) for a, b in load_steps)
    F_true = np.array([load_at(x, float(load), steps) for x in t])
    P_guess = np.full(n, 0.5 * P_max)
    # the cap of T at samples 1..n (T[0] is given)
    F_next = np.array([load_at(x, float(load), steps) for x in dt * np.arange(n + 1)])
    cap_all = _strain_caps(params, F_next, min(T_amb, params.T_ref), T_max)[:n] if strain \
        else None
    if mode == "clairvoyant":
        P, T, _ = _solve(pr, t, r, F_true, T_start, T_amb, dt, P_max, T_max, P_guess, V_max,
                         cap_all)
    else:
        # re-solve at every load change with the load then hanging believed constant
        cuts = [0] + sorted({int(math.ceil(ts / dt - 1e-9)) for ts, _ in steps
                             if 0 < ts / dt < n}) + [n]
        P, T = np.empty(n), np.empty(n + 1)
        T[0] = T_start
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            Fk = np.full(n - a, F_true[a])
            # believed constant: the cap of the load now hanging
            cap_k = None
            if cap_all is not None:
                # (not below passive cooling from the state reached: a load that arrives
                # with the muscle too hot for it is re-planned as soon as it can be)
                cool = [float(T[a])]
                for _ in range(n - a):
                    cool.append(float(pr.step(cool[-1], 0.0, T_amb, dt)))
                cap_k = np.maximum(np.full(n - a, _strain_caps(
                    params, np.array([F_true[a], F_true[a]]), min(T_amb, params.T_ref),
                    T_max)[0]), np.asarray(cool[1:]) + 1e-6)
            Pa, Ta, _ = _solve(pr, t[a:], r[a:], Fk, T[a], T_amb, dt, P_max, T_max, P_guess[a:],
                               V_max, cap_k)
            P[a:b], T[a + 1:b + 1] = Pa[:b - a], Ta[1:b - a + 1]
            P_guess[b:] = Pa[b - a:]
    y = np.array([float(pr.contraction(T[k], F_true[k])) for k in range(n)])
    rmse = float(np.sqrt(np.mean((y - r) ** 2)))
    return Bound(rmse, t, r, y, T[:n], P, mode)
