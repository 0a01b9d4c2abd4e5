"""Closed-loop tracking runtime: plant (FMU or library stand-in), controller, metrics, outputs.

The split follows do-mpc's: *model* (:mod:`tcp_muscle.controllers.prediction`), *controller*
(:mod:`tcp_muscle.controllers.mpc`, :mod:`tcp_muscle.controllers.pid`), *estimator*
(:mod:`tcp_muscle.controllers.estimator`), *simulator* (the plant, :mod:`tcp_muscle.runtime`).
The controller sees only the measurement dict returned by ``plant.step`` (``length`` with
noise, and ``T`` if it is allowed to use it); the hanging load's and the ambient temperature's
changes are applied to the plant and never told to the controller (the ambient only with
``tell_ambient``).

Sampling: at t_k the load and ambient of t_k are applied first, then the controller gets the
measurement y(t_k) (under that load) and returns P_k, held on [t_k, t_k + dt)
(sample-and-hold). Metrics use the plant's noise-free values at the samples. One row of
``track.csv`` is one instant t_k: its load, ambient, plant values and measurement all belong
to t_k (a sensor delay makes the measurement an earlier value, as a real rig would record it).
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.controllers.schedule import schedule_value
from tcp_muscle.controllers.settings import check_sample_time, default_power_limit
from tcp_muscle.model import Params, coil_equilibrium, presets, thermal
from tcp_muscle.runtime.fmu_file import check_fmu_file, fmu_params
from tcp_muscle.runtime.library_plant import LibraryPlant

from .scenarios import Reference, Scenario, reference_from_csv, scenario, standard_for

__all__ = ["LibraryPlant", "TrackingSettings", "Trace", "check_fmu_file", "fmu_for",
           "fmu_params", "fmu_parameter_changes", "make_controller", "make_plant",
           "run_experiment", "run_loop", "run_tracking", "summarize"]

DEFAULT_T_MAX = 393.15
SETTLE_TOL = 0.005          # settling band on contraction [1] (0.5 percentage points)
STEP_THRESHOLD = 0.005      # a reference jump larger than this between samples is a step
FOLLOWED = "; followed as closely as the limits permit"
#: [K] an unreachable interval was bound by the temperature limit (T_max, the strain limit's
#: or the voltage limit's temperature) when the muscle came within this of it
BOUND_MARGIN = 3.0


# ------------------------------------------------------------------------------ plants
def fmu_for(params: Params, cache_dir: Path | None = None, drive: str = "power") -> Path:
    """The isotonic FMU of ``params`` (built once, then reused from the shared FMU cache of
    :func:`tcp_muscle.runtime.cache.cached_fmu`); ``drive`` its heating input (``"power"``,
    ``"voltage"``)."""
    from tcp_muscle.runtime.cache import cached_fmu

    if drive == "power":
        return cached_fmu(params, "isotonic", cache_dir)
    return cached_fmu(params, "isotonic", cache_dir, drive=drive)


def make_plant(kind: str, params: Params, T0: float, T_amb: float, F0: float,
               noise_length: float, seed: int, fmu_path: Path | None = None,
               plant_params: Params | None = None, drive: str = "power",
               measure_resistance: bool = False, noise_resistance: float = 0.0):
    """A :class:`~tcp_muscle.controllers.protocols.Plant`: ``"fmu"`` (the FMU of ``params``,
    or ``fmu_path``) or ``"library"`` (:class:`LibraryPlant` of ``params``).

    ``plant_params``, when given, are the plant's own parameters: the library plant integrates
    them; the FMU plant gets every value that differs from the FMU's start values set as an FMU
    parameter before initialisation (the FMU is not rebuilt). ``drive`` is the heating input
    (``"power"``: ``P_heat`` [W], ``"voltage"``: ``V`` [V]). ``measure_resistance``: the plant
    measures the resistance ``R`` [Ohm] (noise std ``noise_resistance``) instead of the
    temperature (no thermocouple: ``T`` is not among the measured outputs)."""
    from tcp_muscle.runtime.library_plant import DRIVE_INPUT

    if drive not in ("power", "voltage"):
        raise ValueError(f"drive = {drive!r} is unknown; allowed: power, voltage")
    heat = DRIVE_INPUT[drive]
    start = {"T": T0, "T_amb": T_amb, "F_load": F0}
    noise = {"length": noise_length} if noise_length > 0 else {}
    outputs: tuple[str, ...] = ("length", "contraction", "T")
    if measure_resistance:
        outputs = ("length", "contraction", "R")
        if noise_resistance > 0:
            noise["R"] = noise_resistance
    if kind == "library":
        if fmu_path is not None:
            raise ValueError("plant = 'library' with an FMU file: choose one (the library "
                             "plant runs the parameters, not an FMU)")
        return LibraryPlant(plant_params or params, start, outputs=outputs, noise=noise,
                            seed=seed, drive=drive)
    if kind != "fmu":
        raise ValueError(f"plant = {kind!r} is unknown; allowed: fmu, library")
    from tcp_muscle.runtime.plant import FMUPlant

    if fmu_path is not None:
        from .step import fmu_drive

        path = check_fmu_file(fmu_path, "fmu_path")
        has = fmu_drive(path)
        if has != drive:
            raise ValueError(f"drive = {drive!r} with an FMU whose heating input is "
                             f"{DRIVE_INPUT[has]} (drive {has!r}): allowed: drive = {has!r} "
                             f"for this FMU, or an FMU built with drive = {drive!r}")
    elif drive == "power":
        path = fmu_for(params)
    else:
        path = fmu_for(params, drive=drive)
    return FMUPlant(path, parameters=fmu_parameter_changes(path, plant_params),
                    start={**start, heat: 0.0}, noise=noise, seed=seed, outputs=outputs)


def fmu_parameter_changes(path: Path, plant_params: Params | None) -> dict[str, Any]:
    """The values of ``plant_params`` that differ from the FMU's parameter start values (all
    of them when the FMU does not carry a complete parameter set); ``{}`` for None."""
    if plant_params is None:
        return {}
    wanted = plant_params.to_dict()
    have = fmu_params(path)
    if have is None:
        return wanted
    base = have.to_dict()
    return {k: v for k, v in wanted.items() if base.get(k) != v}


# ------------------------------------------------------------------------------ controllers
def make_controller(name: str, params: Params, dt: float = 0.2, T_max: float = DEFAULT_T_MAX,
                    P_max: float | None = None, T_amb: float = 298.15, F0: float = 0.981,
                    T0_guess: float | None = None, use_temperature: bool = False,
                    solver: str = "c", noise_length: float = 1e-5,
                    estimator: dict | None = None, strain_limit: bool = True,
                    k_sigma: float = 2.0, sensor_delay: float = 0.0,
                    T_sensor_lag: float = 0.0, T_sensor_at: str = "core",
                    drive: str = "power", V_max: float | None = None,
                    use_resistance: bool = False, noise_resistance: float = 2e-3,
                    length_sensor_lag: float = 0.0, **mpc_kw):
    """``"mpc"`` (EKF + NMPC) or ``"pid"`` (SIMC-tuned PI with anti-windup), both on the
    controller's model ``params``; ``strain_limit`` adds the strain limit
    (:class:`~tcp_muscle.controllers.limits.StrainLimit`) as a constraint (MPC) or guard
    (PID); ``estimator`` overrides :class:`~tcp_muscle.controllers.estimator.EKFSettings`;
    ``sensor_delay`` [s], ``T_sensor_lag`` [s] and ``T_sensor_at`` tell the estimator the
    measurement delay and the thermometer's lag and placement, ``length_sensor_lag`` [s] the
    length sensor's first-order time constant (an extra estimator state: the MPC still
    predicts the muscle's own contraction; the length-only PID, which has no estimator, is
    not told). ``drive = "voltage"``: the
    controller returns the voltage [V] for its planned power, converted with its model's
    resistance and limited to ``V_max`` [V] (default
    :func:`~tcp_muscle.controllers.drive.default_voltage_limit`); ``use_resistance``: the
    estimator measures the resistance (noise std ``noise_resistance`` [Ohm]) instead of the
    temperature."""
    from tcp_muscle.controllers.drive import VoltageDrive, default_voltage_limit
    from tcp_muscle.controllers.limits import StrainLimit

    if name.startswith("fmu:"):        # a controller FMU (build-controller-fmu)
        from tcp_muscle.controllers.controller_fmu import FMUController

        return FMUController.for_loop(Path(name[4:]), dt, drive)
    if P_max is None:
        P_max = default_power_limit(params, T_max, T_amb)
    if drive not in ("power", "voltage"):
        raise ValueError(f"drive = {drive!r} is unknown; allowed: power, voltage")
    vdrive = None
    if drive == "voltage":
        vdrive = VoltageDrive(params, default_voltage_limit(params, P_max, T_max)
                              if V_max is None else V_max)
    strain = StrainLimit(params, min(T_amb, params.T_ref), T_max) if strain_limit else None
    from tcp_muscle.controllers.estimator import EKF

    def make_ekf():
        return EKF(params, T0=T_amb if T0_guess is None else T0_guess, F0=F0, dt=dt,
                   T_amb=T_amb, use_temperature=use_temperature and not use_resistance,
                   use_resistance=use_resistance, sigma_R_meas=max(noise_resistance, 1e-6),
                   sigma_length=max(noise_length, 1e-7), sensor_delay=sensor_delay,
                   T_sensor_lag=T_sensor_lag, T_sensor_at=T_sensor_at,
                   **({"heat_disturbance": True, "q_F": 3e-4, "q_d": 0.02, "q_T_rel": 0.5}
                      | ({"length_sensor_lag": length_sensor_lag} if length_sensor_lag else {})
                      | (estimator or {})))

    if name == "mpc":
        from tcp_muscle.controllers.mpc import MPC, MPCController

        mpc = MPC(params, dt=dt, T_max=T_max, P_max=P_max, T_amb=T_amb, solver=solver,
                  **mpc_kw)
        return MPCController(mpc, make_ekf(), strain=strain, k_sigma=k_sigma, drive=vdrive)
    if name == "pid":
        from tcp_muscle.controllers.pid import make_pid_controller

        # with a measured (or sensed) temperature the guard uses the estimator's core
        # temperature
        sensed = use_temperature or use_resistance
        pid = make_pid_controller(params, dt, P_max, T_max, T_amb, sensed, F0=F0,
                                  strain=strain, estimator=make_ekf() if sensed else None,
                                  sigma_length=max(noise_length, 1e-7))
        pid.drive = vdrive
        return pid
    raise ValueError(f"controller = {name!r} is unknown; allowed: mpc, pid")


# ------------------------------------------------------------------------------ the loop
ARRAYS = ("time", "reference", "contraction", "measured", "T", "P", "F_load", "T_amb", "T_est",
          "F_est", "d_est", "solve_ms")


@dataclass
class Trace:
    """One closed-loop run, sample by sample (noise-free plant values unless named)."""

    time: np.ndarray               # [s]
    reference: np.ndarray          # [1]
    contraction: np.ndarray        # noise-free plant value [1]
    measured: np.ndarray           # the measurement's contraction (from the noisy length) [1]
    T: np.ndarray                  # plant temperature [K]
    P: np.ndarray                  # applied power [W]
    F_load: np.ndarray             # plant load [N]
    T_amb: np.ndarray              # plant ambient [K]
    T_est: np.ndarray              # [K]
    F_est: np.ndarray              # [N]
    d_est: np.ndarray              # heat-flow disturbance estimate [W]
    solve_ms: np.ndarray           # [ms]
    status: str = "ok"             # "ok" or "plant_error"
    error: str = ""                # the plant error's one-line message
    error_time: float = math.nan   # [s]
    error_limit: str = ""          # the limit the plant named ("overload", ...), "" if none
    V: np.ndarray | None = None    # applied voltage [V] (a voltage drive), else None

    def as_dict(self):
        return {k: getattr(self, k) for k in ARRAYS}


def _plant_message(e: BaseException, plant=None) -> str:
    """One line for a plant failure: the FMU's own last error message when it logged one."""
    text = " ".join(str(e).split()) or type(e).__name__
    if hasattr(e, "limit"):      # a PlantError: already the limit, time, inputs and message
        return text
    logged = getattr(plant, "last_error", "")
    return f"{type(e).__name__}: {text}" + (f" ({logged})" if logged else "")


