"""Step responses of the muscle FMU: a heating step, then cool-down, for each power (or
voltage, or current).

For every level the FMU (through :class:`~tcp_muscle.runtime.plant.FMUPlant`) is started at
the equilibrium ``T = T_amb`` under the hanging load, heated with ``P`` [W] (the power drive;
``V`` [V] for an FMU driven by voltage, ``I`` [A] by current) for the heating phase and left to
cool with the input at 0 for the cool-down phase. For the voltage and current drives the
heating power is the FMU's output ``P_heat`` = V^2 / R(T, contraction) (or I^2 R): the
linearisation is driven by it, and the first-order fit's gain is per watt of the heating power
at the end of the heating phase. The heating phase is summarised
with python-control's :func:`control.step_info` (on the deviation from the initial value), a
first-order model ``K / (tau s + 1)`` identified from the response by least squares, and the
linearisation of the library model at the initial operating point as a python-control LTI system:

    d(dT)/dt = (dP - G dT) / C,     d(contraction) = -(dL/dT) / L0 * dT

with ``C = thermal.heat_capacity``, ``G = thermal.conductance`` and ``dL/dT`` from
:func:`tcp_muscle.model.coil_sensitivity`. Both models are simulated (zero-order hold, exact
for the held inputs) over the whole heating and cool-down schedule and plotted over the FMU
response. The summary's ``linearisations`` repeat it at the
steady state of each step's heating power (:func:`operating_point_linearisation`), with the
time constant there: the temperature-dependent options (natural heat loss) are faster hot.

A current-driven step above the safe current (:func:`current_limits`: its steady state reaches
the material law's upper temperature; with the linear heat loss and alpha_R > 0 no steady state
exists above the critical current) that ends early ends as ``thermal_runaway``, naming the safe
current, whatever limit of the model (a mechanical overload, the temperature range) stopped it.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tcp_muscle.identification.lti import linearise as ode_linearisation
from tcp_muscle.model import (
    Params,
    coil_equilibrium,
    coil_sensitivity,
    electrical,
    section_constants,
    thermal,
)
from tcp_muscle.model.parameters import MATERIAL_T_RANGE
from tcp_muscle.runtime.cache import cached_fmu
from tcp_muscle.runtime.plant import FMUPlant, PlantError, check_fmu_file, run_open_loop

__all__ = ["StepCase", "linearise", "first_order_fit", "step_metrics", "simulate_step",
           "run_step_experiment", "DRIVE_INPUTS", "fmu_drive", "operating_point_linearisation",
           "current_limits"]

#: the heating input of each drive: (name, unit)
DRIVE_INPUTS = {"power": ("P_heat", "W"), "voltage": ("V", "V"), "current": ("I", "A")}


def fmu_drive(fmu_path: Path) -> str:
    """The drive of an FMU (``"power"``, ``"voltage"`` or ``"current"``): which heating input
    (``P_heat``, ``V`` or ``I``) it has. ValueError if it has none of them."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path), validate=False)
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    found = [d for d, (name, _) in DRIVE_INPUTS.items() if name in inputs]
    if len(found) != 1:
        raise ValueError(f"FMU {str(fmu_path)!r} has inputs {sorted(inputs)}: none (or more than "
                         "one) of the heating inputs P_heat, V, I")
    return found[0]


# ---------------------------------------------------------------------------------------------
# Models of the response
# ---------------------------------------------------------------------------------------------


