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
``sigma_length`` / L0), and optionally the temperature, or the heater's resistance R [Ohm]
(self-sensing, ``use_resistance``: noise std ``sigma_R_meas``). The output map is the same
CasADi prediction (:mod:`.prediction`) as the MPC's; its Jacobian ``[dc/dT, dc/dF]`` is the
implicit-function derivative of the equilibrium (``Prediction.contraction_slopes``). The
resistance's measurement model is the library's
:func:`tcp_muscle.model.electrical.resistance` at the core temperature and the model's
contraction, R(T, c(T, F)): its contraction term makes R depend on the load as well, and
its Jacobian ``[dR/dT, dR/dF]`` (the chain rule through c) carries both. The temperature is
then read from R through that model (the filter's update inverts it, as
:func:`~tcp_muscle.model.electrical.temperature_from_resistance` does for a known
contraction).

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

The sensors as they sit (``docs/controllers.md``, "Sensors as they sit on a rig"): a told
``sensor_delay`` keeps the state at the time of the latest measurement and brings it forward
with the stored powers; ``T_sensor_lag`` and ``T_sensor_at`` add the thermometer's lagged
reading and the surface node of a two-node model to the state
(:class:`~.thermal_model.ThermalModel`); ``length_sensor_lag`` adds the length sensor's
lagged contraction ``c_s`` (``tau dc_s/dt = c(T, F) - c_s``, :func:`length_lag_weights`) as
the last state, which the length then measures (with no lag told the state is as above).
The innovations are tested over a window
(:class:`~.consistency.InnovationMonitor`); while inconsistent, the offending channel's noise
is rescaled (covariance matching) and the estimate carries ``consistent``,
``inconsistency_K`` and, once wary, the temperature the length implies under the reference
load, for the controllers' back-off.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tcp_muscle.model import Params, electrical

from .buffered import BufferedFunction
from .consistency import InnovationMonitor
from .prediction import prediction
from .settings import EKF_RANGES, check_fields, with_overrides
from .thermal_model import ThermalModel


def innovation_gate() -> ca.Function:
    """The robust weight of one measurement's innovation, as a CasADi Function (the code a
    generated filter runs is this one).

    Inputs ``r`` (innovation, measured minus predicted, in the channel's unit), ``S`` (its
    predicted variance), ``run`` (signed count of the consecutive samples before this one whose
    innovation was gated, positive for positive innovations), ``gate`` [std], ``k`` [std]
    (Huber threshold) and ``n`` (samples that make a run persistent). With ``nu = r /
    sqrt(S)``:

    * a non-finite ``r`` (a lost sample) has weight 0 and ``r0 = 0``;
    * ``|nu| > gate`` is gated: weight 0 (an isolated outlier), unless it continues a run of the
      same sign to ``n`` samples (a persistent change: a load step, an unmodelled delay), which
      is then weighted as below;
    * otherwise the Huber weight ``w = min(1, k / |nu|)``.

    Outputs ``sw = sqrt(w)`` (the measurement row and innovation are scaled by it: the same
    update as the noise variance ``R / w``, and a nil update at ``w = 0``), ``r0`` (the
    innovation, 0 when not finite), ``nis = nu^2``, ``run_next`` (the updated count) and
    ``rejected`` (1 when the sample was gated as an outlier).
    """
    r, S, run, gate, k, n = (ca.SX.sym(v) for v in ("r", "S", "run", "gate", "k", "n"))
    valid = ca.logic_and(ca.fabs(r) < ca.inf, S > 0)
    r0 = ca.if_else(valid, r, 0.0)
    nu = r0 / ca.sqrt(ca.if_else(valid, S, 1.0))
    anu = ca.fabs(nu)
    big = ca.logic_and(valid, ca.logic_and(gate > 0, anu > gate))
    sgn = ca.sign(nu)
    same = ca.logic_or(run == 0, ca.sign(run) == sgn)
    run_new = ca.if_else(big, ca.if_else(same, run + sgn, sgn), 0.0)
    persistent = ca.fabs(run_new) >= n
    w_huber = ca.if_else(anu > k, k / ca.fmax(anu, 1e-300), 1.0)
    w = ca.if_else(valid, ca.if_else(big, ca.if_else(persistent, w_huber, 0.0), w_huber), 0.0)
    rejected = ca.logic_and(big, ca.logic_not(persistent))
    return ca.Function("innovation_gate", [r, S, run, gate, k, n],
                       [ca.sqrt(w), r0, nu**2, run_new, rejected],
                       ["r", "S", "run", "gate", "k", "n"],
                       ["sw", "r0", "nis", "run_next", "rejected"])


