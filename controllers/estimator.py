"""Extended (iterated) Kalman filter for the TCP muscle: temperature, an unknown hanging load
and an unknown heat-balance error.

State ``x = (T [K], F [N], d [W])``:

* ``T_{k+1} = step(T_k, P_k + d_k, T_amb, dt)`` (exact ZOH of the library's thermal ODE) + w_T,
  with std(w_T) = q_T (+) q_T_rel |T_{k+1} - T_k|: a heat capacity unlike the model's scales
  the rate of change, so the model's error grows with its own step (large in a transient,
  nil at a steady state)
* ``F_{k+1} = F_k + w_F`` (the load may change without the controller being told)
* ``d_{k+1} = d_k + w_d`` (heat-flow disturbance: whatever the model's heat balance misses,
  e.g. a convection coefficient or an ambient temperature that differ from the model's,
  expressed as an extra heating power)

Measurement: the length [m] (as contraction ``(L0 - length)/L0``; noise std
``sigma_length`` / L0), and optionally the temperature. The output map is the same CasADi
prediction (:mod:`.prediction`) as the MPC's; its Jacobian ``[dc/dT, dc/dF]`` comes from
CasADi AD.

What the filter can tell apart (offset-free design, see ``docs/controllers.md``):

* With a temperature measurement, two outputs carry two disturbances: ``d`` is the steady
  error of the heat balance (the measured T against the model's), ``F`` the steady error of
  the length at that temperature. Both are observable in steady state, so the MPC that
  predicts with them is offset-free in contraction *and* in temperature.
* With the length alone, one output cannot carry two steady disturbances: a load error and a
  heat-balance error give the same steady length. They differ in time: a load change moves
  the length within one sample (the isotonic muscle follows its load at once), a heat-balance
  error moves it with the thermal time constant. The filter uses this by keeping the load
  nearly constant (small ``q_F``) except after an innovation that no thermal change could
  produce in one sample (a load jump, detected by a chi-square test on the innovation, which
  reopens the load's variance). A slow drift is then booked to ``d`` (through T), not to the
  load. ``heat_disturbance=False`` gives the two-state filter that books every error to the
  load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tcp_muscle.model import Params

from .prediction import prediction
from .settings import with_overrides


@dataclass
class EKFSettings:
    """Tuning of :class:`EKF` (SI units; standard deviations per sample unless noted)."""

    dt: float = 0.2
    sigma_length: float = 1e-5       # [m], measurement noise std of the length
    sigma_T_meas: float = 0.1        # [K], if the temperature is measured
    q_T: float = 0.02                # [K]: thermal model error
    q_F: float = 0.01                # [N]: load random walk
    q_d: float = 0.004               # [W]: heat-flow disturbance random walk
    q_T_rel: float = 0.0             # [1]: extra T noise per K of the model's own change
    P0_T: float = 20.0               # [K] initial std of T
    P0_F: float = 0.05               # [N] initial std of F (the nominal load is told)
    P0_d: float = 0.3                # [W] initial std of the heat-flow disturbance
    use_temperature: bool = False    # use a measured temperature as well
    heat_disturbance: bool = False   # estimate d (three states) or not (two states)
    jump_sigma: float = 6.0          # innovation (in its std) that counts as a load jump
    jump_F: float = 0.5              # [N] std given back to the load after a detected jump
    iterations: int = 5              # iterated-EKF measurement update
    T_amb: float = 298.15
    F_min: float = 0.0               # keep the load estimate physical
    F_max: float = 20.0
    T_min: float = 240.0
    T_max: float = 450.0
    d_max: float = 20.0              # [W], |d| bound


class EKF:
    """Extended Kalman filter (see the module docstring).

    Parameters
    ----------
    params : Params
        The controller's model of the muscle.
    T0 : float
        Initial temperature guess [K].
    F0 : float
        Initial (told) load [N].
    settings : EKFSettings, optional
        Tuning; keyword overrides apply to a copy.
    """

    def __init__(self, params: Params, T0: float = 298.15, F0: float = 0.981,
                 settings: EKFSettings | None = None, **kw):
        s = with_overrides(settings or EKFSettings(), kw, "EKF")
        self.s = s
        if not (math.isfinite(s.q_T_rel) and s.q_T_rel >= 0):
            raise ValueError(f"q_T_rel = {s.q_T_rel!r} is out of range; allowed: [0, inf)")
        self.pred = prediction(params)
        self.n = 3 if s.heat_disturbance else 2
        T, F = ca.SX.sym("T"), ca.SX.sym("F")
        y = self.pred.contraction(T, F)
        self._h = ca.Function("h", [T, F], [y, ca.jacobian(y, ca.vertcat(T, F))])
        P, Ta = ca.SX.sym("P"), ca.SX.sym("Ta")
        Tn = self.pred.step(T, P, Ta, s.dt)
        self._f = ca.Function("f", [T, P, Ta], [Tn, ca.jacobian(Tn, T), ca.jacobian(Tn, P)])
        self.jumps: list[int] = []
        self._k = 0
        self.reset(T0, F0)

    def reset(self, T0: float, F0: float, d0: float = 0.0) -> None:
        """Restart from ``T0`` [K], ``F0`` [N] and heat-flow disturbance ``d0`` [W]."""
        s = self.s
        self.x = np.array([float(T0), float(F0), float(d0)])[:self.n]
        self.P = np.diag([s.P0_T**2, s.P0_F**2, s.P0_d**2][:self.n])
        self.jumps = []
        self._k = 0

    @property
    def estimate(self) -> dict:
        """``T`` [K], ``F`` [N], ``d`` [W] with their standard deviations and the covariance
        ``cov`` (rows T, F[, d])."""
        d = float(self.x[2]) if self.n == 3 else 0.0
        sd = float(np.sqrt(self.P[2, 2])) if self.n == 3 else 0.0
        return {"T": float(self.x[0]), "F": float(self.x[1]), "d": d,
                "std_T": float(np.sqrt(self.P[0, 0])), "std_F": float(np.sqrt(self.P[1, 1])),
                "std_d": sd, "cov": self.P.copy()}

    def update(self, meas: dict) -> dict:
        """Correct with a measurement dict (``length`` [m], optionally ``T`` [K]).

        Iterated EKF update (Gauss-Newton on the measurement equation, ``iterations`` times,
        relinearising at each iterate): a plain EKF linearised at a badly wrong prior
        temperature overshoots and collapses the covariance along the wrong direction, which
        shows as a spurious load estimate while the temperature converges. Before the update,
        an innovation larger than ``jump_sigma`` of its standard deviation reopens the load's
        variance (``jump_F``): a load jump."""
        s = self.s
        self._k += 1
        yc = None
        if meas.get("length") is not None and np.isfinite(meas["length"]):
            yc = (self.pred.L0 - float(meas["length"])) / self.pred.L0
        elif meas.get("contraction") is not None and np.isfinite(meas["contraction"]):
            yc = float(meas["contraction"])
        use_T = s.use_temperature and meas.get("T") is not None and np.isfinite(meas["T"])
        Rs = []
        if yc is not None:
            Rs.append((s.sigma_length / self.pred.L0) ** 2)
        if use_T:
            Rs.append(s.sigma_T_meas**2)
        if not Rs:
            return self.estimate
        R = np.diag(Rs)
        x0 = self.x.copy()
        if yc is not None and s.jump_sigma > 0:
            yp, H = self._h(x0[0], max(x0[1], 0.0))
            H = np.r_[np.asarray(H).ravel(), np.zeros(self.n - 2)]
            S = float(H @ self.P @ H) + Rs[0]
            if abs(yc - float(yp)) > s.jump_sigma * np.sqrt(S):
                self.P[1, 1] += s.jump_F**2
                self.jumps.append(self._k)
        xi = x0.copy()
        K = Hm = None
        for _ in range(max(1, s.iterations)):
            res, Hs = [], []
            if yc is not None:
                yp, H = self._h(xi[0], max(xi[1], 0.0))
                H = np.r_[np.asarray(H).ravel(), np.zeros(self.n - 2)]
                res.append(yc - float(yp) - H @ (x0 - xi))
                Hs.append(H)
            if use_T:
                res.append(float(meas["T"]) - xi[0] - (x0[0] - xi[0]))
                Hs.append(np.r_[1.0, np.zeros(self.n - 1)])
            Hm = np.vstack(Hs)
            S = Hm @ self.P @ Hm.T + R
            K = np.linalg.solve(S, Hm @ self.P).T
            xn = x0 + K @ np.asarray(res)
            xn[0] = float(np.clip(xn[0], s.T_min, s.T_max))
            xn[1] = float(np.clip(xn[1], s.F_min, s.F_max))
            if self.n == 3:
                xn[2] = float(np.clip(xn[2], -s.d_max, s.d_max))
            done = np.all(np.abs(xn - xi)[:2] <= np.array([1e-4, 1e-6]))
            xi = xn
            if done:
                break
        self.x = xi
        assert K is not None and Hm is not None     # the loop ran at least once
        IKH = np.eye(self.n) - K @ Hm
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T        # Joseph form
        return self.estimate

    def predict(self, power: float, T_amb: float | None = None) -> None:
        """Propagate over one sample with the applied power [W] at ambient ``T_amb`` [K]."""
        s = self.s
        Ta = s.T_amb if T_amb is None else float(T_amb)
        d = self.x[2] if self.n == 3 else 0.0
        Tn, A, B = self._f(self.x[0], power + d, Ta)
        # a heat capacity unlike the model's scales the rate of change: its error grows
        # with the model's own step
        qT = math.hypot(s.q_T, s.q_T_rel * abs(float(Tn) - self.x[0]))
        self.x[0] = float(Tn)
        Fm = np.eye(self.n)
        Fm[0, 0] = float(A)
        if self.n == 3:
            Fm[0, 2] = float(B)
        self.P = Fm @ self.P @ Fm.T + np.diag([qT**2, s.q_F**2, s.q_d**2][:self.n])