def linearise(p: Params, temperature: float, load: float, ambient: float | None = None):
    """Linearisation of the library model at ``(temperature [K], load [N])``.

    The library's thermal ODE linearised at the steady state whose core temperature is
    ``temperature`` over ``ambient`` [K] (default: ``temperature``, the rest state) by
    :func:`tcp_muscle.identification.lti.linearise` (for the linear one-node model
    A = -h A_s / C, B = 1 / C at any operating point).

    Returns
    -------
    sys : control.StateSpace
        States ``dT`` [K] (two nodes: ``dT``, ``dT_surface``), input ``dP_heat`` [W],
        outputs ``(dT [K], d contraction [1])`` (T the core temperature).
    info : dict
        ``heat_capacity`` [J/K] (all nodes), ``conductance`` [W/K] (the steady tangent
        dP/dT), ``time_constant`` [s] (the slowest), ``dL_dT`` [m/K], ``dL_dF`` [m/N], ``L0``
        [m], ``dcontraction_dT`` [1/K], the DC gains ``gain_T`` [K/W] and
        ``gain_contraction`` [1/W], and the equilibrium ``contraction`` and ``length``.
    """
    import control

    C = thermal.heat_capacity(p)
    s = coil_equilibrium(p, temperature, load)
    dLdT, dLdF = coil_sensitivity(p, s)
    L0 = section_constants(p).L0
    dc_dT = -dLdT / L0
    Ta = temperature if ambient is None else ambient
    power = float(thermal.power_for_temperature(p, temperature, Ta))
    ode, d = ode_linearisation(p, power, load, Ta)
    A, B, tau = ode.A, ode.B[:, :1], d["time_constants"][0]
    G = 1.0 / d["thermal"]["gain"]
    states = ["T", "T_surface"][:thermal.n_states(p)]
    n = len(states)
    Cy = [[1.0] + [0.0] * (n - 1), [dc_dT] + [0.0] * (n - 1)]
    sys = control.ss(A, B, Cy, [[0.0], [0.0]], inputs=["P_heat"], outputs=["T", "contraction"],
                     states=states, name="linearisation")
    info = {"temperature": float(temperature), "load": float(load), "heat_capacity": C,
            "conductance": G, "time_constant": tau,
            "time_constants": [float(t) for t in d["time_constants"]], "dL_dT": dLdT,
            "dL_dF": dLdF, "L0": L0,
            "dcontraction_dT": dc_dT, "gain_T": 1.0 / G, "gain_contraction": dc_dT / G,
            "contraction": s.contraction, "length": s.length}
    return sys, info


def first_order_fit(t: np.ndarray, y: np.ndarray, power: float) -> dict[str, float]:
    """Fit ``y(t) = y0 + K P (1 - exp(-t / tau))`` to a step response by least squares.

    Parameters
    ----------
    t : array
        Time since the step [s], starting at 0.
    y : array
        Response; ``y[0]`` is taken as ``y0``.
    power : float
        Step amplitude ``P`` [W] (> 0).

    Returns
    -------
    dict
        ``gain`` [unit of y per W], ``time_constant`` [s], ``y0`` and ``rmse`` of the fit.
    """
    from scipy.optimize import curve_fit

    t = np.asarray(t, float)
    y = np.asarray(y, float)
    y0 = float(y[0])
    dy = y - y0
    span = t[-1] - t[0]
    # initial guess: gain from the last sample, time constant from the 63 % crossing
    K0 = dy[-1] / power if dy[-1] != 0 else 1.0
    above = np.nonzero(np.abs(dy) >= 0.632 * abs(dy[-1]))[0]
    tau0 = float(t[above[0]]) if above.size and t[above[0]] > 0 else span / 5

    def model(tt, K, tau):
        return K * power * (1.0 - np.exp(-tt / tau))

    (K, tau), _ = curve_fit(model, t, dy, p0=(K0, max(tau0, 1e-6)),
                            bounds=([-np.inf, 1e-9], [np.inf, np.inf]), method="trf",
                            x_scale="jac", ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=10_000)
    rmse = float(np.sqrt(np.mean((model(t, K, tau) - dy) ** 2)))
    return {"gain": float(K), "time_constant": float(tau), "y0": y0, "rmse": rmse}


def step_metrics(t: np.ndarray, y: np.ndarray) -> dict[str, float | None]:
    """python-control's step metrics of a response ``y(t)`` to a step applied at ``t[0]``.

    ``control.step_info`` is applied to the deviation ``y - y[0]`` (its steady-state value is
    the last sample). ``SteadyStateValue``, ``Peak``, ``SettlingMin`` and ``SettlingMax`` are
    returned as absolute values, the steady-state deviation as ``SteadyStateChange``;
    ``Overshoot`` and ``Undershoot`` are in percent of the change. Times are measured from the
    step and resolved to one sample (no interpolation).
    """
    import control

    t = np.asarray(t, float)
    y = np.asarray(y, float)
    info = control.step_info(y - y[0], timepts=t - t[0])
    out = {k: _num(v) for k, v in info.items()}
    out["SteadyStateChange"] = out["SteadyStateValue"]
    out["SteadyStateValue"] = _num(info["SteadyStateValue"] + y[0])
    for k in ("Peak", "SettlingMin", "SettlingMax"):
        out[k] = _num(info[k] + y[0])
    return out