def run_loop(plant, controller, reference: Reference, duration: float, dt: float = 0.2,
             load=0.981, load_steps: Sequence[tuple[float, float]] = (), T_amb: float = 298.15,
             L0: float | None = None, ambient_steps: Sequence[tuple[float, float]] = (),
             tell_ambient: bool = False) -> Trace:
    """Run the closed loop for ``duration`` [s] and return the :class:`Trace`.

    The plant's load follows ``load`` [N] and ``load_steps``, its ambient ``T_amb`` [K] and
    ``ambient_steps`` (``[(time [s], value), ...]``). The controller is told the ambient
    temperature only with ``tell_ambient`` (otherwise it keeps believing ``T_amb``). A plant
    error (the FMU or the library refusing a state, e.g. the strain limit) ends the run: the
    trace holds the samples before it, ``status = "plant_error"`` and the message.
    """
    n = int(round(duration / dt))
    if n < 1:
        raise ValueError(f"duration = {duration!r} s is shorter than one sample ({dt} s)")
    rows = {k: np.full(n, np.nan) for k in ARRAYS}
    status, error, t_err, limit = "ok", "", math.nan, ""
    k_end = n
    volts = np.full(n, np.nan)
    meas: dict[str, float] = {}
    held: tuple[float, float] | None = None
    heat = getattr(controller, "drive_input", "P_heat")
    for k in range(n):
        t = k * dt
        F = schedule_value(t, load, load_steps)
        Ta = schedule_value(t, T_amb, ambient_steps)
        try:
            plant.set_inputs(F_load=F, T_amb=Ta)
            if held != (F, Ta):
                # the inputs changed at t (or the run starts): measure under them, so that a
                # row's inputs and measurements belong to the same instant
                meas = plant.measure()
                held = (F, Ta)
            truth = plant.read("contraction", "T")
        except Exception as e:                   # noqa: BLE001 - any plant failure ends the run
            status, error, t_err, k_end = "plant_error", _plant_message(e, plant), t, k
            limit = getattr(e, "limit", "")
            break
        u = controller.control(t, meas, reference, Ta if tell_ambient else T_amb)
        if not math.isfinite(u):
            u = 0.0
        P = u
        if heat != "P_heat":           # the power the controller meant to heat with
            volts[k] = u
            P = float(controller.log[-1].get("P", math.nan))
        rows["time"][k] = t
        rows["reference"][k] = float(reference(np.array([t]))[0])
        rows["contraction"][k] = truth["contraction"]
        if L0 is not None and meas.get("length") is not None:
            rows["measured"][k] = (L0 - meas["length"]) / L0
        rows["T"][k] = truth["T"]
        rows["P"][k] = P
        rows["F_load"][k] = F
        rows["T_amb"][k] = Ta
        lg = controller.log[-1] if getattr(controller, "log", None) else {}
        for col, key in (("T_est", "T_est"), ("F_est", "F_est"), ("d_est", "d_est")):
            rows[col][k] = lg.get(key, np.nan)
        rows["solve_ms"][k] = 1e3 * controller.solve_times[-1] if controller.solve_times \
            else np.nan
        try:
            plant.set_inputs(**{heat: float(u)})
            meas = plant.step(dt)
        except Exception as e:                   # noqa: BLE001
            status, error, t_err, k_end = "plant_error", _plant_message(e, plant), t, k + 1
            limit = getattr(e, "limit", "")
            break
    return Trace(**{k: v[:k_end] for k, v in rows.items()}, status=status, error=error,
                 error_time=t_err, error_limit=limit,
                 V=volts[:k_end] if heat != "P_heat" else None)


