"""PID baseline for contraction tracking, tuned from the linearised library model.

Tuning rule (:func:`tune`, documented in ``docs/controllers.md``): SIMC (Skogestad 2003) on
the first-order model of the loop from heating power to contraction,

    G(s) = K exp(-theta s) / (tau s + 1),  K = (dc/dT) / G_th,  tau = C / G_th,
    theta = dt / 2 (zero-order hold of the sample-and-hold loop),

with dc/dT from CasADi AD of the same prediction Function as the MPC. For a first-order
plant SIMC gives a PI controller: Kc = tau / (K (tau_c + theta)), Ti = min(tau, 4 (tau_c +
theta)), Td = 0. The gain K varies about 4x over the operating range (dc/dT grows with T), so
the rule is applied at the *largest* gain in the range (the least stable point) and tau_c is
the smallest multiple of theta for which the discretised loop (python-control: ZOH plant,
discrete PI; :func:`margins`) gives a gain margin >= 2.5 and a phase margin >= 50 deg at
every gain in the range.

The controller (:class:`PID`) is a discrete PI(D) on the contraction error, the contraction
taken from the same noisy length measurement as the MPC's estimator, output saturated to
[0, P_max], with back-calculation anti-windup (tracking time constant ``Tt``). With a
temperature measurement it adds a temperature guard: a P-override ``P <= P_hold(T_lim) +
k_g (T_lim - T)`` through a min-selector, the integrator tracking the selected output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import control
import numpy as np

from tcp_muscle.model import Params

from .consistency import InnovationMonitor
from .prediction import prediction
from .settings import default_power_limit


@dataclass
class PIDTuning:
    Kp: float            # [W per unit contraction]
    Ti: float            # [s]
    Td: float = 0.0      # [s]
    tau_c: float = 0.0   # closed-loop time constant used [s]
    K: float = 0.0       # plant gain used [1/W]
    tau: float = 0.0     # thermal time constant [s]
    theta: float = 0.0   # effective delay [s]
    gain_margin: float = math.inf
    phase_margin: float = 180.0
    rule: str = "SIMC"


def plant_gains(params: Params, T_range: tuple[float, float] = (298.15, 393.15),
                F_range: tuple[float, float] = (0.981, 1.4715), n: int = 6
                ) -> tuple[np.ndarray, float]:
    """Gains K = dc/dT / G_th [1/W] of the linearised loop over a grid of T and F."""
    pr = prediction(params)
    T, F = ca.SX.sym("T"), ca.SX.sym("F")
    d = ca.Function("dcdT", [T, F], [ca.jacobian(pr.contraction(T, F), T)])
    ks = [float(d(t, f)) / pr.G for t in np.linspace(*T_range, n) for f in np.linspace(*F_range, 3)]
    return np.array(ks), pr.tau


def loop_transfer(K, tau, Kp, Ti, dt):
    """Discrete loop L(z) = G_zoh(z) C(z) (python-control TransferFunctions)."""
    G = control.c2d(control.tf([K], [tau, 1.0]), dt, method="zoh")
    z = control.tf([1.0, 0.0], [1.0], dt)
    C = Kp * (1.0 + dt / Ti * z / (z - 1.0))         # forward-Euler integral (as in PID)
    return G * C


def margins(K, tau, Kp, Ti, dt) -> tuple[float, float]:
    """(gain margin [1], phase margin [deg]) of the discrete loop, from its frequency response
    on a dense grid up to and including the Nyquist frequency (where a first-order ZOH plant
    reaches -180 deg exactly, a point ``control.margin`` can miss)."""
    L = loop_transfer(K, tau, Kp, Ti, dt)
    w = np.concatenate([np.logspace(-4, math.log10(math.pi / dt), 4000)[:-1], [math.pi / dt]])
    resp = np.asarray(L(np.exp(1j * w * dt)), dtype=complex).ravel()
    mag = np.abs(resp)
    ph = np.unwrap(np.angle(resp))
    below = np.flatnonzero(mag < 1.0)
    pm = 180.0 + math.degrees(ph[below[0]]) if below.size and mag[0] > 1.0 else 180.0
    cross = np.flatnonzero(ph <= -math.pi + 1e-9)
    gm = 1.0 / mag[cross[0]] if cross.size else math.inf
    return float(gm), float(pm)


def tune(params: Params, dt: float = 0.2, T_range=(298.15, 393.15), F_range=(0.981, 1.4715),
         gm_min: float = 2.5, pm_min: float = 50.0, tau_c: float | None = None) -> PIDTuning:
    """SIMC PI tuning from the linearised model (see the module docstring)."""
    ks, tau = plant_gains(params, T_range, F_range)
    Kmax = float(ks.max())
    theta = dt / 2.0
    cands = [tau_c] if tau_c is not None else [theta * m for m in
                                               (1, 1.5, 2, 3, 4, 6, 8, 12, 16, 24, 32)]
    best: PIDTuning | None = None
    for tc in cands:
        Kp = tau / (Kmax * (tc + theta))
        Ti = min(tau, 4.0 * (tc + theta))
        worst_gm, worst_pm = math.inf, 180.0
        for K in (ks.min(), Kmax):
            gm, pm = margins(K, tau, Kp, Ti, dt)
            worst_gm, worst_pm = min(worst_gm, gm), min(worst_pm, pm)
        best = PIDTuning(Kp, Ti, 0.0, tc, Kmax, tau, theta, worst_gm, worst_pm)
        if worst_gm >= gm_min and worst_pm >= pm_min:
            break
    assert best is not None           # the candidate list is never empty
    return best


@dataclass
class PID:
    """Discrete PID with output limits, back-calculation anti-windup and derivative filter.

    ``update(r, y, T=None) -> u``; ``anti_windup=False`` disables the back-calculation (for
    tests that show the windup it prevents).
    """

    Kp: float
    Ti: float
    Td: float = 0.0
    dt: float = 0.2
    u_min: float = 0.0
    u_max: float = 1.0
    Tt: float | None = None          # tracking time constant; default sqrt(Ti*Td) or Ti/2
    N_d: float = 10.0                # derivative filter
    b: float = 1.0                   # set-point weight
    anti_windup: bool = True
    u0: float = 0.0                  # initial integrator (bumpless start)
    T_guard: float | None = None     # temperature limit for the guard [K]
    guard_hold: float = 0.0          # power holding T_guard [W]
    guard_gain: float = 1.0          # [W/K]
    _I: float = field(default=0.0, init=False)
    _D: float = field(default=0.0, init=False)
    _y_prev: float | None = field(default=None, init=False)

    def __post_init__(self):
        if self.Tt is None:
            self.Tt = math.sqrt(self.Ti * self.Td) if self.Td > 0 else 0.5 * self.Ti
        self.reset()

    def reset(self):
        self._I = float(self.u0)
        self._D = 0.0
        self._y_prev = None

    def update(self, r: float, y: float, T: float | None = None) -> float:
        e = r - y
        P = self.Kp * (self.b * r - y)
        if self.Td > 0:
            yp = y if self._y_prev is None else self._y_prev
            a = self.Td / (self.Td + self.N_d * self.dt)
            self._D = a * self._D - self.Kp * self.Td / (self.Td + self.N_d * self.dt) * (y - yp)
        self._y_prev = y
        v = P + self._I + self._D
        u = min(max(v, self.u_min), self.u_max)
        if self.T_guard is not None and T is not None and math.isfinite(T):
            u = max(self.u_min, min(u, self.guard_hold + self.guard_gain * (self.T_guard - T)))
        if self.anti_windup:
            assert self.Tt is not None    # set by __post_init__
            self._I += self.Kp * self.dt / self.Ti * e + self.dt / self.Tt * (u - v)
        else:
            self._I += self.Kp * self.dt / self.Ti * e
        return u


class LoadFromLength:
    """The hanging load [N] from a measured contraction: the library's isotonic equilibrium
    (:mod:`.prediction`) inverted in the load at a given temperature, c(T, F) = c_meas (Newton
    in F from the previous value; c falls monotonically with F), then a first-order filter of
    time constant ``tau_f`` [s] against the length noise."""

    def __init__(self, params: Params, F0: float, dt: float, tau_f: float = 0.6,
                 F_max: float = 20.0):
        pr = prediction(params)
        T, F = ca.SX.sym("T"), ca.SX.sym("F")
        c = pr.contraction(T, F)
        self._c = ca.Function("cF", [T, F], [c, ca.jacobian(c, F)])
        self.F = float(F0)
        self._raw = float(F0)
        self.a = math.exp(-dt / tau_f)
        self.F_max = float(F_max)

    def update(self, c_meas: float, T: float) -> float:
        """The filtered load estimate [N] after the contraction ``c_meas`` [1] at ``T`` [K]."""
        F = self._raw
        for _ in range(4):
            c, dc = (float(v) for v in self._c(T, F))
            if not (math.isfinite(c) and dc < 0):
                break
            F = float(np.clip(F - (c - c_meas) / dc, 0.0, self.F_max))
        if math.isfinite(F):
            self._raw = F
        self.F = self.a * self.F + (1.0 - self.a) * self._raw
        return self.F


class LengthConsistency:
    """Does the length-only PID's open-loop model explain the measured length? The guard's
    model predicts the contraction c(T_model, F_anchor) at the thermal model's temperature
    (driven by the applied power) under the load the loop believes (the told load, moved to
    the length's load at a detected load step); its innovation nu = c_meas - c, divided by its
    predicted standard deviation sqrt(S), S = (sigma_L / L0)^2 + (dc/dT sigma_T)^2 (length
    noise and a model-temperature uncertainty ``sigma_T`` [K]), goes to the same windowed
    chi-square test as the estimator's (:class:`~.consistency.InnovationMonitor`), channel
    ``"length"``. A heat loss unlike the model's (a fan) moves the muscle's temperature away
    from the model's and shows as a persistent innovation.

    Load step: the load that inverts the length at ``T_model`` (:class:`LoadFromLength`,
    unfiltered) changes by more than ``jump`` [N] between two samples and then stays within
    ``settle`` [N] (a mechanical step is immediate; a heat-loss change moves it with the
    thermal time constant); the anchor moves to it and the step's sample is left out. Each
    sample is tested one sample late, when that is known. The check only observes: the
    PID's commands are not changed."""

    def __init__(self, params: Params, F0: float, dt: float, sigma_length: float,
                 window: float = 5.0, alpha: float = 1e-3, sigma_T: float = 1.0,
                 jump: float = 0.1, settle: float = 0.03):
        pr = prediction(params)
        T, F = ca.SX.sym("T"), ca.SX.sym("F")
        c = pr.contraction(T, F)
        self._c = ca.Function("cT", [T, F], [c, ca.jacobian(c, T)])
        self.sigma_c = float(sigma_length) / pr.L0
        self.sigma_T = float(sigma_T)
        self.jump, self.settle = float(jump), float(settle)
        self.F0 = float(F0)
        self._load = LoadFromLength(params, F0, dt)
        self.monitor = InnovationMonitor(max(1, int(round(window / dt))), alpha)
        self.reset()

    def reset(self) -> None:
        self.monitor.reset()
        self.F_anchor = self.F0
        self._load._raw = self._load.F = self.F0
        self._F: list[float] = []             # the length's load of the last samples [N]
        self._pending: list[tuple[float, float]] = []   # (c_meas, T_model) not yet tested
        self.jumps: list[int] = []

    def update(self, c_meas: float, T_model: float) -> None:
        """One sample: the measured contraction ``c_meas`` [1] and the model's ``T_model`` [K]
        (before this sample's power is applied)."""
        self._load.update(c_meas, T_model)
        self._F = (self._F + [self._load._raw])[-3:]
        self._pending.append((c_meas, T_model))
        excluded = False
        if len(self._F) == 3:
            Fa, Fb, Fc = self._F
            if abs(Fb - Fa) > self.jump and abs(Fc - Fb) < self.settle:
                self.F_anchor = Fc
                self.jumps.append(self.monitor._k + 1)
                excluded = True
        if len(self._pending) > 1:
            c_m, T_m = self._pending.pop(0)
            self._test(c_m, T_m, excluded)

    def _test(self, c_meas: float, T_model: float, excluded: bool) -> None:
        c, dcdT = (float(v) for v in self._c(T_model, self.F_anchor))
        nu = c_meas - c
        S = self.sigma_c ** 2 + (dcdT * self.sigma_T) ** 2
        self.monitor.add({"length": nu / math.sqrt(S)}, excluded=excluded, raw={"length": nu})

    @property
    def consistent(self) -> bool:
        return self.monitor.consistent


@dataclass
class PIDController:
    """PID as a loop controller: contraction from the measured length (as the MPC's EKF);
    with ``use_temperature`` the measured temperature feeds the guard.

    Strain guard (with ``strain``, a :class:`~.limits.StrainLimit`): every sample the load is
    estimated from the measured length (:class:`LoadFromLength`) at the measured temperature,
    or, length only, at the temperature of the controller's thermal model driven by the
    applied power (``T_model``). When that load's strain limit lies below ``T_max``, the
    guard temperature becomes that limit less ``T_margin`` (acting on the same temperature)
    and the reference is capped at the contraction of that temperature under the estimated
    load (``r_max``), so a heavier unannounced load is covered.

    With a voltage ``drive`` (:class:`~.drive.VoltageDrive`) the output limit is lowered to
    the power the voltage limit delivers at the model's resistance of the guard's temperature,
    and the power is applied as the voltage of the model's resistance at the estimate;
    ``control`` then returns that voltage."""

    pid: PID
    L0: float
    name: str = "pid"
    use_temperature: bool = False
    solve_times: list = field(default_factory=list)
    log: list = field(default_factory=list)
    r_max: float = math.inf          # strain guard: largest contraction asked for now [1]
    tuning: PIDTuning | None = None
    strain: Any = None               # StrainLimit or None
    load: LoadFromLength | None = None
    params: Params | None = None
    T_max: float = 393.15
    T_margin: float = 1.0
    T_amb: float = 298.15
    T_model: float = 298.15          # [K] the thermal model's temperature (applied power)
    F_margin: float = 0.05           # [N] margin on the estimated load for the strain limit
    r_max_min: float = math.inf      # smallest r_max of the run
    estimator: Any = None            # with a measured T: the MPC's estimator (sensor model)
    k_sigma: float = 2.0             # guard back-off in standard deviations of the estimate
    drive: Any = None                # VoltageDrive, or None: the plant takes the power
    held: int = 0                    # samples whose length was not finite (output held)
    consistency: LengthConsistency | None = None   # length only: the open-loop model's check
    _last: tuple = (0.0, 0.0)        # the latest (power [W], plant input) applied

    @property
    def drive_input(self) -> str:
        """The plant input :meth:`control` returns: ``"P_heat"`` [W] or ``"V"`` [V]."""
        return "P_heat" if self.drive is None else self.drive.input_name

    def reset(self):
        self.pid.reset()
        self.solve_times.clear()
        self.log.clear()
        self.T_model = self.T_amb
        self.r_max_min = math.inf
        self.held = 0
        self._last = (0.0, 0.0)
        if self.consistency is not None:
            self.consistency.reset()

    def _strain_guard(self, y: float, T_use: float) -> None:
        if self.strain is None or self.load is None or self.params is None:
            return
        F = self.load.update(y, T_use)
        T_s = self.strain.temperature(F + self.F_margin)
        pr = prediction(self.params)
        if T_s < self.T_max:
            T_lim = min(self.T_max - self.T_margin, max(T_s - self.T_margin, self.T_amb))
            self.r_max = float(pr.contraction(T_lim, F))
            self.pid.T_guard = T_lim
            self.pid.guard_hold = pr.power_for_temperature(T_lim, self.T_amb)
        else:
            self.r_max = math.inf
            self.pid.T_guard = self.T_max - self.T_margin if self.use_temperature else None
            if self.use_temperature:
                self.pid.guard_hold = pr.power_for_temperature(self.T_max - self.T_margin,
                                                               self.T_amb)
        self.r_max_min = min(self.r_max_min, self.r_max)

    def control(self, t: float, meas: dict, reference, T_amb: float | None = None) -> float:
        import time

        t0 = time.perf_counter()
        if meas.get("length") is not None:
            y = (self.L0 - float(meas["length"])) / self.L0
        else:
            y = float(meas["contraction"])
        T = meas.get("T") if self.use_temperature else None
        if not math.isfinite(y):
            return self._hold(t0, meas, T_amb)
        T_use = float(T) if T is not None and math.isfinite(T) else self.T_model
        T_best = T_use                    # the temperature the model's resistance is taken at
        if self.consistency is not None and T is None:
            self.consistency.update(y, self.T_model)
        est = None
        if self.estimator is not None:
            # the guard acts on the estimated core temperature (the sensor as it sits: lag,
            # placement, delay; or the resistance), backed off by its uncertainty
            est = self.estimator.update(meas)
            T_best = float(est["T"])
            T_use = float(est["T"]) + self.k_sigma * float(est.get("std_T", 0.0))
            if est.get("wary", False):       # as the MPC: the length's temperature if higher
                T_use += max(float(est.get("length_temperature_excess", 0.0)), 0.0)
        self._strain_guard(y, T_use)
        r = min(float(reference(np.array([t]))[0]), self.r_max)
        hold = self.pid.guard_hold
        if est is not None and self.pid.T_guard is not None:
            # the estimated heat-flow error d makes the guard's holding power the plant's
            # (the P-override alone would settle (P_hold - P_plant) / gain off the limit)
            self.pid.guard_hold = hold - float(est.get("d", 0.0))
        u_max = self.pid.u_max
        if self.drive is not None:        # the voltage limit as a power limit now
            self.pid.u_max = min(u_max, float(self.drive.power_cap(T_use, y)))
        u = self.pid.update(r, y, T_use if self.pid.T_guard is not None else None)
        self.pid.guard_hold = hold
        self.pid.u_max = u_max
        v = u
        if self.drive is not None:
            v, u = self.drive.voltage(u, T_best, y)
        Ta = self.T_amb if T_amb is None else float(T_amb)
        if self.params is not None:
            self.T_model = float(prediction(self.params).step(self.T_model, u, Ta, self.pid.dt))
        if self.estimator is not None:
            self.estimator.predict(u, Ta)
        self._last = (u, v)
        self.solve_times.append(time.perf_counter() - t0)
        F_est = self.load.F if self.load is not None else math.nan
        if est is not None:
            self.log.append({"T_est": est["T"], "F_est": F_est, "d_est": est["d"],
                             "status": "ok", "consistent": bool(est.get("consistent", True)),
                             "P": u, "u": v})
        else:
            row = {"T_est": self.T_model if T is None else math.nan, "F_est": F_est,
                   "d_est": math.nan, "status": "ok", "P": u, "u": v}
            if self.consistency is not None:
                row["consistent"] = self.consistency.consistent
            self.log.append(row)
        return v


    def _hold(self, t0: float, meas: dict, T_amb: float | None) -> float:
        """A sample without a finite length: the output and the integrator are held (the
        error is unknown, not zero); the models move on with the held power."""
        import time

        self.held += 1
        u, v = self._last
        Ta = self.T_amb if T_amb is None else float(T_amb)
        est = self.estimator.update(meas) if self.estimator is not None else None
        if self.params is not None:
            self.T_model = float(prediction(self.params).step(self.T_model, u, Ta, self.pid.dt))
        if self.estimator is not None:
            self.estimator.predict(u, Ta)
        self.solve_times.append(time.perf_counter() - t0)
        F_est = self.load.F if self.load is not None else math.nan
        self.log.append({"T_est": self.T_model if est is None else est["T"], "F_est": F_est,
                         "d_est": math.nan if est is None else est["d"], "status": "held",
                         "P": u, "u": v})
        return v


def make_pid_controller(params: Params, dt: float = 0.2, P_max: float | None = None,
                        T_max: float = 393.15, T_amb: float = 298.15,
                        use_temperature: bool = False, tuning: PIDTuning | None = None,
                        T_margin: float = 1.0, F0: float | None = None,
                        strain=None, estimator: Any = None,
                        sigma_length: float | None = None) -> PIDController:
    """A tuned :class:`PIDController` (``tune`` on the controller's model ``params`` unless
    ``tuning`` is given).

    Strain guard: with a :class:`~.limits.StrainLimit` ``strain``, the load estimated from the
    measured length (starting at the told load ``F0`` [N]) sets the guard temperature and the
    cap of the reference whenever its strain limit lies below ``T_max`` (see
    :class:`PIDController`). ``estimator`` (with ``use_temperature``): the temperature guard
    acts on its core estimate plus ``k_sigma`` standard deviations instead of the raw
    measurement. ``sigma_length`` [m] (length only): the length noise std of the open-loop
    model's consistency check (:class:`LengthConsistency`), which only observes."""
    pr = prediction(params)
    if P_max is None:
        P_max = default_power_limit(params, T_max, T_amb)
    tu = tuning or tune(params, dt, T_range=(T_amb, T_max))
    T_lim = T_max - T_margin
    pid = PID(tu.Kp, tu.Ti, tu.Td, dt, 0.0, P_max,
              T_guard=T_lim if use_temperature else None,
              guard_hold=pr.power_for_temperature(T_lim, T_amb),
              guard_gain=pr.C / (2 * dt) / 5.0)
    F_start = 0.981 if F0 is None else float(F0)
    ctrl = PIDController(pid, pr.L0, use_temperature=use_temperature, tuning=tu,
                         strain=strain, load=LoadFromLength(params, F_start, dt),
                         params=params, T_max=T_max, T_margin=T_margin, T_amb=T_amb,
                         T_model=T_amb, estimator=estimator if use_temperature else None)
    if sigma_length is not None and not use_temperature:
        ctrl.consistency = LengthConsistency(params, F_start, dt, sigma_length)
    # the told load's guard from the start
    if strain is not None:
        ctrl._strain_guard(float(pr.contraction(T_amb, F_start)), T_amb)
        ctrl.load = LoadFromLength(params, F_start, dt)
    return ctrl