def _num(v: Any) -> float | None:
    v = float(np.real(v))
    return v if math.isfinite(v) else None


# ---------------------------------------------------------------------------------------------
# One step response
# ---------------------------------------------------------------------------------------------


@dataclass
class StepCase:
    """The response to one power: recorded signals, metrics and the two models."""

    power: float                         # the input level: P [W], V [V] or I [A] by the drive
    data: dict[str, np.ndarray]          # time, P_heat, T, contraction, length, model columns
    metrics: dict[str, dict]             # step_info of "contraction" and "T" (heating phase)
    first_order: dict[str, dict]         # fit of "contraction" and "T" (heating phase)
    wall_time: float                     # [s] of the FMU run
    status: str = "ok"                   # "ok" or the model limit that ended the run early
    error: str = ""                      # the one-line error of a run ended early
    drive: str = "power"                 # the heating input: power, voltage or current
    heating_power: float = 0.0           # [W] at the end of the heating phase


def simulate_step(fmu_path: Path, p: Params, power: float, load: float, heat_duration: float,
                  cool_duration: float, dt: float, ambient: float,
                  interface: str = "ModelExchange",
                  fmu_parameters: dict[str, Any] | None = None,
                  drive: str = "power") -> StepCase:
    """Heat with ``power`` [W] for ``heat_duration`` [s], then cool for ``cool_duration`` [s].

    The muscle starts at ``T = ambient`` [K] under ``load`` [N]; samples every ``dt`` [s].
    ``fmu_parameters`` are passed to :class:`FMUPlant` (FMU parameters by name). ``drive``
    ``"voltage"`` (``"current"``): ``power`` is the voltage [V] (current [A]) of the step and
    the FMU's ``P_heat`` and ``R`` are recorded too.

    A run that reaches a model limit (the FMU fails, :class:`PlantError`) ends there: the case
    holds the samples recorded until then, ``status`` names the limit and ``error`` is the
    one-line message; metrics and models are then left empty.
    """
    import control

    heat_input = DRIVE_INPUTS[drive][0]
    electrical = drive != "power"
    start = {"T": ambient, "T_amb": ambient, "F_load": load, heat_input: 0.0}
    outputs = ("length", "contraction", "T") + (("P_heat", "R") if electrical else ())
    wall = time.perf_counter()
    with FMUPlant(fmu_path, parameters=fmu_parameters, interface=interface, start=start,
                  outputs=outputs) as plant:
        try:
            data = run_open_loop(plant, [(0.0, {heat_input: power}),
                                         (heat_duration, {heat_input: 0.0})],
                                 heat_duration + cool_duration, dt)
        except PlantError as e:
            return StepCase(float(power), dict(e.partial or {}), {}, {},
                            time.perf_counter() - wall, e.limit, str(e), drive)
    wall = time.perf_counter() - wall
    t = data["time"]
    n_heat = int(round(heat_duration / dt))
    heat = slice(0, n_heat + 1)
    # the heating power held from each sample on (an electrical drive: the FMU's P_heat while
    # the input is on, measured at the sample; 0 after it is switched off)
    measured = data["P_heat"]
    u = np.where(data[heat_input] > 0.0, measured, 0.0) if electrical else measured
    level = float(measured[min(n_heat, len(measured) - 1)]) if electrical else float(power)
    if electrical:
        data["P_heat"] = u
    if power == 0.0:      # a baseline run: no step to characterise
        metrics = {k: _baseline_metrics(data[k][heat]) for k in ("contraction", "T")}
        fo = {k: _baseline_fit(data[k][heat]) for k in ("contraction", "T")}
    else:
        metrics = {k: step_metrics(t[heat], data[k][heat]) for k in ("contraction", "T")}
        fo = {k: first_order_fit(t[heat], data[k][heat], level) for k in ("contraction", "T")}

    # both models over the whole schedule, zero-order hold (exact for sample-and-hold inputs)
    lin, _ = linearise(p, ambient, load, ambient)
    resp = control.forced_response(lin.sample(dt, method="zoh"), timepts=t, inputs=u)
    y = np.atleast_2d(resp.outputs)
    data["lin_T"] = data["T"][0] + y[0]
    data["lin_contraction"] = data["contraction"][0] + y[1]
    for k in ("contraction", "T"):
        if fo[k]["time_constant"] is None:          # baseline: the model is the start value
            data[f"fo_{k}"] = np.full_like(t, data[k][0])
            continue
        g = control.tf([fo[k]["gain"]], [fo[k]["time_constant"], 1.0])
        r = control.forced_response(control.c2d(g, dt, method="zoh"), timepts=t, inputs=u)
        data[f"fo_{k}"] = data[k][0] + np.ravel(r.outputs)
    return StepCase(float(power), data, metrics, fo, wall, drive=drive, heating_power=level)