def diagnose_plant_error(params: Params, trace: Trace, dt: float) -> tuple[str, str]:
    """(limit name, one-line message) of a plant error, found by re-running the last sample
    on the library with ``params`` (the plant's parameters when known): the first state of
    the sample's heating that the library refuses, with its temperature and load."""
    from tcp_muscle.model import TCPModelError
    from tcp_muscle.model.errors import CoilContactError, OverloadError

    def fails(T, F):
        try:
            coil_equilibrium(params, T, F)
        except (TCPModelError, ValueError) as e:
            return e
        return None

    if trace.time.size:
        T0, F, P, Ta = (float(trace.T[-1]), float(trace.F_load[-1]), float(trace.P[-1]),
                        float(trace.T_amb[-1]))
        G, C = thermal.conductance(params), thermal.heat_capacity(params)
        T_inf = Ta + P / G
        T1 = T_inf + (T0 - T_inf) * math.exp(-dt * G / C)      # exact step of thermal_rhs
    else:
        return "plant_error", f"the plant failed before the first sample ({trace.error})"
    err = fails(T1, F)
    if err is None:
        return "plant_error", trace.error
    lo, hi = T0, T1                              # bisection to the first refused state
    if fails(lo, F) is None:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            e = fails(mid, F)
            if e is None:
                lo = mid
            else:
                hi, err = mid, e
    text = " ".join(str(err).split())
    if isinstance(err, OverloadError):
        name = "strain_limit" if "strain" in text else "overload"
    elif isinstance(err, CoilContactError):
        name = "coil_contact"
    elif isinstance(err, ValueError):
        name = "temperature_range"
    else:
        name = "convergence"
    return name, text


# ------------------------------------------------------------------------------ metrics
SETTLE_WINDOW = 10.0   # [s] after an event before errors count as settled
ANTICIPATION = 5.0     # [s] before a reference step (the MPC previews it) not counted as settled


def _events(trace: Trace, extra: Sequence[float] = ()) -> list[float]:
    r = trace.reference
    big = np.abs(np.diff(r)) > STEP_THRESHOLD
    # a run of consecutive jumps (a steep ramp sampled) is one event, at its start
    jumps = np.flatnonzero(big & ~np.r_[False, big[:-1]]) + 1
    ev = sorted({round(float(trace.time[i]), 9) for i in jumps} | {round(float(t), 9)
                                                                   for t in extra})
    return [t for t in ev if trace.time[0] < t <= trace.time[-1]]


def settled_mask(trace: Trace, events: Sequence[float], ref_events: Sequence[float],
                 window: float = SETTLE_WINDOW, anticipation: float = ANTICIPATION):
    """Samples counted as settled: at least ``window`` [s] after the start and after every
    event (reference step, load or ambient step), and more than ``anticipation`` [s] before
    the next reference step."""
    t = trace.time
    m = t >= t[0] + window - 1e-9 if t.size else np.zeros(0, bool)
    for ts in events:
        m &= ~((t >= ts - 1e-9) & (t < ts + window - 1e-9))
    for ts in ref_events:
        m &= ~((t >= ts - anticipation - 1e-9) & (t < ts))
    return m


def hold_offsets(trace: Trace, events: Sequence[float],
                 min_hold: float = 2 * SETTLE_WINDOW) -> list[dict]:
    """Mean error [1] over the middle third of each hold (an interval of at least
    ``min_hold`` [s] between events, or from the start, in which the reference is constant),
    with the hold's start and end [s]. :func:`summarize` adds whether the hold is reachable:
    within the limits under the plant's load and ambient, and early enough (by the middle
    third, at full power or passive cooling)."""
    t, r, e = trace.time, trace.reference, trace.contraction - trace.reference
    if not t.size:
        return []
    bounds = [t[0]] + [x for x in events] + [t[-1] + (t[1] - t[0] if t.size > 1 else 0.0)]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        seg = (t >= a - 1e-9) & (t < b - 1e-9)
        if b - a < min_hold - 1e-9 or seg.sum() < 3 or np.ptp(r[seg]) > 1e-12:
            continue
        mid = seg & (t >= a + (b - a) / 3 - 1e-9) & (t < a + 2 * (b - a) / 3 - 1e-9)
        if mid.any():
            out.append({"start": float(a), "end": float(b),
                        "mean_error": float(np.mean(e[mid]))})
    return out


def _reach(params: Params, trace: Trace, T_max: float, V_max: float | None = None,
           P_supply: float | None = None):
    """(lowest, highest) reachable contraction per sample [1] under the plant's actual load
    and ambient (the strain limit, a voltage limit ``V_max`` [V] and the heating power the
    run can apply ``P_supply`` [W]: the power limit, or a lower supply limit the plant
    reports, included), which limit caps each sample ("strain", "voltage", "supply" (the
    power) or "") and the highest temperature [K]."""
    import struct

    from tcp_muscle.controllers.drive import voltage_limited_temperature
    from tcp_muscle.controllers.limits import StrainLimit

    pr = prediction(params)
    lo_T = float(np.min(trace.T_amb)) if trace.T_amb.size else params.T_ref
    sl = StrainLimit(params, min(lo_T, params.T_ref), T_max, fraction=1.0)
    ymin, ymax, cap, T_top = [], [], [], []
    held: dict[tuple[float, float], tuple[float, str]] = {}
    # the contractions per (load, ambient) by their bits: a trace holds few distinct pairs
    ys: dict[bytes, tuple[float, float]] = {}
    for F, Ta in zip(trace.F_load, trace.T_amb, strict=True):
        key = (float(F), float(Ta))
        if key not in held:
            Ts = sl.temperature(F)
            T_hi = min(T_max, Ts) if math.isfinite(Ts) else Ta
            why = "strain" if Ts < T_max else ""
            if V_max is not None and T_hi > Ta:
                T_V = voltage_limited_temperature(params, V_max, float(F), float(Ta), T_hi)
                if T_V < T_hi:
                    T_hi, why = T_V, "voltage"
            if P_supply is not None and T_hi > Ta and \
                    pr.power_for_temperature(T_hi, float(Ta)) > P_supply:
                lo, hi = float(Ta), T_hi     # the steady temperature of the supply's power
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if pr.power_for_temperature(mid, float(Ta)) <= \
                        P_supply else (lo, mid)
                T_hi, why = lo, "supply"
            held[key] = (T_hi, why)
        T_hi, why = held[key]
        cap.append(why)
        T_top.append(max(T_hi, Ta))
        bits = struct.pack("<dd", F, Ta)
        y = ys.get(bits)
        if y is None:
            y = ys[bits] = (float(pr.contraction(Ta, F)),
                            float(pr.contraction(max(T_hi, Ta), F)))
        ymin.append(y[0])
        ymax.append(y[1])
    return np.array(ymin), np.array(ymax), np.array(cap), np.array(T_top)


def _reached_in_time(pr, trace: Trace, hold: dict, P_max: float, y_cap: float,
                     tol: float, T_top: float = math.inf) -> bool:
    """Whether the hold's reference can be reached (within ``tol``) by the start of its middle
    third from the plant's temperature at the hold's start: full power (up to the limits'
    contraction ``y_cap``, heading for at most ``T_top`` [K], the voltage limit's) or none
    (passive cooling) on the lumped thermal model of ``pr``."""
    t = trace.time
    i = int(np.searchsorted(t, hold["start"] - 1e-9))
    T0, F, Ta, r = (float(trace.T[i]), float(trace.F_load[i]), float(trace.T_amb[i]),
                    float(trace.reference[i]))
    decay = math.exp(-(hold["end"] - hold["start"]) / 3.0 / pr.tau)
    T_inf = min(Ta + P_max / pr.G, T_top)
    y_cool = float(pr.contraction(Ta + (T0 - Ta) * decay, F))
    y_heat = min(float(pr.contraction(T_inf + (T0 - T_inf) * decay, F)), y_cap)
    return y_cool - tol <= r <= y_heat + tol


def _runs(mask: np.ndarray, t: np.ndarray, dt: float):
    """The runs of consecutive True samples of ``mask``: ``(start [s], end [s], run mask)``
    with ``end`` the end of the last sample of the run."""
    idx = np.flatnonzero(mask)
    if not idx.size:
        return []
    splits = np.flatnonzero(np.diff(idx) > 1) + 1
    out = []
    for grp in np.split(idx, splits):
        m = np.zeros_like(mask)
        m[grp] = True
        out.append((float(t[grp[0]]), float(t[grp[-1]] + dt), m))
    return out