def length_lag_weights(dt: float, tau: float) -> tuple[float, float, float]:
    """The weights ``(a, w0, w1)`` of one sample of a first-order lag ``tau dc_s/dt = c -
    c_s`` (``tau`` [s] > 0, sample ``dt`` [s]) with the input linear over the sample, from
    ``c0`` at its start to ``c1`` at its end (the exact solution for a ramp, as the
    thermometer's lag of :class:`~tcp_muscle.runtime.sensors.LaggedThermometer`):

        c_s+ = a c_s + w0 c0 + w1 c1,   a = exp(-dt/tau),   w1 = 1 - (tau/dt)(1 - a),
        w0 = 1 - a - w1.

    A constant input (``c0 = c1 = c``) gives the closed form ``c + (c_s - c) a``."""
    a = math.exp(-dt / tau)
    w1 = 1.0 - tau / dt * (1.0 - a)
    return a, 1.0 - a - w1, w1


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
    use_resistance: bool = False     # use the measured resistance R [Ohm] (self-sensing)
    sigma_R_meas: float = 2e-3       # [Ohm], measurement noise std of the resistance
    calibrate_R_ref: bool = False    # scale R_ref by the first resistance (at rest, at T0)
    heat_disturbance: bool = False   # estimate d (three states) or not (two states)
    jump_sigma: float = 6.0          # innovation (in its std) that counts as a load jump
    gate_sigma: float = 5.0          # innovation (in its std) rejected as an outlier (0: off)
    huber_k: float = 3.0             # innovations beyond k std are weighted k/|nu| (Huber)
    load_prior_sigma: float = 0.05   # [N] length only: F = the load settled after a jump
    gate_persist: int = 3            # consecutive same-sign gated samples that are accepted
    jump_F: float = 0.5              # [N] std given back to the load after a detected jump
    iterations: int = 5              # iterated-EKF measurement update
    T_amb: float = 298.15
    sensor_delay: float = 0.0        # [s] known measurement delay of the length
    T_sensor_lag: float = 0.0        # [s] time constant of the thermometer (0: none)
    T_sensor_at: str = "core"        # "core" or "surface" (a two-node thermal model)
    length_sensor_lag: float = 0.0   # [s] time constant of the length sensor (0: none)
    consistency_window: float = 5.0  # [s] window of the normalised-innovation test
    consistency_alpha: float = 1e-3  # false-alarm probability of the chi-square test
    monitor: bool = True             # test the innovations (False: always "consistent")
    adapt_noise: bool = True         # while inconsistent, scale a channel's noise by its NIS
    noise_scale_max: float = 100.0   # largest such scale of a noise variance [1]
    cross_check: bool = True         # after an inconsistency, report the length's temperature
    F_min: float = 0.0               # keep the load estimate physical
    F_max: float = 20.0
    T_min: float = 240.0
    T_max: float = 450.0
    d_max: float = 20.0              # [W], |d| bound

    def __post_init__(self):
        check_fields(self, EKF_RANGES)      # type, range and shape of every field