def _baseline_metrics(y: np.ndarray) -> dict[str, float | None]:
    """The step metrics' keys for a run without a step: values from the samples, times and
    percentages undefined (None)."""
    y = np.asarray(y, float)
    return {"RiseTime": None, "SettlingTime": None, "SettlingMin": float(y.min()),
            "SettlingMax": float(y.max()), "Overshoot": None, "Undershoot": None,
            "Peak": float(y[np.argmax(np.abs(y - y[0]))]), "PeakTime": None,
            "SteadyStateValue": float(y[-1]), "SteadyStateChange": float(y[-1] - y[0])}


def _baseline_fit(y: np.ndarray) -> dict[str, Any]:
    """The first-order fit's keys for a run without a step: gain 0, no time constant, the
    RMS drift from the start value."""
    y = np.asarray(y, float)
    return {"gain": 0.0, "time_constant": None, "y0": float(y[0]),
            "rmse": float(np.sqrt(np.mean((y - y[0]) ** 2)))}


def operating_point_linearisation(p: Params, power: float, load: float,
                                  ambient: float) -> dict[str, Any]:
    """The linearisation (:func:`linearise`) at the steady state of the heating ``power``
    [W] over ``ambient`` [K] under ``load`` [N], summarised: ``T_K`` (core), ``power_W``,
    ``time_constant_s`` (slowest), ``time_constants_s``, ``gain_T_K_per_W``,
    ``conductance_W_per_K``, ``gain_contraction_per_W``, ``dL_dT_m_per_K``; or ``error`` (the
    one-line reason) where that steady state is outside the model's range."""
    try:
        T = float(thermal.steady_temperature(p, power, ambient))
        _, info = linearise(p, T, load, ambient)
    except (ValueError, ArithmeticError, RuntimeError) as e:
        return {"power_W": float(power), "error": str(e).splitlines()[0]}
    return {"power_W": float(power), "T_K": T, "time_constant_s": info["time_constant"],
            "time_constants_s": info["time_constants"], "gain_T_K_per_W": info["gain_T"],
            "conductance_W_per_K": info["conductance"],
            "gain_contraction_per_W": info["gain_contraction"],
            "dL_dT_m_per_K": info["dL_dT"]}


def current_limits(p: Params, ambient: float) -> dict[str, Any]:
    """The current drive's limits over ``ambient`` [K]: ``safe_current_A`` (the steady state
    reaches the material law's upper temperature, :func:`electrical.safe_current`),
    ``critical_current_A`` (no steady state above it with the linear heat loss,
    :func:`electrical.critical_current`; None where there is none) and
    ``temperature_limit_K``."""
    crit = electrical.critical_current(p, ambient)
    return {"safe_current_A": electrical.safe_current(p, ambient),
            "critical_current_A": crit if math.isfinite(crit) else None,
            "temperature_limit_K": MATERIAL_T_RANGE[1]}


def _runaway(case: StepCase, limits: dict[str, Any]) -> StepCase:
    """A current-driven response above the safe current that ended early: the thermal runaway
    is the cause, whatever limit of the model stopped it."""
    if case.status == "ok" or not case.power > limits["safe_current_A"]:
        return case
    crit = limits["critical_current_A"]
    rec = np.asarray(case.data.get("time", np.zeros(0)))
    where = (f"; it ended at t = {float(rec[-1]):.4g} s, T = {float(case.data['T'][-1]):.2f} K "
             f"({case.status})") if len(rec) else f" ({case.status})"
    case.error = (f"thermal runaway: current I = {case.power:g} A is above the safe current "
                  f"{limits['safe_current_A']:.4g} A, at which the steady state reaches "
                  f"{limits['temperature_limit_K']:g} K (the material limit)"
                  + (f"; no steady state at all above the critical current {crit:.4g} A"
                     if crit is not None else "") + where)
    case.status = "thermal_runaway"
    return case