def summarize(trace: Trace, T_max: float, P_max: float, dt: float, params: Params,
              load_steps: Sequence[tuple[float, float]] = (), controller: str = "",
              settle_tol: float = SETTLE_TOL, ambient_steps: Sequence[tuple[float, float]] = (),
              settle_window: float = SETTLE_WINDOW, V_max: float | None = None,
              P_plant: float | None = None) -> dict:
    """The metrics of ``summary.json`` (see :func:`run_tracking`); ``params`` is the model
    the reachability warnings use (the plant's when known), ``V_max`` [V] the voltage limit
    of a voltage-driven run (part of what the reachability allows), ``P_plant`` [W] the
    heating power the plant can take (None: ``P_max``; a supply limit the plant reports).
    The steady reachability holds the power to the lower of the two (a power limit too low
    to hold ``T_max`` makes a reference unreachable as a supply does). An unreachable interval
    says the reference was "followed as closely as the
    limits permit" only where a limit actually bound it: the power at the plant's limit, or
    the temperature within :data:`BOUND_MARGIN` of the highest the limits allow."""
    P_lim = P_max if P_plant is None else min(P_max, float(P_plant))
    t, r, y = trace.time, trace.reference, trace.contraction
    e = y - r
    ok = np.isfinite(e)
    n = len(t)
    st = trace.solve_ms[np.isfinite(trace.solve_ms)]
    base = {
        "controller": controller, "duration_s": float(n * dt), "dt_s": dt,
        "status": trace.status, "T_max": T_max, "P_max": P_max,
        "settle_tolerance": settle_tol, "settle_window_s": settle_window,
    }
    if n == 0:
        return base | {"rmse": math.nan, "max_abs_error_settled": math.nan,
                       "hold_offsets": [], "max_hold_offset": math.nan,
                       "settling_times": [], "max_temperature": math.nan,
                       "limit_violations": 0, "energy_J": 0.0, "solve_p50_ms": math.nan,
                       "solve_p95_ms": math.nan, "solve_max_ms": math.nan, "warnings": [],
                       "reference_reachable": False}
    rmse = float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else math.nan
    load_times = [float(ts) for ts, _ in load_steps]
    amb_times = [float(ts) for ts, _ in ambient_steps]
    ref_events = _events(trace)
    other = [x for x in load_times + amb_times if t[0] < x <= t[-1]]
    events = sorted(set(ref_events) | set(other))
    out = ~(np.abs(e) <= settle_tol)
    ev_idx = [int(np.searchsorted(t, ts - 1e-9)) for ts in events]
    # settling times: from each event to the last sample outside the band before the next
    # event (or the anticipation of the next previewed reference step)
    settling = []
    for j, k in enumerate(ev_idx):
        end = ev_idx[j + 1] if j + 1 < len(ev_idx) else n
        if j + 1 < len(ev_idx) and events[j + 1] in ref_events:
            m = end
            while m - 1 > k and out[m - 1]:
                m -= 1
            end = m
        seg = np.flatnonzero(out[k:end])
        if end <= k or seg.size == 0:
            t_settle = 0.0
        elif k + seg[-1] == end - 1:
            t_settle = None
        else:
            t_settle = float(t[k + seg[-1] + 1] - t[k])
        kind = "reference" if events[j] in ref_events else (
            "load" if any(abs(events[j] - x) < 1e-6 for x in load_times) else "ambient")
        settling.append({"time": float(events[j]), "kind": kind, "settling_time": t_settle})
    sm = settled_mask(trace, events, ref_events, settle_window) & ok
    max_err_settled = float(np.max(np.abs(e[sm]))) if sm.any() else math.nan
    holds = hold_offsets(trace, events)
    viol = int(np.sum(trace.T > T_max + 1e-6))
    warnings_ = []
    # reachability under the load and ambient actually present (the controller is not told;
    # the summary is), with the strain limit
    ymin, ymax, cap, T_top = _reach(params, trace, T_max, V_max, P_lim)
    power_limit = (f"the plant's supply limit {P_lim:.4g} W" if P_plant is not None
                   and P_plant <= P_max else f"the power limit P_max = {P_max:.4g} W")
    above = r > ymax + 1e-9
    below = r < ymin - 1e-9
    for a, b, m in _runs(above, t, dt):
        why = "the strain limit" if (m & (cap == "strain")).any() else \
            f"the voltage limit V_max = {V_max:.4g} V" if (m & (cap == "voltage")).any() \
            else power_limit if (m & (cap == "supply")).any() \
            else f"T_max = {T_max} K"
        bound = bool((trace.P[m] >= P_lim * (1.0 - 1e-3)).any()
                     or (trace.T[m] >= T_top[m] - BOUND_MARGIN).any())
        warnings_.append(f"unreachable reference: above the contraction that {why} allows "
                         f"from t = {a:.4g} to {b:.4g} s ({b - a:.4g} s)"
                         + (FOLLOWED if bound else "; no limit bound the run there (the "
                            "muscle stayed below the highest temperature the limits allow, "
                            "the power below the plant's limit)"))
    for a, b, _ in _runs(below, t, dt):
        warnings_.append(f"unreachable reference: below the contraction at ambient temperature "
                         f"from t = {a:.4g} to {b:.4g} s ({b - a:.4g} s)")
    pr = prediction(params)
    for h in holds:
        seg = (t >= h["start"] - 1e-9) & (t < h["end"] - 1e-9)
        h["reachable"] = not bool((above | below)[seg].any()) and _reached_in_time(
            pr, trace, h, P_lim, float(np.max(ymax[seg])), settle_tol,
            float(np.max(T_top[seg])) if V_max is not None else math.inf)
    reach_holds = [abs(h["mean_error"]) for h in holds if h["reachable"]]
    unsettled = [s for s in settling if s["settling_time"] is None and s["kind"] == "reference"]
    volts = "" if V_max is None else f", V <= {V_max:.4g} V"
    for s in unsettled:
        warnings_.append(f"reference step at t = {s['time']:.4g} s not reached within "
                         f"+-{settle_tol:g} before the next event (limits: 0 <= P <= "
                         f"{P_lim:.4g} W, T <= {T_max} K{volts}, passive cooling)")
    if viol:
        warnings_.append(f"temperature limit {T_max} K exceeded in {viol} samples")
    return base | {
        "rmse": rmse,
        "max_abs_error_settled": max_err_settled,
        "hold_offsets": holds,
        "max_hold_offset": float(max(reach_holds)) if reach_holds else math.nan,
        "settling_times": settling,
        "max_temperature": float(np.nanmax(trace.T)),
        "limit_violations": viol,
        "energy_J": float(np.nansum(trace.P) * dt),
        "solve_p50_ms": float(np.percentile(st, 50)) if st.size else math.nan,
        "solve_p95_ms": float(np.percentile(st, 95)) if st.size else math.nan,
        "solve_max_ms": float(np.max(st)) if st.size else math.nan,
        "warnings": warnings_,
        "reference_reachable": not (above.any() or below.any() or unsettled),
    }


# ------------------------------------------------------------------------------ outputs
def write_csv(trace: Trace, path: Path):
    """``track.csv``: one row per sample (SI units; see :class:`Trace`).

    Row k is the instant t_k = ``time``: ``F_load`` and ``T_amb`` are the values applied from
    t_k on, ``contraction`` and ``T`` the plant's noise-free values at t_k under them,
    ``contraction_measured`` the measurement the controller got at t_k, ``T_est``, ``F_est``,
    ``d_est`` its estimate at t_k, ``P_heat`` the power it chose at t_k and held over
    [t_k, t_k + dt) (with a voltage drive: the power it meant, in its model, and ``V`` the
    voltage applied)."""
    cols = ["time", "reference", "contraction", "measured", "T", "P", "F_load", "T_amb",
            "T_est", "F_est", "d_est", "solve_ms"] + (["V"] if trace.V is not None else [])
    names = {"P": "P_heat", "measured": "contraction_measured"}
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([names.get(c, c) for c in cols])
        arr = (np.column_stack([getattr(trace, c) for c in cols]) if trace.time.size
               else np.empty((0, len(cols))))
        for row in arr:
            w.writerow([f"{v:.10g}" for v in row])