class EKF:
    """Extended Kalman filter (see the module docstring).

    Parameters
    ----------
    params : Params
        The controller's model of the muscle.
    T0 : float
        Initial temperature guess [K] (every thermal node and the sensor).
    F0 : float
        Initial (told) load [N].
    settings : EKFSettings, optional
        Tuning; keyword overrides apply to a copy.

    Attributes
    ----------
    x, P : ndarray
        State ``(T, F[, d], extra thermal states...)`` and covariance at the time of the latest
        measurement (with a told ``sensor_delay``, that time lies ``delay`` in the past; the
        estimate brought forward to now is :attr:`estimate`). Extra thermal states: the surface
        node of a two-node model, then the thermometer's lagged reading; last, with a told
        ``length_sensor_lag``, the length sensor's lagged contraction [1] (index
        :attr:`i_length`, None without).
    jumps : list of int
        Samples (1-based) at which a load jump was detected.
    monitor : InnovationMonitor
        The windowed normalised-innovation (chi-square) test of the measurements.
    """

    def __init__(self, params: Params, T0: float = 298.15, F0: float = 0.981,
                 settings: EKFSettings | None = None, **kw):
        s = with_overrides(settings or EKFSettings(), kw, "EKF")
        self.s = s
        if not (math.isfinite(s.q_T_rel) and s.q_T_rel >= 0):
            raise ValueError(f"q_T_rel = {s.q_T_rel!r} is out of range; allowed: [0, inf)")
        if not (math.isfinite(s.sensor_delay) and 0 <= s.sensor_delay <= 10.0):
            raise ValueError(f"sensor_delay = {s.sensor_delay!r} s is out of range; allowed: "
                             "[0, 10] s")
        # a delay between two samples: the state is kept at the sample before the length's
        # instant, ``_frac`` of a sample earlier, and the length's prediction interpolated
        n_d = s.sensor_delay / s.dt
        whole = int(round(n_d))
        if abs(whole - n_d) <= 1e-9:
            self.delay_samples, self._frac = whole, 0.0
        else:
            self.delay_samples = int(math.floor(n_d)) + 1
            self._frac = float(self.delay_samples - n_d)
        if s.use_resistance:
            if not (isinstance(s.sigma_R_meas, (int, float)) and math.isfinite(s.sigma_R_meas)
                    and s.sigma_R_meas > 0):
                raise ValueError(f"sigma_R_meas = {s.sigma_R_meas!r} Ohm is out of range; "
                                 "allowed: (0, inf) Ohm")
            if params.alpha_R == 0.0:
                raise ValueError("use_resistance with parameter 'alpha_R' = 0.0: the "
                                 "resistance then carries no temperature; allowed: alpha_R != 0")
        self.pred = prediction(params)
        self.thermal = ThermalModel(params, s.dt, sensor_lag=s.T_sensor_lag,
                                    sensor_at=s.T_sensor_at)
        self.n_core = 3 if s.heat_disturbance else 2
        self.n = self.n_core + self.thermal.n_extra
        #: index in the state of the length sensor's lagged contraction (None: no lag told)
        self.i_length: int | None = None
        if s.length_sensor_lag > 0:
            self.i_length = self.n
            self.n += 1
            self._lag_weights = length_lag_weights(s.dt, s.length_sensor_lag)
            #: [1] process noise of the lagged contraction per sample (the lag itself is
            #: exact; its input's error comes through T and F)
            self._q_length = 0.1 * s.sigma_length / self.pred.L0
        T, F = ca.SX.sym("T"), ca.SX.sym("F")
        # the contraction and its slopes by implicit differentiation of the equilibrium
        y, dydT, dydF = self.pred.contraction_slopes(T, F)
        self._h = BufferedFunction(ca.Function(
            "h", [T, F], [ca.densify(y), ca.densify(ca.horzcat(dydT, dydF))], {"cse": True}))
        cs = ca.SX.sym("c")
        Rc = electrical.resistance(params, T, cs)
        R, dRdT, dRdc = ca.Function("R", [T, cs], [Rc, ca.jacobian(Rc, T),
                                                   ca.jacobian(Rc, cs)])(T, y)
        #: the resistance's measurement model R(T, c(T, F)) [Ohm] and its Jacobian [dR/dT,
        #: dR/dF] (the core temperature and the load; the chain rule through the contraction)
        self.h_resistance = ca.Function("h_R", [T, F],
                                        [ca.densify(R), ca.densify(ca.horzcat(
                                            dRdT + dRdc * dydT, dRdc * dydF))],
                                        ["T", "F"], ["R", "dR_dTF"], {"cse": True})
        self._h_resistance = BufferedFunction(self.h_resistance)
        P, Ta = ca.SX.sym("P"), ca.SX.sym("Ta")
        Tn = self.pred.step(T, P, Ta, s.dt)
        self._gate = BufferedFunction(innovation_gate())
        self._f = BufferedFunction(ca.Function("f", [T, P, Ta], [Tn, ca.jacobian(Tn, T),
                                                                 ca.jacobian(Tn, P)]))
        n_win = max(1, int(round(s.consistency_window / s.dt)))
        self.monitor = InnovationMonitor(n_win, s.consistency_alpha)
        self.jumps: list[int] = []
        self._k = 0
        self.reset(T0, F0)

    def functions(self) -> dict[str, ca.Function]:
        """The CasADi Functions the filter evaluates (what a generated filter compiles, so the
        C and the Python filter share them): ``h`` (T, F) -> (contraction, [dc/dT, dc/dF]),
        ``f`` (T, P, T_amb) -> (T_next, dT_next/dT, dT_next/dP) of one node, ``gate``
        (:func:`innovation_gate`), ``h_resistance`` (:attr:`h_resistance`) and ``thermal_f``
        (z, P, T_amb) -> (dz/dt, J, B) of the thermal states with a surface node or a
        thermometer lag (:class:`~.thermal_model.ThermalModel`)."""
        return {"h": self._h.function, "f": self._f.function, "gate": self._gate.function,
                "h_resistance": self.h_resistance, "thermal_f": self.thermal._f}

    @property
    def delay_fraction(self) -> float:
        """With a told ``sensor_delay`` that is not a whole number of samples: the fraction of
        a sample by which the length's instant follows the state's time (0 otherwise)."""
        return self._frac

    # ------------------------------------------------------------------ indices and state
    @property
    def i_sensor(self) -> int:
        """Index in the state of the temperature the thermometer reads."""
        return 0 if self.thermal.sensor_index == 0 else self.n_core - 1 + \
            self.thermal.sensor_index

    def reset(self, T0: float, F0: float, d0: float = 0.0) -> None:
        """Restart from ``T0`` [K] (every thermal node), ``F0`` [N] and heat-flow disturbance
        ``d0`` [W]."""
        s = self.s
        self.x = np.array([float(T0), float(F0), float(d0)][:self.n_core]
                          + [float(T0)] * self.thermal.n_extra)
        self.P = np.diag([s.P0_T**2, s.P0_F**2, s.P0_d**2][:self.n_core]
                         + [s.P0_T**2] * self.thermal.n_extra)
        if self.thermal.n_extra:          # every node starts at the same (unknown) T
            self.P[:] = 0.0
            idx = [0] + list(range(self.n_core, self.n_core + self.thermal.n_extra))
            for i in idx:
                for j in idx:
                    self.P[i, j] = s.P0_T**2
            for i in range(1, self.n_core):
                self.P[i, i] = [s.P0_T, s.P0_F, s.P0_d][i] ** 2
        if self.i_length is not None:
            self._reset_length_sensor()
        self.jumps = []
        self._k = 0
        self._inputs: deque[tuple[float, float]] = deque()
        self._T_buf: deque[float | None] = deque()
        self._R_buf: deque[float | None] = deque()
        self._y_prev: float | None = None
        #: the measured / model R_ref factor of ``calibrate_R_ref`` (None until measured)
        self.R_calibration: float | None = None
        self._y_prev_k = 0
        self._run: dict[str, float] = {}
        self._tentative: tuple | None = None      # the state before a tentative load jump
        #: samples gated as outliers, per channel
        self.outliers: dict[str, int] = {}
        self._R_scale: dict[str, float] = {}
        #: the run has shown measurements inconsistent with the model (sticky)
        self.wary = False
        self._F_ref = float(F0)
        self._F_ref_at = -1
        self._F_ref_measured = False       # F_ref settled after a detected jump
        self._cross = 0.0
        self._P_recent: deque[float] = deque(maxlen=max(1, int(round(5.0 / s.dt))))
        self.monitor.reset()
        self._now = (self.x.copy(), self.P.copy())

    def _pack(self, x: np.ndarray, P: np.ndarray) -> dict:
        d = float(x[2]) if self.n_core == 3 else 0.0
        sd = float(np.sqrt(P[2, 2])) if self.n_core == 3 else 0.0
        out = {"T": float(x[0]), "F": float(x[1]), "d": d,
               "std_T": float(np.sqrt(P[0, 0])), "std_F": float(np.sqrt(P[1, 1])),
               "std_d": sd, "cov": P.copy()}
        if self.thermal.n_nodes == 2:
            out["T_surface"] = float(x[self.n_core])
        if self.i_length is not None:
            out["c_sensor"] = float(x[self.i_length])
        if self.n_core == 3:
            out["cov_Td"] = np.array([[P[0, 0], P[0, 2]], [P[2, 0], P[2, 2]]])
        else:
            out["cov_Td"] = np.array([[P[0, 0], 0.0], [0.0, 0.0]])
        # the thermal nodes (core first) and d: what the MPC predicts from
        nodes = [0] + ([self.n_core] if self.thermal.n_nodes == 2 else [])
        out["z"] = np.array([x[i] for i in nodes])
        idx = nodes + ([2] if self.n_core == 3 else [])
        czd = P[np.ix_(idx, idx)]
        if self.n_core != 3:
            czd = np.pad(czd, ((0, 1), (0, 1)))
        out["cov_zd"] = czd
        out["consistent"] = self.monitor.consistent
        out["inconsistency"] = self.monitor.ratio
        out["inconsistency_K"] = self.inconsistency_temperature(float(x[0]), float(x[1]))
        out["wary"] = self.wary
        out["length_temperature_excess"] = self._cross
        return out

    def inconsistency_temperature(self, T: float, F: float) -> float:
        """The size of the measurements' disagreement with the model as a temperature [K]:
        the RMS innovation of every flagged channel over the window (the length's divided by
        dc/dT at ``T`` [K], ``F`` [N]), the largest; 0 while consistent."""
        m = self.monitor
        out = 0.0
        for ch in ("length", "temperature", "resistance"):
            if m.mean(ch) <= m.threshold:
                continue
            r = m.rms(ch)
            if ch == "length":
                slope = abs(float(self._h(T, max(F, 0.0))[1][0]))
                r = r / max(slope, 1e-6)
            elif ch == "resistance":
                slope = abs(float(self._h_resistance(T, max(F, 0.0))[1][0]))
                r = r / max(slope, 1e-12)
            if math.isfinite(r):
                out = max(out, r)
        return out

    @property
    def estimate(self) -> dict:
        """``T`` [K] (the core: it carries the load), ``F`` [N], ``d`` [W] with their standard
        deviations and the covariance ``cov`` (rows T, F[, d], extra thermal states), brought
        forward to now when a sensor delay is told; ``consistent`` and ``inconsistency`` from
        the innovation monitor (:class:`~.consistency.InnovationMonitor`)."""
        return self._pack(*self._now)

    # ------------------------------------------------------------------ measurement update
    def _jump_possible(self, yc: float, x0: np.ndarray, S: float) -> bool:
        """Whether the measured contraction moved since the previous sample by more than a
        sample's heating or cooling can move it (with the most power applied in the last
        5 s): only a load change does that; a delay only shifts a thermal change in time."""
        s = self.s
        if self._y_prev is None:
            return True
        std_T = math.sqrt(max(self.P[0, 0], 0.0))
        T_hi = min(float(x0[0]) + 3.0 * std_T + 5.0, s.T_max)
        P_hi = max(self._P_recent, default=0.0)
        d = abs(float(x0[2])) if self.n_core == 3 else 0.0
        G, C = self.pred.G, self.pred.C
        Ta = s.T_amb
        age = max(1, self._k - self._y_prev_k)       # samples since the last accepted one
        dT_max = age * s.dt / C * (P_hi + d + G * max(T_hi - Ta, 0.0) + 3.0 * std_T * G)
        slope = abs(float(self._h(T_hi, max(float(x0[1]), 0.0))[1][0]))
        sig = s.sigma_length / self.pred.L0
        return abs(yc - self._y_prev) > slope * dT_max + s.jump_sigma * math.sqrt(2.0) * sig

    def update(self, meas: dict) -> dict:
        """Correct with a measurement dict (``length`` [m], optionally ``T`` [K] and ``R``
        [Ohm]).

        Iterated EKF update (Gauss-Newton on the measurement equation, ``iterations`` times,
        relinearising at each iterate): a plain EKF linearised at a badly wrong prior
        temperature overshoots and collapses the covariance along the wrong direction, which
        shows as a spurious load estimate while the temperature converges. Before the update,
        an innovation larger than ``jump_sigma`` of its standard deviation *and* a change of
        the measured length since the previous sample larger than a sample's heating or
        cooling can explain reopen the load's variance (``jump_F``): a load jump. With a told
        ``sensor_delay`` both measurements are compared with the state of the time they were
        taken (the temperature is held back by the same delay), and the estimate returned is
        brought forward to now with the powers applied since."""
        s = self.s
        self._k += 1
        yc = None
        if meas.get("length") is not None and np.isfinite(meas["length"]):
            yc = (self.pred.L0 - float(meas["length"])) / self.pred.L0
        elif meas.get("contraction") is not None and np.isfinite(meas["contraction"]):
            yc = float(meas["contraction"])
        T_meas = None
        if s.use_temperature and meas.get("T") is not None and np.isfinite(meas["T"]):
            T_meas = float(meas["T"])
        R_meas = None
        if s.use_resistance and meas.get("R") is not None and np.isfinite(meas["R"]):
            R_meas = float(meas["R"])
            if s.calibrate_R_ref and self.R_calibration is None:
                # at rest at the start temperature: the model's R_ref scaled to the measured R
                # (what a rig does before it heats); R_ref multiplies every R(T, c)
                Rp, _ = self._h_resistance(self.x[0], max(self.x[1], 0.0))
                self.R_calibration = R_meas / float(Rp[0])
            if self.R_calibration is not None:
                R_meas = R_meas / self.R_calibration
        if self.delay_samples:
            self._T_buf.append(T_meas)
            self._R_buf.append(R_meas)
            while len(self._T_buf) > self.delay_samples + 1:
                self._T_buf.popleft()
                self._R_buf.popleft()
            ready = len(self._T_buf) > self.delay_samples
            T_meas = self._T_buf[0] if ready else None
            R_meas = self._R_buf[0] if ready else None
        Rs, names = [], []
        if yc is not None:
            Rs.append((s.sigma_length / self.pred.L0) ** 2)
            names.append("length")
        if T_meas is not None:
            Rs.append(s.sigma_T_meas**2)
            names.append("temperature")
        if R_meas is not None:
            Rs.append(s.sigma_R_meas**2)
            names.append("resistance")
        if not Rs:
            self._bring_forward()
            return self.estimate
        R_nom = np.diag(Rs)
        R = np.diag([r * self._R_scale.get(nm, 1.0) for r, nm in zip(Rs, names, strict=True)])
        if self._tentative is not None and yc is not None:
            self._confirm_jump(yc, R[0, 0])
        x0 = self.x.copy()
        meas_of = {"length": yc, "temperature": T_meas, "resistance": R_meas}
        # the prior innovations, their variances (nominal noise: the monitor; adapted: the gate)
        res0, H0 = self._rows(x0, x0, names, meas_of)
        PH = H0 @ self.P @ H0.T
        S_nom = np.diag(PH + R_nom)
        S_gate = np.diag(PH + R)
        sw = np.ones(len(names))
        rejected = dict.fromkeys(names, False)
        jumped = False
        for i, nm in enumerate(names):
            w, _, _, run, rej = (float(v[0]) for v in self._gate(
                res0[i], S_gate[i], self._run.get(nm, 0.0), s.gate_sigma, s.huber_k,
                s.gate_persist))
            self._run[nm] = run
            persistent = s.gate_sigma > 0 and abs(run) >= s.gate_persist
            if nm == "length" and yc is not None and s.jump_sigma > 0 and \
                    abs(res0[i]) > s.jump_sigma * math.sqrt(S_gate[i]) and \
                    self._jump_possible(yc, x0, S_gate[i]):
                # an innovation no thermal change explains: a load jump, or an outlier; taken
                # as a jump now and confirmed (or undone) by the next sample
                self._tentative = (self.x.copy(), self.P.copy(), self._y_prev, self._y_prev_k,
                                   self._F_ref_at)
                if self.i_length is None:
                    self.P[1, 1] += s.jump_F**2
                else:
                    self._jump_through_lag(x0)
                self.jumps.append(self._k)
                jumped = True
                S_j = float(H0[i] @ self.P @ H0[i]) + R[i, i]
                w, _, _, _, rej = (float(v[0]) for v in self._gate(
                    res0[i], S_j, 0.0, s.gate_sigma, s.huber_k, s.gate_persist))
                self._run[nm] = 0.0
            if persistent and run == math.copysign(s.gate_persist, run):
                # the run's earlier samples were not outliers after all
                self.outliers[nm] = self.outliers.get(nm, 0) - (s.gate_persist - 1)
            if rej:
                self.outliers[nm] = self.outliers.get(nm, 0) + 1
            rejected[nm] = bool(rej)
            sw[i] = w
        if s.monitor:
            self.monitor.add({nm: (math.nan if rejected[nm] else res0[i] / math.sqrt(S_nom[i]))
                              for i, nm in enumerate(names)}, excluded=jumped,
                             raw={nm: res0[i] for i, nm in enumerate(names)})
        if s.load_prior_sigma > 0 and names == ["length"] and self._F_ref_measured and \
                not (self._F_ref_at >= self._k) and not jumped:
            # length only: the load prior (the told load, or the one settled after the last
            # detected jump) holds the direction the length cannot see
            names = [*names, "load_prior"]
            meas_of["load_prior"] = self._F_ref
            sw = np.r_[sw, 1.0]
            R = np.diag([*np.diag(R), s.load_prior_sigma**2])
        xi = x0.copy()
        K = Hm = None
        for _ in range(max(1, s.iterations)):
            res, Hm = self._rows(xi, x0, names, meas_of)
            res, Hm = res * sw, Hm * sw[:, None]       # the robust weights (R / w)
            S = Hm @ self.P @ Hm.T + R
            K = np.linalg.solve(S, Hm @ self.P).T
            xn = x0 + K @ res
            self._clip(xn)
            done = np.all(np.abs(xn - xi)[:2] <= np.array([1e-4, 1e-6]))
            xi = xn
            if done:
                break
        self.x = xi
        assert K is not None and Hm is not None     # the loop ran at least once
        IKH = np.eye(self.n) - K @ Hm
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T        # Joseph form
        if yc is not None and not rejected.get("length", False):
            self._y_prev = yc
            self._y_prev_k = self._k
        if s.adapt_noise:
            self._adapt([nm for nm in names if nm != "load_prior"])
        if not self.monitor.consistent and s.cross_check:
            self.wary = True
        if jumped:
            self._F_ref_at = self._k + self.ref_settle
        elif self._k == self._F_ref_at:
            self._F_ref = float(self.x[1])
            self._F_ref_measured = True
        self._cross = 0.0
        if yc is not None:
            self._cross = self._length_temperature(yc, float(self.x[0])) - float(self.x[0])
        self._bring_forward()
        return self.estimate

    def _confirm_jump(self, yc: float, r_var: float) -> None:
        """The sample after a tentative load jump: keep the jump when this contraction ``yc``
        [1] (noise variance ``r_var``) fits the jumped state better than the state without the
        jump (both propagated to now), else undo it (the jump was an outlier)."""
        assert self._tentative is not None            # called only after a tentative jump
        xb, Pb, y_prev, y_prev_k, F_ref_at = self._tentative
        self._tentative = None

        def nis(x: np.ndarray, P: np.ndarray) -> float:
            if self.i_length is not None:      # the lagged reading is a state
                H = np.zeros(self.n)
                H[self.i_length] = 1.0
                return (yc - float(x[self.i_length])) ** 2 / (float(H @ P @ H) + r_var)
            yp, H = self._h(x[0], max(x[1], 0.0))
            H = np.r_[np.asarray(H).ravel(), np.zeros(self.n - 2)]
            return (yc - float(yp[0])) ** 2 / (float(H @ P @ H) + r_var)

        if nis(xb, Pb) < nis(self.x, self.P):
            self.x, self.P = xb, Pb
            self._y_prev, self._y_prev_k, self._F_ref_at = y_prev, y_prev_k, F_ref_at
            self.jumps.pop()
            self.outliers["length"] = self.outliers.get("length", 0) + 1

    def _rows(self, xi: np.ndarray, x0: np.ndarray, names: list[str],
              meas: dict) -> tuple[np.ndarray, np.ndarray]:
        """The iterated update's innovations ``y - h(xi) - H (x0 - xi)`` and rows ``H`` of the
        channels ``names`` linearised at ``xi`` (at ``xi = x0``: the prior innovations)."""
        res, Hs = [], []
        for nm in names:
            if nm == "length" and self.i_length is not None:
                r, H = self._lagged_length_row(xi, x0, meas[nm])
                res.append(r)
                Hs.append(H)
                continue
            if nm == "length" and self._frac > 0 and len(self._inputs) == self.delay_samples:
                # the length was taken _frac of a sample after the state's time: the
                # prediction interpolated between this sample's output and the next one's
                xb, Fm, _ = self._step_jac(xi, *self._inputs[0])
                ya, Ha = (np.array(v, dtype=float) for v in self._h(xi[0], max(xi[1], 0.0)))
                yb, Hb = (np.array(v, dtype=float) for v in self._h(xb[0], max(xb[1], 0.0)))
                a = self._frac
                Ha = np.r_[Ha.ravel(), np.zeros(self.n - 2)]
                Hb = np.r_[Hb.ravel(), np.zeros(self.n - 2)] @ Fm
                H = (1.0 - a) * Ha + a * Hb
                res.append(meas[nm] - ((1.0 - a) * float(ya[0]) + a * float(yb[0]))
                           - H @ (x0 - xi))
                Hs.append(H)
                continue
            if nm == "length":
                yp, H = self._h(xi[0], max(xi[1], 0.0))
            elif nm == "resistance":
                yp, H = self._h_resistance(xi[0], max(xi[1], 0.0))
            elif nm == "load_prior":
                e = np.zeros(self.n)
                e[1] = 1.0
                res.append(meas[nm] - xi[1] - (x0[1] - xi[1]))
                Hs.append(e)
                continue
            else:
                e = np.zeros(self.n)
                e[self.i_sensor] = 1.0
                res.append(meas[nm] - xi[self.i_sensor] - (x0[self.i_sensor] - xi[self.i_sensor]))
                Hs.append(e)
                continue
            H = np.r_[np.asarray(H).ravel(), np.zeros(self.n - 2)]
            res.append(meas[nm] - float(yp[0]) - H @ (x0 - xi))
            Hs.append(H)
        return np.asarray(res, dtype=float), np.vstack(Hs)

    #: samples after a detected jump at which the load estimate becomes the reference load
    ref_settle = 10

    def _length_temperature(self, yc: float, T: float) -> float:
        """The temperature [K] at which the model's muscle, under the reference load (the told
        one, or the estimate settled after the last detected jump), has the measured
        contraction ``yc`` [1] (Newton in T from ``T``; c grows with T)."""
        s = self.s
        for _ in range(4):
            yp, H = self._h(T, self._F_ref)
            slope = float(H[0])
            if not slope > 1e-9:
                break
            T = float(np.clip(T - (float(yp[0]) - yc) / slope, s.T_min, s.T_max))
        return T

    def _adapt(self, names: list[str]) -> None:
        """Covariance matching while inconsistent: a channel whose windowed normalised
        innovation exceeds the chi-square threshold has its noise variance scaled by that
        mean, at most ``noise_scale_max`` (the filter then leans on its model rather than book
        an unmodelled error to the load or the heat balance, and a persistent offset still
        pulls it); once consistent again the scale decays to 1 over a window."""
        decay = math.exp(-1.0 / self.monitor.n)
        for nm in names:
            m = self.monitor.mean(nm)
            target = min(m, self.s.noise_scale_max) if m > self.monitor.threshold else 1.0
            self._R_scale[nm] = max(target, 1.0 + (self._R_scale.get(nm, 1.0) - 1.0) * decay)

    def _clip(self, x: np.ndarray) -> None:
        s = self.s
        x[0] = float(np.clip(x[0], s.T_min, s.T_max))
        x[1] = float(np.clip(x[1], s.F_min, s.F_max))
        if self.n_core == 3:
            x[2] = float(np.clip(x[2], -s.d_max, s.d_max))
        for i in range(self.n_core, self.n_core + self.thermal.n_extra):
            x[i] = float(np.clip(x[i], s.T_min, s.T_max))

    # ------------------------------------------------------------------ the length's lag
    def _reset_length_sensor(self) -> None:
        """Append the lagged contraction to the state at rest: the sensor reads the model's
        contraction at the start state, with that contraction's covariance (its Jacobian
        through T and F) plus a measurement's variance."""
        n0 = len(self.x)
        y, H = self._h(self.x[0], max(self.x[1], 0.0))
        J = np.zeros(n0)
        J[:2] = np.asarray(H, dtype=float).ravel()
        P = np.zeros((n0 + 1, n0 + 1))
        P[:n0, :n0] = self.P
        P[:n0, n0] = P[n0, :n0] = self.P @ J
        P[n0, n0] = float(J @ self.P @ J) + (self.s.sigma_length / self.pred.L0) ** 2
        self.x = np.r_[self.x, float(np.asarray(y, dtype=float).ravel()[0])]
        self.P = P

    def _step_length_sensor(self, x_start: np.ndarray, x: np.ndarray, Fm: np.ndarray) -> None:
        """One sample of ``tau dc_s/dt = c(T, F) - c_s`` with c linear in the sample from the
        start state ``x_start`` to the thermal nodes' end state in ``x``
        (:func:`length_lag_weights`); sets ``x``'s lagged contraction and its row of the
        Jacobian ``Fm`` (whose core row is already the step's)."""
        a, w0, w1 = self._lag_weights
        i = self.i_length
        F = max(float(x_start[1]), 0.0)
        # copies: the buffered function's outputs are overwritten by its next call
        y0, H0 = (np.array(v, dtype=float).ravel() for v in self._h(x_start[0], F))
        y1, H1 = (np.array(v, dtype=float).ravel() for v in self._h(x[0], F))
        row = w1 * H1[0] * Fm[0, :]              # c1 through the core's end temperature
        row[0] += w0 * H0[0]
        row[1] += w0 * H0[1] + w1 * H1[1]
        row[i] += a
        x[i] = a * float(x_start[i]) + w0 * float(y0[0]) + w1 * float(y1[0])
        Fm[i, :] = row

    def _lagged_length_row(self, xi: np.ndarray, x0: np.ndarray,
                           y: float) -> tuple[float, np.ndarray]:
        """The iterated update's innovation and row of a lagged length: the lagged
        contraction itself (interpolated to the length's instant when a told delay is not a
        whole number of samples)."""
        i = self.i_length
        e = np.zeros(self.n)
        e[i] = 1.0
        if self._frac > 0 and len(self._inputs) == self.delay_samples:
            xb, Fm, _ = self._step_jac(xi, *self._inputs[0])
            a = self._frac
            H = (1.0 - a) * e + a * Fm[i]
            pred = (1.0 - a) * float(xi[i]) + a * float(xb[i])
        else:
            H, pred = e, float(xi[i])
        return y - pred - float(H @ (x0 - xi)), H

    def _jump_through_lag(self, x0: np.ndarray) -> None:
        """Reopen the load's variance at a detected jump when the length lags: the jump of
        the last sample moved the lagged contraction by (1 - a) dc/dF per newton, so the
        variance is added along that direction (a load jump alone would be invisible to the
        lagged reading until the next time update)."""
        a = self._lag_weights[0]
        _, H = self._h(x0[0], max(float(x0[1]), 0.0))
        v = np.zeros(self.n)
        v[1] = 1.0
        v[self.i_length] = (1.0 - a) * float(np.asarray(H, dtype=float).ravel()[1])
        self.P = self.P + self.s.jump_F**2 * np.outer(v, v)

    # ------------------------------------------------------------------ time update
    def _step_jac(self, x: np.ndarray, power: float,
                  Ta: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The state one sample on with ``power`` [W] at ``Ta`` [K], its Jacobian and the
        core's change [K]."""
        d = x[2] if self.n_core == 3 else 0.0
        x_start = x
        x = x.copy()
        Fm = np.eye(self.n)
        if self.thermal.n_extra == 0:
            Tn, dTn_dT, dTn_dP = (float(v[0]) for v in self._f(x[0], power + d, Ta))
            dT = Tn - x[0]
            x[0] = Tn
            Fm[0, 0] = dTn_dT
            if self.n_core == 3:
                Fm[0, 2] = dTn_dP
        else:
            th = [0] + list(range(self.n_core, self.n_core + self.thermal.n_extra))
            xt, A, B = self.thermal.step(x[th], power + d, Ta)
            dT = float(xt[0] - x[0])
            x[th] = xt
            Fm[np.ix_(th, th)] = A
            if self.n_core == 3:
                Fm[th, 2] = B
        if self.i_length is not None:
            self._step_length_sensor(x_start, x, Fm)
        return x, Fm, dT

    def _propagate(self, x: np.ndarray, P: np.ndarray, power: float,
                   Ta: float) -> tuple[np.ndarray, np.ndarray]:
        s = self.s
        x, Fm, dT = self._step_jac(x, power, Ta)
        # a heat capacity unlike the model's scales the rate of change: its error grows
        # with the model's own step
        qT = math.hypot(s.q_T, s.q_T_rel * abs(dT))
        Q = np.diag([qT**2, s.q_F**2, s.q_d**2][:self.n_core] + [s.q_T**2] * self.thermal.n_extra
                    + ([self._q_length**2] if self.i_length is not None else []))
        return x, Fm @ P @ Fm.T + Q

    def _bring_forward(self) -> None:
        x, P = self.x, self.P
        for power, Ta in self._inputs:
            x, P = self._propagate(x, P, power, Ta)
        self._now = (x, P)

    def predict(self, power: float, T_amb: float | None = None) -> None:
        """Propagate over one sample with the applied power [W] at ambient ``T_amb`` [K]
        (with a told delay: the state of the latest measurement's time moves on only once the
        delay's worth of powers is stored)."""
        Ta = self.s.T_amb if T_amb is None else float(T_amb)
        self._P_recent.append(float(power))
        self._inputs.append((float(power), Ta))
        while len(self._inputs) > self.delay_samples:
            pw, ta = self._inputs.popleft()
            self.x, self.P = self._propagate(self.x, self.P, pw, ta)
            if self._tentative is not None:
                xb, Pb = self._propagate(self._tentative[0], self._tentative[1], pw, ta)
                self._tentative = (xb, Pb, *self._tentative[2:])
        self._bring_forward()