# ---------------------------------------------------------------------------------------------
# The experiment: several powers, files out
# ---------------------------------------------------------------------------------------------


_CSV_COLUMNS = (("power_W", None), ("time_s", "time"), ("P_heat_W", "P_heat"), ("T_K", "T"),
                ("contraction", "contraction"), ("length_m", "length"),
                ("lin_T_K", "lin_T"), ("lin_contraction", "lin_contraction"),
                ("fo_T_K", "fo_T"), ("fo_contraction", "fo_contraction"))


def run_step_experiment(powers: Sequence[float], load: float, out_dir: Path, p: Params,
                        heat_duration: float | None = None, cool_duration: float | None = None,
                        dt: float = 0.1, ambient: float | None = None,
                        fmu_path: Path | None = None, interface: str = "ModelExchange",
                        params_source: str = "", plot: bool = True,
                        fmu_parameters: dict[str, Any] | None = None,
                        drive: str = "power") -> dict[str, Any]:
    """Run the step responses and write ``step_response.csv``, ``step_response.png`` and
    ``summary.json`` into ``out_dir``.

    Parameters
    ----------
    powers : sequence of float
        Heating powers [W] (voltages [V], currents [A] for ``drive`` voltage, current), each
        >= 0 (0 is a baseline run: metrics and fit of a response without a step are left
        undefined, ``None``).
    load : float
        Hanging load [N], >= 0.
    out_dir : Path
        Output directory (created).
    p : Params
        Library parameters (of the FMU, and of the linearisation).
    heat_duration, cool_duration : float, optional
        Phase lengths [s]; default 10 thermal time constants (heating), and the heating length
        (cool-down); each a whole number of samples ``dt``.
    dt : float
        Sample time [s].
    ambient : float, optional
        Ambient and initial temperature [K]; default ``p.T_ref``.
    fmu_path : Path, optional
        A prebuilt FMU; default the cached build of ``p`` (:func:`cached_fmu`).
    interface : str
        ``"ModelExchange"`` or ``"CoSimulation"``.
    fmu_parameters : dict, optional
        FMU parameter values by name, set at instantiation (the cached FMU already carries
        ``p``; this is for other FMUs).
    drive : str
        ``"power"`` (input ``P_heat``), ``"voltage"`` (``V``) or ``"current"`` (``I``); the
        FMU must have that heating input (the cached FMU is built with it).

    Returns
    -------
    dict
        The summary written to ``summary.json``. ``status`` is ``"ok"``, or the model limit
        (``"temperature_limit"``, ``"overload"``, ``"coil_contact"``, ``"no_convergence"``,
        ``"plant_error"``) that ended a response early, with ``error`` its one-line message;
        such a response holds what was recorded (CSV rows, last values), not metrics.

    Raises
    ------
    ValueError
        Negative or non-finite power, non-positive or non-finite duration or dt; a negative
        load.
    """
    if drive not in DRIVE_INPUTS:
        raise ValueError(f"drive = {drive!r} is unknown; allowed: "
                         f"{', '.join(repr(d) for d in DRIVE_INPUTS)}")
    quantity = drive   # the flag and the quantity: power, voltage, current
    unit = DRIVE_INPUTS[drive][1]
    powers = [float(w) for w in powers]
    if not powers:
        raise ValueError(f"give at least one --{quantity}")
    for w in powers:
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"{quantity} = {w!r} {unit} must be a finite number >= 0 (0: a "
                             "baseline run without heating)")
    if not (math.isfinite(load) and load >= 0):
        raise ValueError(f"load = {load!r} N must be a finite number >= 0")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} s must be a finite positive number")
    tau = float(thermal.time_constant(p))   # a NumPy scalar for the natural heat loss
    if heat_duration is None:
        heat_duration = dt * math.ceil(10.0 * tau / dt)
    if cool_duration is None:
        cool_duration = heat_duration
    for name, d in (("duration", heat_duration), ("cool-down", cool_duration)):
        if not (math.isfinite(d) and d > 0):
            raise ValueError(f"{name} = {d!r} s must be a finite positive number")
        n = round(d / dt)
        if n < 2 or abs(n * dt - d) > 1e-9 * d:
            raise ValueError(f"{name} = {d!r} s must be a whole number (>= 2) of samples "
                             f"dt = {dt!r} s")
    ambient = p.T_ref if ambient is None else float(ambient)
    if not math.isfinite(ambient):
        raise ValueError(f"ambient = {ambient!r} K must be finite")
    lin, lin_info = linearise(p, ambient, load, ambient)  # also checks the operating point

    if fmu_path is not None:
        check_fmu_file(fmu_path)
        has = fmu_drive(Path(fmu_path))
        if has != drive:
            name = DRIVE_INPUTS[has][0]
            raise ValueError(f"--{quantity} steps the heating input {DRIVE_INPUTS[drive][0]}, "
                             f"but the FMU {str(fmu_path)!r} is driven by {has} (input "
                             f"{name}); use --{has} with it, or build an FMU with "
                             f"'tcp-muscle build-fmu --drive {drive}'")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = Path(fmu_path) if fmu_path is not None else cached_fmu(p, drive=drive)
    cases = [simulate_step(fmu, p, w, load, heat_duration, cool_duration, dt, ambient,
                           interface, fmu_parameters, drive) for w in powers]
    limits = current_limits(p, ambient) if drive == "current" else None
    if limits is not None:
        cases = [_runaway(c, limits) for c in cases]

    csv_path = out_dir / "step_response.csv"
    columns: tuple[tuple[str, str | None], ...] = _CSV_COLUMNS
    if drive != "power":   # the input level, the input and the resistance
        name = DRIVE_INPUTS[drive][0]
        columns = ((f"{quantity}_{unit}", None),) + _CSV_COLUMNS[1:] + (
            (f"{name}_{unit}", name), ("R_Ohm", "R"))
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([c for c, _ in columns])
        for case in cases:
            n = len(case.data.get("time", ()))
            cols = [case.data.get(k or "", np.full(n, np.nan)) for _, k in columns[1:]]
            for row in zip(*cols, strict=True):
                writer.writerow([repr(case.power)] + [repr(float(x)) for x in row])
    png_path = out_dir / "step_response.png"
    if plot:
        _plot(cases, heat_duration, png_path)

    simulated = sum(float(c.data["time"][-1]) if len(c.data.get("time", ())) else 0.0
                    for c in cases)
    wall = sum(c.wall_time for c in cases)
    failed = [c for c in cases if c.status != "ok"]
    summary: dict[str, Any] = {
        "status": failed[0].status if failed else "ok",
        "error": failed[0].error if failed else None,
        "fmu": str(fmu), "interface": interface, "params": params_source, "drive": drive,
        "load_N": load, "ambient_K": ambient, "dt_s": dt,
        "heating_duration_s": heat_duration, "cooldown_duration_s": cool_duration,
        "library_time_constant_s": tau,
        "operating_point": {"T_K": ambient, "load_N": load,
                            "contraction": lin_info["contraction"],
                            "length_m": lin_info["length"]},
        "linearisation": {
            "description": "python-control StateSpace at the operating point: state dT [K] "
                           "(two nodes: dT, dT_surface), input dP_heat [W], outputs (dT [K], "
                           "d contraction [1])",
            "A": lin.A.tolist(), "B": lin.B.tolist(), "C": lin.C.tolist(), "D": lin.D.tolist(),
            "time_constant_s": lin_info["time_constant"], "gain_T_K_per_W": lin_info["gain_T"],
            "gain_contraction_per_W": lin_info["gain_contraction"],
            "dL_dT_m_per_K": lin_info["dL_dT"], "dL_dF_m_per_N": lin_info["dL_dF"],
            "heat_capacity_J_per_K": lin_info["heat_capacity"],
            "conductance_W_per_K": lin_info["conductance"],
            "time_constants_s": lin_info["time_constants"]},
        "linearisations": [{"at": "rest", "power_W": 0.0, "T_K": ambient,
                            "time_constant_s": lin_info["time_constant"],
                            "time_constants_s": lin_info["time_constants"],
                            "gain_T_K_per_W": lin_info["gain_T"],
                            "conductance_W_per_K": lin_info["conductance"],
                            "gain_contraction_per_W": lin_info["gain_contraction"],
                            "dL_dT_m_per_K": lin_info["dL_dT"]}],
        "responses": [],
        "wall_time_s": wall,
        "wall_time_per_simulated_s": wall / simulated if simulated > 0 else None,
        "files": {"csv": csv_path.name, "png": png_path.name if plot else None},
    }
    if limits is not None:
        summary["current_limits"] = limits
    for case in cases:
        level = {} if drive == "power" else {f"{quantity}_{unit}": case.power}
        if case.status != "ok":
            rec = case.data.get("time", np.zeros(0))
            summary["responses"].append({
                **level,
                "power_W": case.power if drive == "power" else None,
                "status": case.status, "error": case.error,
                "recorded_until_s": float(rec[-1]) if len(rec) else None,
                "last_T_K": float(case.data["T"][-1]) if len(rec) else None,
                "last_contraction": float(case.data["contraction"][-1]) if len(rec) else None,
                "wall_time_s": case.wall_time})
            continue
        m = case.metrics["contraction"]
        final = operating_point_linearisation(p, case.heating_power, load, ambient)
        final_tau = final.get("time_constant_s")
        summary["linearisations"].append({"at": "final", **level, **final})
        extra = {}
        if limits is not None and case.power > limits["safe_current_A"]:
            extra["above_safe_current"] = True
        summary["responses"].append({
            **level,
            "power_W": case.power if drive == "power" else case.heating_power, "status": "ok",
            "step_info": case.metrics,
            "rise_time_s": m["RiseTime"], "settling_time_s": m["SettlingTime"],
            "overshoot_percent": m["Overshoot"],
            "steady_state_contraction": m["SteadyStateValue"],
            "steady_state_contraction_change": m["SteadyStateChange"],
            "steady_state_T_K": case.metrics["T"]["SteadyStateValue"],
            "first_order": {
                "contraction": {"gain_per_W": case.first_order["contraction"]["gain"],
                                "time_constant_s":
                                    case.first_order["contraction"]["time_constant"],
                                "rmse": case.first_order["contraction"]["rmse"]},
                "T": {"gain_K_per_W": case.first_order["T"]["gain"],
                      "time_constant_s": case.first_order["T"]["time_constant"],
                      "rmse_K": case.first_order["T"]["rmse"]}},
            "settled": heat_duration >= 5 * tau,
            "linearisation_final": final,
            "time_constant_ratio_final_to_rest": (final_tau / lin_info["time_constant"]
                                                  if final_tau is not None else None),
            "wall_time_s": case.wall_time, **extra,
        })
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    return summary


