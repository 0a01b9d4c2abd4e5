"""Closed-loop tracking runtime: plant (FMU or library stand-in), controller, metrics, outputs.

The split follows do-mpc's: *model* (:mod:`tcp_muscle.controllers.prediction`), *controller*
(:mod:`tcp_muscle.controllers.mpc`, :mod:`tcp_muscle.controllers.pid`), *estimator*
(:mod:`tcp_muscle.controllers.estimator`), *simulator* (the plant, :mod:`tcp_muscle.runtime`).
The controller sees only the measurement dict returned by ``plant.step`` (``length`` with
noise, and ``T`` if it is allowed to use it); the hanging load's changes are applied to the
plant and never told to the controller.

Sampling: at t_k the controller gets the measurement y(t_k) and returns P_k, held on
[t_k, t_k + dt) (sample-and-hold). Metrics use the plant's noise-free values at the samples.
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tcp_muscle.controllers.prediction import prediction
from tcp_muscle.controllers.schedule import load_at
from tcp_muscle.controllers.settings import check_sample_time, default_power_limit
from tcp_muscle.model import Params, presets
from tcp_muscle.runtime.library_plant import LibraryPlant

from .scenarios import Reference, Scenario, reference_from_csv, scenario

DEFAULT_T_MAX = 393.15
SETTLE_TOL = 0.005          # settling band on contraction [1] (0.5 percentage points)
STEP_THRESHOLD = 0.005      # a reference jump larger than this between samples is a step


# ------------------------------------------------------------------------------ plants
def fmu_for(params: Params, cache_dir: Path | None = None) -> Path:
    """The isotonic FMU of ``params`` (built once, then reused from the shared FMU cache of
    :func:`tcp_muscle.runtime.cache.cached_fmu`)."""
    from tcp_muscle.runtime.cache import cached_fmu

    return cached_fmu(params, "isotonic", cache_dir)


def make_plant(kind: str, params: Params, T0: float, T_amb: float, F0: float,
               noise_length: float, seed: int, fmu_path: Path | None = None):
    start = {"T": T0, "T_amb": T_amb, "F_load": F0}
    noise = {"length": noise_length} if noise_length > 0 else {}
    if kind == "library":
        return LibraryPlant(params, start, noise=noise, seed=seed)
    if kind != "fmu":
        raise ValueError(f"plant = {kind!r} is unknown; allowed: fmu, library")
    from tcp_muscle.runtime.plant import FMUPlant

    path = fmu_path or fmu_for(params)
    return FMUPlant(path, start={**start, "P_heat": 0.0}, noise=noise, seed=seed,
                    outputs=("length", "contraction", "T"))


# ------------------------------------------------------------------------------ controllers
def make_controller(name: str, params: Params, dt: float = 0.2, T_max: float = DEFAULT_T_MAX,
                    P_max: float | None = None, T_amb: float = 298.15, F0: float = 0.981,
                    T0_guess: float | None = None, use_temperature: bool = False,
                    solver: str = "gn", noise_length: float = 1e-5, **mpc_kw):
    """``"mpc"`` (EKF + NMPC) or ``"pid"`` (SIMC-tuned PI with anti-windup)."""
    if P_max is None:
        P_max = default_power_limit(params, T_max, T_amb)
    if name == "mpc":
        from tcp_muscle.controllers.estimator import EKF
        from tcp_muscle.controllers.mpc import MPC, MPCController

        mpc = MPC(params, dt=dt, T_max=T_max, P_max=P_max, T_amb=T_amb, solver=solver,
                  **mpc_kw)
        ekf = EKF(params, T0=T_amb if T0_guess is None else T0_guess, F0=F0, dt=dt,
                  T_amb=T_amb, use_temperature=use_temperature,
                  sigma_length=max(noise_length, 1e-7))
        return MPCController(mpc, ekf)
    if name == "pid":
        from tcp_muscle.controllers.pid import make_pid_controller

        return make_pid_controller(params, dt, P_max, T_max, T_amb, use_temperature)
    raise ValueError(f"controller = {name!r} is unknown; allowed: mpc, pid")


# ------------------------------------------------------------------------------ the loop
@dataclass
class Trace:
    time: np.ndarray
    reference: np.ndarray
    contraction: np.ndarray        # noise-free plant value
    measured: np.ndarray           # the measurement's contraction (from the noisy length)
    T: np.ndarray
    P: np.ndarray
    F_load: np.ndarray
    T_est: np.ndarray
    F_est: np.ndarray
    solve_ms: np.ndarray

    def as_dict(self):
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def run_loop(plant, controller, reference: Reference, duration: float, dt: float = 0.2,
             load=0.981, load_steps: Sequence[tuple[float, float]] = (), T_amb: float = 298.15,
             L0: float | None = None) -> Trace:
    """Run the closed loop for ``duration`` [s] and return the :class:`Trace`."""
    n = int(round(duration / dt))
    if n < 1:
        raise ValueError(f"duration = {duration!r} s is shorter than one sample ({dt} s)")
    steps = sorted((float(t), float(F)) for t, F in load_steps)
    rows = {k: np.full(n, np.nan) for k in Trace.__dataclass_fields__}
    meas = plant.measure()
    for k in range(n):
        t = k * dt
        F = load_at(t, float(load), steps)
        plant.set_inputs(F_load=F, T_amb=T_amb)
        truth = plant.read("contraction", "T")
        P = controller.control(t, meas, reference, T_amb)
        if not math.isfinite(P):
            P = 0.0
        plant.set_inputs(P_heat=float(P))
        rows["time"][k] = t
        rows["reference"][k] = float(reference(np.array([t]))[0])
        rows["contraction"][k] = truth["contraction"]
        if L0 is not None and meas.get("length") is not None:
            rows["measured"][k] = (L0 - meas["length"]) / L0
        rows["T"][k] = truth["T"]
        rows["P"][k] = P
        rows["F_load"][k] = F
        lg = controller.log[-1] if getattr(controller, "log", None) else {}
        rows["T_est"][k] = lg.get("T_est", np.nan)
        rows["F_est"][k] = lg.get("F_est", np.nan)
        rows["solve_ms"][k] = 1e3 * controller.solve_times[-1] if controller.solve_times \
            else np.nan
        meas = plant.step(dt)
    return Trace(**rows)


# ------------------------------------------------------------------------------ metrics
def _events(trace: Trace, extra: Sequence[float] = ()) -> list[float]:
    r = trace.reference
    jumps = np.flatnonzero(np.abs(np.diff(r)) > STEP_THRESHOLD) + 1
    ev = sorted({round(float(trace.time[i]), 9) for i in jumps} | {round(float(t), 9)
                                                                   for t in extra})
    return [t for t in ev if trace.time[0] < t <= trace.time[-1]]


def summarize(trace: Trace, T_max: float, P_max: float, dt: float, params: Params,
              load_steps: Sequence[tuple[float, float]] = (), controller: str = "",
              settle_tol: float = SETTLE_TOL) -> dict:
    """The metrics of ``summary.json`` (see :func:`run_tracking`)."""
    t, r, y = trace.time, trace.reference, trace.contraction
    e = y - r
    ok = np.isfinite(e)
    rmse = float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else math.nan
    load_times = [float(ts) for ts, _ in load_steps]
    ref_events = _events(trace)
    events = sorted(set(ref_events) | {lt for lt in load_times if t[0] < lt <= t[-1]})
    n = len(t)
    out = ~(np.abs(e) <= settle_tol)
    ev_idx = [int(np.searchsorted(t, ts - 1e-9)) for ts in events]
    is_load = [any(abs(ts - lt) < 1e-6 for lt in load_times) for ts in events]
    # anticipation before a previewed reference step (contiguous out-of-band samples)
    pre = []
    for j, k in enumerate(ev_idx):
        lo = ev_idx[j - 1] if j > 0 else 0
        m = k
        if not is_load[j] or any(abs(events[j] - r) < 1e-9 for r in ref_events):
            while m - 1 > lo and out[m - 1]:
                m -= 1
        pre.append(m)
    transition = np.zeros(n, dtype=bool)
    settling = []
    for j, k in enumerate(ev_idx):
        transition[pre[j]:k] = True
        end = pre[j + 1] if j + 1 < len(ev_idx) else n
        seg = np.flatnonzero(out[k:end])
        if end <= k:
            t_settle = 0.0
        elif seg.size == 0:
            t_settle = 0.0
        elif k + seg[-1] == end - 1:
            t_settle = None
            transition[k:end] = True
        else:
            t_settle = float(t[k + seg[-1] + 1] - t[k])
            transition[k:k + seg[-1] + 1] = True
        settling.append({"time": float(events[j]),
                         "kind": "load" if is_load[j] and events[j] not in ref_events
                         else "reference", "settling_time": t_settle})
    # the initial transient (from the start state to the first reference value)
    first_end = pre[0] if ev_idx else n
    seg = np.flatnonzero(out[:first_end])
    if seg.size:
        transition[:seg[-1] + 1] = True
    settled_mask = ~transition & ok
    max_err_settled = float(np.max(np.abs(e[settled_mask]))) if settled_mask.any() else math.nan
    viol = int(np.sum(trace.T > T_max + 1e-6))
    warnings_ = []
    # reachability of the reference under the load actually hanging (the controller is not
    # told; the summary is)
    pr = prediction(params)
    T_amb = 298.15
    ymin = np.array([float(pr.contraction(T_amb, F)) for F in trace.F_load])
    ymax = np.array([float(pr.contraction(T_max, F)) for F in trace.F_load])
    above = r > ymax + 1e-9
    below = r < ymin - 1e-9
    if above.any():
        warnings_.append(f"unreachable reference: above the contraction that T_max = {T_max} K "
                         f"allows during {above.sum() * dt:.4g} s (first at t = "
                         f"{t[np.argmax(above)]:.4g} s); followed as closely as the limits "
                         "permit")
    if below.any():
        warnings_.append(f"unreachable reference: below the contraction at ambient temperature "
                         f"during {below.sum() * dt:.4g} s (first at t = {t[np.argmax(below)]:.4g}"
                         " s)")
    unsettled = [s for s in settling if s["settling_time"] is None and s["kind"] == "reference"]
    for s in unsettled:
        warnings_.append(f"reference step at t = {s['time']:.4g} s not reached within "
                         f"+-{settle_tol:g} before the next event (limits: 0 <= P <= "
                         f"{P_max:.4g} W, T <= {T_max} K, passive cooling)")
    if viol:
        warnings_.append(f"temperature limit {T_max} K exceeded in {viol} samples")
    st = trace.solve_ms[np.isfinite(trace.solve_ms)]
    return {
        "controller": controller,
        "duration_s": float(len(t) * dt),
        "dt_s": dt,
        "rmse": rmse,
        "max_abs_error_settled": max_err_settled,
        "settle_tolerance": settle_tol,
        "settling_times": settling,
        "max_temperature": float(np.nanmax(trace.T)),
        "T_max": T_max,
        "limit_violations": viol,
        "energy_J": float(np.nansum(trace.P) * dt),
        "P_max": P_max,
        "solve_p50_ms": float(np.percentile(st, 50)) if st.size else math.nan,
        "solve_p95_ms": float(np.percentile(st, 95)) if st.size else math.nan,
        "solve_max_ms": float(np.max(st)) if st.size else math.nan,
        "warnings": warnings_,
        "reference_reachable": not (above.any() or below.any() or unsettled),
    }


# ------------------------------------------------------------------------------ outputs
def write_csv(trace: Trace, path: Path):
    cols = ["time", "reference", "contraction", "measured", "T", "P", "F_load", "T_est",
            "F_est", "solve_ms"]
    names = {"P": "P_heat", "measured": "contraction_measured"}
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([names.get(c, c) for c in cols])
        arr = np.column_stack([getattr(trace, c) for c in cols])
        for row in arr:
            w.writerow([f"{v:.10g}" for v in row])


def write_png(trace: Trace, path: Path, T_max: float, P_max: float, title: str = ""):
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
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------ entry point
def run_tracking(controller: str = "mpc", scenario_name: str | None = "standard",
                 reference: str | Path | Reference | None = None,
                 out_dir: str | Path | None = None, *, duration: float | None = None,
                 load: float | None = None, load_steps: Sequence[tuple[float, float]] | None = None,
                 params: Params | None = None, plant: str = "fmu", fmu_path: Path | None = None,
                 dt: float = 0.2, T_max: float = DEFAULT_T_MAX, P_max: float | None = None,
                 T_amb: float = 298.15, T0: float | None = None, T0_guess: float | None = None,
                 noise_length: float = 1e-5, seed: int = 0, use_temperature: bool = False,
                 solver: str = "gn", png: bool = True, return_trace: bool = False,
                 bound: bool = False, **mpc_kw) -> dict:
    """Run a closed-loop tracking experiment and return its summary (written to ``out_dir``
    as ``summary.json`` with ``track.csv`` and ``track.png`` when ``out_dir`` is given).

    ``reference`` (a CSV path or a :class:`Reference`) overrides ``scenario_name``; ``load``
    [N] is the initial hanging load (the controllers are told it), ``load_steps`` the
    unannounced changes ``[(time, load), ...]`` (default: the scenario's). ``plant`` is
    ``"fmu"`` (the FMU through :class:`~tcp_muscle.runtime.plant.FMUPlant`) or
    ``"library"`` (:class:`LibraryPlant`). ``T0`` is the plant's initial temperature
    (default ambient), ``T0_guess`` the estimator's.

    ``bound=True`` adds ``rmse_bound`` (the best RMSE any controller can reach on this run
    under the same limits, learning of load changes when they happen:
    :func:`~tcp_muscle.controllers.bound.tracking_bound`, ``mode="causal"``; about 1-2 s per
    240 s) and ``rmse_over_bound``.
    """
    p = params or presets.paper_3x3()
    check_sample_time(dt)
    if reference is not None:
        ref = reference if isinstance(reference, Reference) else reference_from_csv(reference)
        sc = Scenario(ref.name, ref, duration or 60.0, 0.981, [], T_amb)
    else:
        sc = scenario(scenario_name or "standard", duration)
    if load is not None:
        if not (math.isfinite(load) and load >= 0):
            raise ValueError(f"load = {load!r} N is out of range; allowed: [0, inf) N")
        sc.load = float(load)
    if load_steps is not None:
        sc.load_steps = [(float(a), float(b)) for a, b in load_steps]
    for ts, Fs in sc.load_steps:
        if not (math.isfinite(Fs) and Fs >= 0 and math.isfinite(ts) and ts >= 0):
            raise ValueError(f"load step {ts}:{Fs} is out of range (time >= 0 s, load >= 0 N)")
    pr = prediction(p)
    if P_max is None:
        P_max = default_power_limit(p, T_max, T_amb)
    ctrl = make_controller(controller, p, dt, T_max, P_max, T_amb, sc.load, T0_guess,
                           use_temperature, solver, noise_length, **mpc_kw)
    T_start = T_amb if T0 is None else float(T0)
    pl = make_plant(plant, p, T_start, T_amb, sc.load, noise_length, seed, fmu_path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            trace = run_loop(pl, ctrl, sc.reference, sc.duration, dt, sc.load, sc.load_steps,
                             T_amb, L0=pr.L0)
    finally:
        pl.close()
    summary = summarize(trace, T_max, P_max, dt, p, sc.load_steps, controller)
    summary.update({"scenario": sc.name, "plant": plant, "load_N": sc.load,
                    "load_steps": [list(x) for x in sc.load_steps]})
    if bound:
        from tcp_muscle.controllers.bound import tracking_bound

        try:
            b = tracking_bound(p, sc.reference, sc.duration, dt, sc.load, sc.load_steps,
                               T_max, P_max, T_amb, T_start)
            summary["rmse_bound"] = b.rmse
            summary["rmse_over_bound"] = summary["rmse"] / b.rmse if b.rmse > 0 else math.nan
        except RuntimeError as e:
            summary["rmse_bound"] = None
            summary["rmse_over_bound"] = None
            summary["warnings"].append(f"tracking bound not computed: {e}")
    if controller == "mpc":
        summary["solver"] = solver
        summary["horizon_s"] = float(ctrl.mpc.h.sum())
        summary["control_intervals"] = int(ctrl.mpc.N)
    else:
        tu = ctrl.tuning
        summary["tuning"] = {"rule": tu.rule, "Kp": tu.Kp, "Ti": tu.Ti, "Td": tu.Td,
                             "tau_c": tu.tau_c, "gain_margin": tu.gain_margin,
                             "phase_margin_deg": tu.phase_margin}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(trace, out / "track.csv")
        if png:
            write_png(trace, out / "track.png", T_max, P_max,
                      f"{controller.upper()} - {sc.name}: RMSE {summary['rmse']:.4g}")
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    if return_trace:
        summary["_trace"] = trace
    return summary


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)