def write_png(trace: Trace, path: Path, T_max: float, P_max: float, title: str = ""):
    """``track.png``: contraction, temperature, power and load against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True,
                           gridspec_kw={"height_ratios": [3, 3, 3, 1.4]})
    t = trace.time
    ax[0].plot(t, 100 * trace.reference, "k--", lw=1.2, label="reference")
    ax[0].plot(t, 100 * trace.contraction, "C0", lw=1.2, label="contraction")
    ax[0].set_ylabel("contraction [%]")
    ax[0].legend(loc="best")
    ax[0].grid(alpha=0.3)
    ax[1].plot(t, trace.T, "C3", label="temperature")
    if np.isfinite(trace.T_est).any():
        ax[1].plot(t, trace.T_est, "C1:", label="estimate")
    ax[1].axhline(T_max, color="r", ls="--", lw=1, label=f"T_max = {T_max:g} K")
    if t.size and np.ptp(trace.T_amb) > 0:
        ax[1].step(t, trace.T_amb, "0.4", where="post", lw=1, label="ambient")
    ax[1].set_ylabel("T [K]")
    ax[1].legend(loc="best")
    ax[1].grid(alpha=0.3)
    ax[2].step(t, trace.P, "C2", where="post", label="heating power")
    ax[2].axhline(P_max, color="g", ls="--", lw=1, label=f"P_max = {P_max:.3g} W")
    ax[2].set_ylabel("P [W]")
    ax[2].legend(loc="best")
    ax[2].grid(alpha=0.3)
    ax[3].step(t, trace.F_load, "0.3", where="post", label="hanging load (not told to "
               "the controller)")
    if np.isfinite(trace.F_est).any():
        ax[3].plot(t, trace.F_est, "C1:", label="estimate")
    ax[3].set_ylabel("load [N]")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="best", fontsize=8)
    ax[3].grid(alpha=0.3)
    if trace.status != "ok" and t.size:
        for a in ax:
            a.axvline(trace.error_time, color="k", lw=0.8, ls=":")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------ entry point
@dataclass
class TrackingSettings:
    """One closed-loop tracking experiment (SI units). ``run_tracking(**fields)`` builds one.

    ``reference`` (a CSV path or a :class:`Reference`) overrides ``scenario``; a CSV runs to
    its last time unless ``duration`` is given. ``load`` [N] is the initial hanging load (the
    controllers are told it), ``load_steps`` the unannounced changes ``[(time, load), ...]``
    (default: the scenario's), ``T_amb`` [K] the initial ambient and ``ambient_steps`` its
    changes ``[(time, K), ...]`` (default: the scenario's), told to the controller only with
    ``tell_ambient``. ``params`` is the controller's model (default ``paper_3x3``);
    ``plant`` is ``"fmu"`` (the FMU of ``params``, or ``fmu_path``, which may have other
    parameters), ``"library"``, or any object implementing the
    :class:`~tcp_muscle.controllers.protocols.Plant` protocol (a hardware driver, another
    simulator, a :mod:`tcp_muscle.runtime.sensors` wrapper): the loop sets its inputs
    ``P_heat`` [W], ``F_load`` [N] and ``T_amb`` [K], gives the controller what ``step`` and
    ``measure`` return, and reads only ``T``, ``length`` and ``contraction`` through ``read``
    for the metrics; the caller keeps it (the run does not close it). ``plant_params`` are
    the plant's own parameters when they differ from the controller's model (see
    :func:`make_plant`; with a Plant object: what the summary's reachability warnings and the
    bound use). ``T0`` is the plant's initial temperature (default ambient), ``T0_guess``
    the estimator's. ``sensor_delay`` [s]
    tells the estimator the length's delay (any value; between two samples the length's
    prediction is interpolated), ``T_sensor_lag`` [s] and
    ``T_sensor_at`` (``"core"`` or ``"surface"`` of a two-node model) the thermometer's lag and
    placement, ``length_sensor_lag`` [s] the length sensor's first-order time constant (the
    estimator's, so the MPC's and a PID's with a measured temperature). ``drive`` is the
    plant's heating input: ``"power"`` (``P_heat`` [W]) or ``"voltage"`` (``V`` [V]; the
    controllers plan in power and convert with their model's resistance,
    :mod:`tcp_muscle.controllers.drive`), with the voltage limit ``V_max`` [V] (default: the
    voltage that heats with ``P_max`` at ``T_max``; ``P_max`` still holds).
    ``measure_resistance`` gives the estimator the heater's measured resistance ``R`` [Ohm]
    (noise std ``noise_resistance``, also the plant's measurement noise) instead of a
    thermocouple (self-sensing; the plant then measures no temperature); with
    ``calibrate_resistance`` (default) and the muscle starting at ambient, the first
    resistance calibrates the model's ``R_ref``. ``plant_sensors`` gives the simulated plant
    the sensors of a rig, *not* told to the controller (keywords of
    :func:`tcp_muscle.runtime.sensors.rig_plant`: ``length_delay``, ``T_lag``, ``T_sensor``,
    ``outlier_rate``, ``outlier_size``, ``dropout_rate``, ``length_quantum``, ``length_lag``,
    ``actuation_delay``, ``supply_limit``). ``supply_limit`` [W, or V with a voltage drive]
    *tells* the controllers a supply limit: their power limit ``P_max`` (``V_max``) is at most
    it, so neither the estimator's model nor the PID's believes in a power the supply cannot
    give (the summary's ``supply_limit_told``).
    ``mpc`` and ``estimator`` hold overrides of
    :class:`~tcp_muscle.controllers.mpc.MPCSettings` and
    :class:`~tcp_muscle.controllers.estimator.EKFSettings`.
    """

    controller: str = "mpc"
    scenario: str | None = "standard"
    reference: str | Path | Reference | None = None
    duration: float | None = None
    load: float | None = None
    load_steps: Sequence[tuple[float, float]] | None = None
    T_amb: float = 298.15
    ambient_steps: Sequence[tuple[float, float]] | None = None
    tell_ambient: bool = False
    params: Params | None = None
    plant: Any = "fmu"
    plant_params: Params | None = None
    fmu_path: Path | None = None
    dt: float = 0.2
    T_max: float = DEFAULT_T_MAX
    P_max: float | None = None
    T0: float | None = None
    T0_guess: float | None = None
    noise_length: float = 1e-5
    seed: int = 0
    use_temperature: bool = False
    solver: str = "c"              # the MPC's solve: "c" (the C core), "gn" (Python), ...
    bound: bool = False
    strain_limit: bool = True
    k_sigma: float = 2.0
    sensor_delay: float = 0.0
    T_sensor_lag: float = 0.0
    T_sensor_at: str = "core"
    length_sensor_lag: float = 0.0
    supply_limit: float | None = None
    drive: str = "power"
    V_max: float | None = None
    measure_resistance: bool = False
    noise_resistance: float = 2e-3
    calibrate_resistance: bool = True
    plant_sensors: dict = field(default_factory=dict)
    mpc: dict = field(default_factory=dict)
    estimator: dict = field(default_factory=dict)

    def check(self) -> None:
        """Refuse values out of range (``ValueError`` naming the setting, value and range)."""
        from tcp_muscle.model.coil import T_MAX as MODEL_T_MAX
        from tcp_muscle.model.coil import T_MIN as MODEL_T_MIN

        check_sample_time(self.dt)
        rig = ("length_delay", "T_lag", "T_sensor", "outlier_rate", "outlier_size",
               "dropout_rate", "length_quantum", "length_lag", "actuation_delay",
               "supply_limit")
        for k in self.plant_sensors:
            if k not in rig:
                raise ValueError(f"plant_sensors key {k!r} is unknown; allowed: "
                                 f"{', '.join(rig)}")
        if self.plant_sensors:
            from tcp_muscle.runtime.sensors import rig_plant

            class _Probe:                  # the wrappers check their values when made
                def set_inputs(self, **v): ...
                def step(self, dt): return {"length": 0.0, "T": 0.0}
                def measure(self): return {"length": 0.0, "T": 0.0}
                def read(self, *n): return {"T": 298.15, "T_surface": 298.15, "length": 0.1}
                def close(self): ...

            rig_plant(_Probe(), **dict(self.plant_sensors))
        if not (math.isfinite(self.noise_length) and self.noise_length >= 0):
            raise ValueError(f"noise_length = {self.noise_length!r} m is out of range; "
                             "allowed: >= 0 m")
        if not (math.isfinite(self.T_amb) and MODEL_T_MIN <= self.T_amb <= MODEL_T_MAX):
            raise ValueError(f"T_amb = {self.T_amb!r} K is out of range; allowed: the model's "
                             f"[{MODEL_T_MIN}, {MODEL_T_MAX}] K")
        if not (math.isfinite(self.T_max) and self.T_amb < self.T_max <= MODEL_T_MAX):
            raise ValueError(f"T_max = {self.T_max!r} K is out of range; allowed: "
                             f"({self.T_amb}, {MODEL_T_MAX}] K (above ambient, within the "
                             "model's temperature range)")
        if self.P_max is not None and not (math.isfinite(self.P_max) and self.P_max > 0):
            raise ValueError(f"P_max = {self.P_max!r} W is out of range; allowed: > 0 W")
        if self.supply_limit is not None and not (
                isinstance(self.supply_limit, (int, float)) and math.isfinite(self.supply_limit)
                and self.supply_limit > 0):
            raise ValueError(f"supply_limit = {self.supply_limit!r} W (or V with a voltage "
                             "drive) is out of range; allowed: > 0, or None")
        if self.load is not None and not (math.isfinite(self.load) and self.load >= 0):
            raise ValueError(f"load = {self.load!r} N is out of range; allowed: [0, inf) N")
        for ts, Ta in self.ambient_steps or ():
            if not (math.isfinite(ts) and ts >= 0 and math.isfinite(Ta)
                    and MODEL_T_MIN <= Ta < self.T_max):
                raise ValueError(f"ambient step {ts}:{Ta} is out of range; allowed: time >= 0 "
                                 f"s, ambient in [{MODEL_T_MIN}, {self.T_max}) K")
        if isinstance(self.plant, str):
            if self.plant == "library" and self.fmu_path is not None:
                raise ValueError("plant = 'library' with an FMU file: choose one")
            if self.plant not in ("fmu", "library"):
                raise ValueError(f"plant = {self.plant!r} is unknown; allowed: fmu, library, "
                                 "or an object implementing the Plant protocol")
        else:
            from tcp_muscle.controllers.protocols import Plant

            if not isinstance(self.plant, Plant):
                missing = [m for m in ("set_inputs", "step", "measure", "read", "close")
                           if not callable(getattr(self.plant, m, None))]
                raise ValueError(f"plant = {type(self.plant).__name__} object does not "
                                 f"implement the Plant protocol (missing {missing}); allowed: "
                                 "fmu, library, or an object with set_inputs, step, measure, "
                                 "read and close")
            if self.fmu_path is not None:
                raise ValueError("plant = a Plant object with an FMU file: choose one")
        if self.controller not in ("mpc", "pid") and not self.controller.startswith("fmu:"):
            raise ValueError(f"controller = {self.controller!r} is unknown; allowed: mpc, pid, "
                             "fmu:CTRL.fmu")
        for name, v in (("sensor_delay", self.sensor_delay), ("T_sensor_lag", self.T_sensor_lag),
                        ("length_sensor_lag", self.length_sensor_lag)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r} s is out of range; allowed: [0, inf) s")
        if self.drive not in ("power", "voltage"):
            raise ValueError(f"drive = {self.drive!r} is unknown; allowed: power, voltage")
        if self.V_max is not None:
            from tcp_muscle.controllers.drive import check_voltage_limit

            check_voltage_limit(self.V_max)
            if self.drive != "voltage":
                raise ValueError(f"V_max = {self.V_max!r} V with drive = {self.drive!r}: a "
                                 "voltage limit needs drive = 'voltage'")
        if not (isinstance(self.noise_resistance, (int, float))
                and math.isfinite(self.noise_resistance) and self.noise_resistance >= 0):
            raise ValueError(f"noise_resistance = {self.noise_resistance!r} Ohm is out of "
                             "range; allowed: [0, inf) Ohm")
        if self.measure_resistance:
            if self.use_temperature:
                raise ValueError("measure_resistance with use_temperature: the resistance "
                                 "replaces the thermocouple; choose one")
            if self.params is not None and self.params.alpha_R == 0.0:
                raise ValueError("measure_resistance with parameter 'alpha_R' = 0.0: the "
                                 "resistance carries no temperature; allowed: alpha_R != 0")
            if self.plant == "fmu" and self.fmu_path is None and self.drive == "power":
                raise ValueError("measure_resistance with the power-driven FMU plant: that FMU "
                                 "has no output R; allowed: drive = 'voltage' (its FMU "
                                 "reports R) or plant = 'library'")
        if self.T_sensor_at not in ("core", "surface"):
            raise ValueError(f"T_sensor_at = {self.T_sensor_at!r} is unknown; allowed: core, "
                             "surface")
        if self.T_sensor_at == "surface" and (
                self.params is None or thermal.n_states(self.params) != 2):
            raise ValueError("T_sensor_at = 'surface' needs a two-node controller model "
                             "(params with thermal_nodes = 'two')")

    def make_scenario(self) -> Scenario:
        """The :class:`Scenario` these settings run (reference, schedules, duration)."""
        if self.reference is not None:
            ref = self.reference if isinstance(self.reference, Reference) \
                else reference_from_csv(self.reference)
            last = getattr(ref, "last_time", None)
            dur = self.duration or (last if last and last > 0 else 60.0)
            sc = Scenario(ref.name, ref, dur, 0.981, [], self.T_amb)
        elif (self.scenario or "standard") == "standard":
            # in the units of the controller's model and the told load
            try:
                sc = standard_for(self.params or presets.paper_3x3(), self.load, self.T_amb,
                                  self.duration)
            except ValueError as e:
                sc = scenario("standard", self.duration)
                sc.T_amb = self.T_amb
                sc.warnings.append(f"{e}; the unscaled standard reference is run (the told "
                                   "load and its 1.5x step), mostly unreachable")
                if self.load is not None:
                    sc.load_steps = [(t, F / 0.981 * float(self.load)) for t, F in
                                     sc.load_steps]
        else:
            sc = scenario(self.scenario or "standard", self.duration)
            sc.T_amb = self.T_amb if self.T_amb != 298.15 else sc.T_amb
        if self.load is not None:
            sc.load = float(self.load)
        if self.load_steps is not None:
            sc.load_steps = [(float(a), float(b)) for a, b in self.load_steps]
        if self.ambient_steps is not None:
            sc.ambient_steps = [(float(a), float(b)) for a, b in self.ambient_steps]
        for ts, Fs in sc.load_steps:
            if not (math.isfinite(Fs) and Fs >= 0 and math.isfinite(ts) and ts >= 0):
                raise ValueError(f"load step {ts}:{Fs} is out of range (time >= 0 s, "
                                 "load >= 0 N)")
        return sc


#: [K] the estimator's initial std of T when the muscle starts at the ambient temperature
#: (None: the estimator's own P0_T; 1 K made a plant with other mechanics, a coil radius x0.9,
#: book its length error at rest to the load and overheat by 12 K on ``unreachable``)
AMBIENT_START_STD: float | None = None


def _ambient_start(st: TrackingSettings) -> dict:
    """The estimator overrides of ``st`` for a muscle that starts at rest at the ambient
    temperature (neither the plant's initial temperature nor the estimator's guess given):
    with ``measure_resistance`` and ``calibrate_resistance`` the first resistance calibrates
    the model's ``R_ref`` (:class:`~tcp_muscle.controllers.estimator.EKFSettings`
    ``calibrate_R_ref``); with :data:`AMBIENT_START_STD` set (off by default, see there) the
    initial std of T is that instead of the estimator's 20 K."""
    est = dict(st.estimator)
    if st.T0 is None and st.T0_guess is None:
        if AMBIENT_START_STD is not None:
            est.setdefault("P0_T", AMBIENT_START_STD)
        if st.measure_resistance and st.calibrate_resistance:
            est.setdefault("calibrate_R_ref", True)
    return est


def load_warning(trace: Trace, told: float, dt: float, band: float | None = None,
                 min_duration: float = 1.0, open_loop: bool = False) -> str | None:
    """One warning when the controller's load estimate ``trace.F_est`` [N] stays outside the
    band ``told +- band`` [N] (default ``max(0.15 N, 10 % of told)``) for at least
    ``min_duration`` [s] in a row (a single-sample tentative jump is not an estimate): the
    estimated load (median, range) against the told one, with the time and duration.
    ``open_loop``: the load was estimated at an open-loop model temperature (the length-only
    PID), so a heat loss unlike the model's shows the same way and is named as a cause."""
    F = np.asarray(trace.F_est, dtype=float)
    if band is None:
        band = max(0.15, 0.1 * abs(told))
    out = np.isfinite(F) & (np.abs(F - told) > band)
    n_min = max(1, int(round(min_duration / dt)))
    keep = np.zeros_like(out)
    i = 0
    while i < len(out):
        if out[i]:
            j = i
            while j < len(out) and out[j]:
                j += 1
            if j - i >= n_min:
                keep[i:j] = True
            i = j
        else:
            i += 1
    if not keep.any():
        return None
    idx = np.flatnonzero(keep)
    t = trace.time
    Fk = F[keep]
    return (f"load estimate {float(np.median(Fk)):.4g} N (median; {Fk.min():.4g} to "
            f"{Fk.max():.4g} N) differs from the told load {told:.4g} N by more than "
            f"{band:.3g} N for {keep.sum() * dt:.4g} s (t = {t[idx[0]]:.4g} to {t[idx[-1]]:.4g} "
            "s): an untold load or load change?"
            + (" Or a heat loss unlike the model's (a fan, a draught, an ambient change): this "
               "load is estimated at the model's open-loop temperature, which such a change "
               "moves away from the muscle's." if open_loop else "")
            + " The strain limit was applied to the estimate")


def _samples(n: int, channel: str) -> str:
    return f"{n} {channel} sample{'s' * (n != 1)}"


#: the causes an inconsistency warning names (the estimator's; the length-only PID's model)
CAUSES = "an unmodelled delay, sensor placement or load change?"
OPEN_LOOP_CAUSES = ("a heat loss unlike the model's (a fan, a draught, an ambient change: the "
                    "PID's thermal model runs open loop on the applied power), an untold load "
                    "change or an unmodelled sensor delay?")


def apply_consistency(summary: dict, intervals: Sequence[dict],
                      outliers: dict[str, int] | None = None, causes: str = CAUSES) -> None:
    """Add the estimator's consistency to ``summary``: ``estimator_consistent``, the flagged
    ``inconsistencies`` (``channel``, ``start`` [s], ``end`` [s], ``sigma`` [std]) and one
    warning per channel, which also counts that channel's ``outliers`` (samples the innovation
    gate rejected: one cause, such as an untold delay, gives one line); a channel with outliers
    only gets a line of its own; ``causes`` is the warning's list of possible causes. A run
    with any inconsistency never claims the reference was
    "followed as closely as the limits permit" (the limits were applied to an estimate the
    measurements contradicted)."""
    summary["estimator_consistent"] = not intervals
    summary["inconsistencies"] = [dict(iv) for iv in intervals]
    out = outliers or {}
    # one warning per channel: the intervals' count, total duration, span and largest size
    channels = dict.fromkeys(iv["channel"] for iv in intervals)
    for ch in channels:
        ivs = [iv for iv in intervals if iv["channel"] == ch]
        dur = sum(iv["end"] - iv["start"] for iv in ivs)
        sig = max(iv["sigma"] for iv in ivs)
        where = (f"t = {ivs[0]['start']:.4g} to {ivs[0]['end']:.4g} s" if len(ivs) == 1 else
                 f"{len(ivs)} intervals between t = {ivs[0]['start']:.4g} and "
                 f"{ivs[-1]['end']:.4g} s")
        summary["warnings"].append(
            f"estimator inconsistent: the {ch} measurements are up to {sig:.3g} sigma "
            f"(RMS over the window) from the model's prediction for {dur:.3g} s in all "
            f"({where}): {causes} The limits held for the estimate, which may be off"
            + ("; the back-off was widened" if causes == CAUSES else "")
            + (f"; outliers rejected by the innovation gate: {_samples(out[ch], ch)}"
               if out.get(ch) else ""))
    rest = {ch: n for ch, n in out.items() if n > 0 and ch not in channels}
    if rest:
        summary["warnings"].append("outliers rejected by the estimator's innovation gate: "
                                   + ", ".join(_samples(n, ch) for ch, n in rest.items()))
    if intervals:
        summary["warnings"] = [w.replace(FOLLOWED, "; the limits were applied to an estimate "
                                         "the measurements contradicted")
                               for w in summary["warnings"]]


def run_experiment(settings: TrackingSettings, out_dir: str | Path | None = None,
                   png: bool = True, return_trace: bool = False) -> dict:
    """Run the closed-loop experiment ``settings`` and return its summary (written to
    ``out_dir`` as ``summary.json`` with ``track.csv`` and ``track.png`` when given).

    The summary's ``status`` is ``"ok"`` or ``"plant_error"``; after a plant error it holds
    ``error`` (one line naming the limit, the time and the values) and ``plant_error`` (its
    ``limit``, ``time``, ``message``), with the metrics of the samples recorded before it.
    ``bound=True`` adds ``rmse_bound`` (a lower bound: the best RMSE any controller can reach on
    this run under the same limits, the strain limit included, knowing the load schedule in
    advance: :func:`~tcp_muscle.controllers.bound.tracking_bound`, ``mode="clairvoyant"``)
    and ``rmse_over_bound``, and ``rmse_replanning`` with ``rmse_over_replanning`` (one
    strategy, not a bound: plan as if the load stays, re-plan at each change, ``mode="causal"``;
    a controller that hedges can beat it); about 1-2 s each per 240 s, computed for the
    plant's parameters when known (``bound_model``).
    """
    st = settings
    st.check()
    p = st.params or presets.paper_3x3()
    sc = st.make_scenario()
    # steps the caller gave (not a shortened scenario's own) that fall after the end
    late = [ts for ts, _ in st.load_steps or () if ts >= sc.duration - 1e-9]
    late_amb = [ts for ts, _ in st.ambient_steps or () if ts >= sc.duration - 1e-9]
    pr = prediction(p)
    T_amb = sc.T_amb
    P_max = st.P_max if st.P_max is not None else default_power_limit(p, st.T_max, T_amb)
    V_max_ctrl = st.V_max
    if st.supply_limit is not None:          # told: the controllers' limit is at most it
        if st.drive == "voltage":
            from tcp_muscle.controllers.drive import default_voltage_limit

            V_max_ctrl = min(default_voltage_limit(p, P_max, st.T_max) if st.V_max is None
                             else st.V_max, float(st.supply_limit))
        else:
            P_max = min(P_max, float(st.supply_limit))
    ctrl = make_controller(st.controller, p, st.dt, st.T_max, P_max, T_amb, sc.load,
                           st.T0_guess, st.use_temperature, st.solver, st.noise_length,
                           estimator=_ambient_start(st), strain_limit=st.strain_limit,
                           k_sigma=st.k_sigma, sensor_delay=st.sensor_delay,
                           T_sensor_lag=st.T_sensor_lag, T_sensor_at=st.T_sensor_at,
                           drive=st.drive, V_max=V_max_ctrl,
                           use_resistance=st.measure_resistance,
                           noise_resistance=st.noise_resistance,
                           length_sensor_lag=st.length_sensor_lag, **st.mpc)
    T_start = T_amb if st.T0 is None else float(st.T0)
    plant_p, plant_model = p, "controller"
    own_plant = isinstance(st.plant, str)
    if st.plant_params is not None:
        plant_p, plant_model = st.plant_params, "plant (the plant's parameters)"
    elif own_plant and st.plant == "fmu" and st.fmu_path is not None:
        check_fmu_file(st.fmu_path, "fmu_path")
        fp = fmu_params(st.fmu_path)
        if fp is not None:
            plant_p, plant_model = fp, "plant (the FMU's parameter start values)"
        else:
            plant_model = "controller (the FMU does not carry its parameters)"
    elif not own_plant:
        plant_model = "controller (a user's plant: its parameters are unknown)"
    else:
        plant_model = "plant (= the controller's model)"
    pl: Any = None
    if own_plant:
        try:
            pl = make_plant(st.plant, p, T_start, T_amb, sc.load, st.noise_length, st.seed,
                            st.fmu_path, st.plant_params, drive=st.drive,
                            measure_resistance=st.measure_resistance,
                            noise_resistance=st.noise_resistance)
        except (RuntimeError, ArithmeticError) as e:       # the FMU refused its start state
            empty: dict[str, Any] = {k: np.zeros(0) for k in ARRAYS}
            trace = Trace(**empty, status="plant_error",
                          error=_plant_message(e), error_time=0.0)
    else:
        pl = st.plant
    if pl is not None and st.plant_sensors:
        from tcp_muscle.runtime.sensors import rig_plant

        rig_kw: dict[str, Any] = {"seed": st.seed} | dict(st.plant_sensors)
        pl = rig_plant(pl, **rig_kw)
    if pl is not None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                trace = run_loop(pl, ctrl, sc.reference, sc.duration, st.dt, sc.load,
                                 sc.load_steps, T_amb, L0=pr.L0, ambient_steps=sc.ambient_steps,
                                 tell_ambient=st.tell_ambient)
        finally:
            if own_plant:
                pl.close()
            if hasattr(ctrl, "close"):      # a controller FMU
                ctrl.close()
    drive = getattr(ctrl, "drive", None)
    V_max = drive.V_max if drive is not None else None
    from tcp_muscle.runtime.sensors import reported_supply_limit

    supply = reported_supply_limit(pl)
    P_plant, V_plant = P_max, V_max
    if supply is not None and V_max is not None:
        V_plant = min(V_max, supply)
    elif supply is not None:
        P_plant = min(P_max, supply)
    if supply is not None:
        limits = (f"plant: it reports a supply limit of {supply:.4g} "
                  f"{'V' if V_max is not None else 'W'}")
    elif own_plant:
        limits = "plant (= the controller's limits)"
    else:
        limits = ("model: the plant reports no limits of its own (a supply_limit attribute); "
                  "reachability and the bound are stated for the controller's limits")
    summary = summarize(trace, st.T_max, P_max, st.dt, plant_p, sc.load_steps, st.controller,
                        ambient_steps=sc.ambient_steps, V_max=V_plant,
                        P_plant=P_plant if supply is not None and V_max is None else None)
    if st.supply_limit is not None:
        unit = "V" if st.drive == "voltage" else "W"
        limits += (f"; a supply limit of {st.supply_limit:.4g} {unit} told to the controller "
                   f"(its {'V_max' if unit == 'V' else 'P_max'} is at most that)")
        summary["supply_limit_told"] = float(st.supply_limit)
    summary["reachability_limits"] = limits
    if P_plant < P_max:
        summary["P_max_plant"] = P_plant
    summary.update({"scenario": sc.name,
                    "plant": st.plant if own_plant else type(st.plant).__name__, "load_N": sc.load,
                    "load_steps": [list(x) for x in sc.load_steps], "T_amb": T_amb,
                    "ambient_steps": [list(x) for x in sc.ambient_steps],
                    "ambient_told": st.tell_ambient, "use_temperature": st.use_temperature,
                    "measure_resistance": st.measure_resistance, "drive": st.drive,
                    "warnings_model": plant_model})
    if drive is not None:
        V = trace.V if trace.V is not None else np.zeros(0)
        summary.update({"V_max": drive.V_max,
                        "max_voltage": float(np.nanmax(V)) if V.size else math.nan,
                        "voltage_violations": int(np.sum(V > drive.V_max * (1 + 1e-12)))})
    summary["warnings"] += sc.warnings
    open_loop = st.controller == "pid" and not (st.use_temperature or st.measure_resistance)
    if open_loop and st.length_sensor_lag > 0:
        summary["warnings"].append(f"length_sensor_lag = {st.length_sensor_lag:g} s not used: "
                                   "the length-only PID has no estimator to tell (measure a "
                                   "temperature, or use the MPC)")
    lw = load_warning(trace, sc.load, st.dt, open_loop=open_loop) \
        if trace.F_est is not None else None
    if lw is not None:
        summary["warnings"] = [w.replace(FOLLOWED, "; the limits were applied to a load "
                                         "estimate unlike the told load")
                               for w in summary["warnings"]] + [lw]
    for ts in late:
        summary["warnings"].append(f"load step at t = {ts:g} s is after the end of the run "
                                   f"({sc.duration:g} s): not applied")
    for ts in late_amb:
        summary["warnings"].append(f"ambient step at t = {ts:g} s is after the end of the run "
                                   f"({sc.duration:g} s): not applied")
    if trace.status != "ok":
        limit, msg = diagnose_plant_error(plant_p, trace, st.dt)
        if limit == "plant_error" and trace.error_limit not in ("", "plant_error"):
            limit, msg = trace.error_limit, trace.error   # e.g. at a load step: the plant's word
        line = (f"plant error at t = {trace.error_time:.4g} s ({limit}): {msg}; the run "
                f"stopped, {trace.time.size} samples recorded")
        summary["error"] = line
        summary["plant_error"] = {"limit": limit, "time": trace.error_time, "message": msg,
                                  "plant_message": trace.error}
        summary["warnings"].append(line)
    if st.bound:
        from tcp_muscle.controllers.bound import tracking_bound

        summary["bound_model"] = plant_model
        try:
            if sc.ambient_steps:
                raise RuntimeError("the bound assumes a constant ambient temperature")
            if trace.status != "ok":
                raise RuntimeError("the run stopped at a plant error")
            args = (plant_p, sc.reference, sc.duration, st.dt, sc.load, sc.load_steps,
                    st.T_max, P_plant, T_amb, T_start)
            strain = True                  # the plant's limit, whatever the controller is told
            b = tracking_bound(*args, mode="clairvoyant", V_max=V_plant, strain=strain)
            summary["rmse_bound"] = b.rmse
            summary["rmse_over_bound"] = summary["rmse"] / b.rmse if b.rmse > 0 else math.nan
            rp = tracking_bound(*args, mode="causal", V_max=V_plant, strain=strain)
            summary["rmse_replanning"] = rp.rmse
            summary["rmse_over_replanning"] = summary["rmse"] / rp.rmse if rp.rmse > 0 else \
                math.nan
        except RuntimeError as e:
            summary["rmse_bound"] = None
            summary["rmse_over_bound"] = None
            summary["rmse_replanning"] = None
            summary["rmse_over_replanning"] = None
            summary["warnings"].append(f"tracking bound not computed: {e}")
    if getattr(ctrl, "estimator", None) is not None:
        apply_consistency(summary, ctrl.estimator.monitor.intervals(st.dt),
                          ctrl.estimator.outliers)
    elif getattr(ctrl, "consistency", None) is not None:
        apply_consistency(summary, ctrl.consistency.monitor.intervals(st.dt),
                          causes=OPEN_LOOP_CAUSES)
    if st.controller == "mpc":
        summary["solver"] = st.solver
        summary["horizon_s"] = float(ctrl.mpc.h.sum())
        summary["control_intervals"] = int(ctrl.mpc.N)
        summary["estimator"] = {"heat_disturbance": ctrl.estimator.n_core == 3,
                                "load_jumps_detected": len(ctrl.estimator.jumps),
                                "outliers_rejected": dict(ctrl.estimator.outliers),
                                "sensor_delay_s": st.sensor_delay,
                                "T_sensor_lag_s": st.T_sensor_lag,
                                "length_sensor_lag_s": st.length_sensor_lag,
                                "T_sensor_at": st.T_sensor_at}
    elif st.controller == "pid":
        tu = ctrl.tuning
        summary["tuning"] = {"rule": tu.rule, "model": "controller", "Kp": tu.Kp, "Ti": tu.Ti,
                             "Td": tu.Td, "tau_c": tu.tau_c, "gain_margin": tu.gain_margin,
                             "phase_margin_deg": tu.phase_margin}
        if math.isfinite(ctrl.r_max_min):
            summary["strain_guard_contraction"] = ctrl.r_max_min
        summary["samples_held"] = int(getattr(ctrl, "held", 0))
        if summary["samples_held"]:
            n = summary["samples_held"]
            summary["warnings"].append(f"{n} length sample{'s' * (n != 1)} not finite: the "
                                       "PID held its output and integrator")
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(trace, out / "track.csv")
        if png:
            write_png(trace, out / "track.png", st.T_max, P_max,
                      f"{st.controller.upper()} - {sc.name}: RMSE {summary['rmse']:.4g}"
                      + ("" if trace.status == "ok" else " (stopped: plant error)"))
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    if return_trace:
        summary["_trace"] = trace
    return summary


def run_tracking(controller: str = "mpc", scenario_name: str | None = "standard",
                 reference: str | Path | Reference | None = None,
                 out_dir: str | Path | None = None, *, png: bool = True,
                 return_trace: bool = False, **kw) -> dict:
    """:func:`run_experiment` with :class:`TrackingSettings` given as keywords (its fields);
    other keywords are :class:`~tcp_muscle.controllers.mpc.MPCSettings` overrides."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(TrackingSettings)}
    fields_ = {k: v for k, v in kw.items() if k in names}
    extra = {k: v for k, v in kw.items() if k not in names}
    fields_["mpc"] = {**fields_.get("mpc", {}), **extra}
    st = TrackingSettings(controller=controller, scenario=scenario_name, reference=reference,
                          **fields_)
    return run_experiment(st, out_dir, png=png, return_trace=return_trace)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)