def _plot(cases: Sequence[StepCase], heat_duration: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_c, ax_t) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5))
    labelled = False
    for i, case in enumerate(cases):
        d = case.data
        col = f"C{i}"
        if len(d.get("time", ())) == 0:
            continue
        symbol, unit = {"power": ("P", "W"), "voltage": ("V", "V"),
                        "current": ("I", "A")}[case.drive]
        ax_c.plot(d["time"], d["contraction"] * 100, color=col, lw=2,
                  label=f"FMU, {symbol} = {case.power:g} {unit}")
        if case.status != "ok":
            ax_c.plot(d["time"][-1:], d["contraction"][-1:] * 100, "x", color=col, ms=9,
                      label=f"{case.status.replace('_', ' ')} at {d['time'][-1]:g} s")
        ax_t.plot(d["time"], d["T"], color=col, lw=2)
        if "lin_T" not in d:
            continue
        ax_c.plot(d["time"], d["lin_contraction"] * 100, color=col, ls="--", lw=1,
                  label=None if labelled else "linearisation")
        ax_c.plot(d["time"], d["fo_contraction"] * 100, color=col, ls=":", lw=1.5,
                  label=None if labelled else "first-order fit")
        labelled = True
        ax_t.plot(d["time"], d["lin_T"], color=col, ls="--", lw=1)
        ax_t.plot(d["time"], d["fo_T"], color=col, ls=":", lw=1.5)
    for ax in (ax_c, ax_t):
        ax.axvline(heat_duration, color="0.6", lw=0.8,
                   label="end of heating" if ax is ax_c else None)
        ax.grid(alpha=0.3)
    ax_c.set_ylabel("contraction [%]")
    ax_t.set_ylabel("temperature [K]")
    ax_t.set_xlabel("time [s]")
    ax_c.legend(fontsize=8)
    ax_c.set_title("Heating step and cool-down (lower panel: same colours and line styles)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

