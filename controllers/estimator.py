"""Extended (iterated) Kalman filter for the TCP muscle: temperature and an unknown hanging load.

State ``x = (T [K], F [N])``:

* ``T_{k+1} = step(T_k, P_k, T_amb, dt)`` (exact ZOH of the library's thermal ODE) + w_T
* ``F_{k+1} = F_k + w_F`` (random walk: the load may change without the controller being told)

Measurement: the length [m] (as contraction ``(L0 - length)/L0``; noise std ``sigma_length``
/ L0), and optionally the temperature. The output map is the same CasADi prediction
(:mod:`.prediction`) as the MPC's; its Jacobian ``[dc/dT, dc/dF]`` comes from CasADi AD.

Why it is offset-free: the thermal model is trusted (small ``q_T``) while the load is free to
wander (larger ``q_F``), so a persistent mismatch between measured and predicted contraction
at a known power is attributed to the load; with the load estimate in the MPC's prediction the
steady state is reached without offset. The temperature remains observable from the length
alone because the power is known and the thermal dynamics are (here: the plant's own
temperature error decays with the thermal time constant even without correction).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from tcp_muscle.model import Params

from .prediction import prediction
from .settings import with_overrides


@dataclass
class EKFSettings:
    dt: float = 0.2
    sigma_length: float = 1e-5       # [m], measurement noise std of the length
    sigma_T_meas: float = 0.1        # [K], if the temperature is measured
    q_T: float = 0.02                # [K] per sqrt(sample): thermal model error
    q_F: float = 0.01                # [N] per sqrt(sample): load random walk
    P0_T: float = 20.0               # [K] initial std of T
    P0_F: float = 0.05               # [N] initial std of F (the nominal load is told)
    use_temperature: bool = False    # use a measured temperature as well
    iterations: int = 5              # iterated-EKF measurement update
    T_amb: float = 298.15
    F_min: float = 0.0               # keep the load estimate physical
    F_max: float = 5.0
    T_min: float = 240.0
    T_max: float = 450.0


class EKF:
    """Extended Kalman filter (see the module docstring)."""

    def __init__(self, params: Params, T0: float = 298.15, F0: float = 0.981,
                 settings: EKFSettings | None = None, **kw):
        s = with_overrides(settings or EKFSettings(), kw, "EKF")
        self.s = s
        self.pred = prediction(params)
        T, F = ca.SX.sym("T"), ca.SX.sym("F")
        y = self.pred.contraction(T, F)
        self._h = ca.Function("h", [T, F], [y, ca.jacobian(y, ca.vertcat(T, F))])
        P, Ta = ca.SX.sym("P"), ca.SX.sym("Ta")
        Tn = self.pred.step(T, P, Ta, s.dt)
        self._f = ca.Function("f", [T, P, Ta], [Tn, ca.jacobian(Tn, T)])
        self.reset(T0, F0)

    def reset(self, T0: float, F0: float):
        s = self.s
        self.x = np.array([float(T0), float(F0)])
        self.P = np.diag([s.P0_T**2, s.P0_F**2])

    @property
    def estimate(self) -> dict:
        return {"T": float(self.x[0]), "F": float(self.x[1]),
                "std_T": float(np.sqrt(self.P[0, 0])), "std_F": float(np.sqrt(self.P[1, 1]))}

    def update(self, meas: dict) -> dict:
        """Correct with a measurement dict (``length`` [m], optionally ``T`` [K]).

        Iterated EKF update (Gauss-Newton on the measurement equation, ``iterations`` times,
        relinearising at each iterate): a plain EKF linearised at a badly wrong prior
        temperature overshoots and collapses the covariance along the wrong direction, which
        shows as a spurious load estimate while the temperature converges."""
        s = self.s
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
        xi = x0.copy()
        for _ in range(max(1, s.iterations)):
            res, Hs = [], []
            if yc is not None:
                yp, H = self._h(xi[0], max(xi[1], 0.0))
                H = np.asarray(H).ravel()
                res.append(yc - float(yp) - H @ (x0 - xi))
                Hs.append(H)
            if use_T:
                res.append(float(meas["T"]) - xi[0] - (x0[0] - xi[0]))
                Hs.append(np.array([1.0, 0.0]))
            Hm = np.vstack(Hs)
            S = Hm @ self.P @ Hm.T + R
            K = np.linalg.solve(S, Hm @ self.P).T
            xn = x0 + K @ np.asarray(res)
            xn[0] = float(np.clip(xn[0], s.T_min, s.T_max))
            xn[1] = float(np.clip(xn[1], s.F_min, s.F_max))
            done = np.all(np.abs(xn - xi) <= np.array([1e-4, 1e-6]))
            xi = xn
            if done:
                break
        self.x = xi
        IKH = np.eye(2) - K @ Hm
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T        # Joseph form
        return self.estimate

    def predict(self, power: float, T_amb: float | None = None):
        """Propagate over one sample with the applied power [W]."""
        s = self.s
        Ta = s.T_amb if T_amb is None else float(T_amb)
        Tn, A = self._f(self.x[0], power, Ta)
        self.x[0] = float(Tn)
        Fm = np.diag([1.0, 1.0])
        Fm[0, 0] = float(A)
        self.P = Fm @ self.P @ Fm.T + np.diag([s.q_T**2, s.q_F**2])
