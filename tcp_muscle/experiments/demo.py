"""``tcp-muscle demo``: the main job, end to end, for any parameter set.

Stages: the library's isotonic heating curve; build and validate the FMU; a step response
through the FMU; tracking of the standard scenario with MPC and with PID against the FMU.
Writes ``DIR/summary.md`` with the plots inline, the key numbers and where each file is.

The operating point comes from the parameters (:func:`demo_plan`): the load gives the filaments
the stress that 100 g gives the paper's 3x3 muscle, the temperature limit stays below the first
model limit (coil contact, strain limit, the CTE law's range) under the heaviest load, the step
powers are fractions of the power that holds that temperature, and the standard scenario's
reference is mapped onto the contraction range reachable under the load active at each time.
For ``paper_3x3`` this is the standard scenario itself (100 g, 1 W and 3 W, T_max 393.15 K).

Contraction is (fabricated length - length) / fabricated length: negative when the load
stretches the coil beyond its fabricated length.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Load [N] of the standard scenario on ``paper_3x3`` (100 g); other parameter sets get the
#: same filament stress.
STANDARD_LOAD = 0.981
#: Tracking temperature limit [K] of the standard scenario.
STANDARD_T_MAX = 393.15
#: Distance [K] kept between the demo's temperature limit and the first model limit.
LIMIT_MARGIN = 10.0


@dataclass
class DemoPlan:
    """The operating point of a demo run, chosen from the parameters (:func:`demo_plan`).

    Attributes
    ----------
    load : float
        Initial hanging load [N].
    load_steps : list of (float, float)
        Unannounced load changes ``(time [s], load [N])`` of the tracking stage.
    T_amb : float
        Ambient and initial temperature [K].
    T_max : float
        Temperature limit of the tracking controllers and top of the heating curve [K].
    limit : str
        The model limit that set ``T_max`` (or that it is the standard 393.15 K).
    powers : list of float
        Heating powers of the step stage [W].
    mapping : list of (float, float, float)
        ``(time from [s], offset [1], scale [1])``: the standard reference r maps to
        ``offset + scale * r`` from that time on (one entry per load level).
    """

    load: float
    load_steps: list[tuple[float, float]]
    T_amb: float
    T_max: float
    limit: str
    powers: list[float]
    mapping: list[tuple[float, float, float]] = field(default_factory=list)


def _filament_area(p) -> float:
    """Total filament cross-section [m^2]."""
    n = p.n_bundles * p.m_filaments if p.structure == "hierarchical" else 1
    return n * math.pi * p.filament_radius ** 2


def _first_limit(p, loads, T_from: float, T_to: float, dT: float = 1.0):
    """The lowest temperature in [T_from, T_to] [K] at which an equilibrium under one of
    ``loads`` [N] fails, and the failure's message; ``(None, "")`` when none does."""
    from tcp_muscle.model import TCPModelError, coil_equilibrium

    grid = np.arange(T_from, T_to + 1e-9, dT)
    for F in loads:
        s = None
        for T in grid:
            try:
                s = coil_equilibrium(p, float(T), F, guess=s)
            except (TCPModelError, ValueError) as e:
                return float(T), f"{type(e).__name__}: {e}"
    return None, ""


def _round_down(x: float, digits: int = 2) -> float:
    """``x`` > 0 rounded down to ``digits`` significant digits (1.013 -> 1.0)."""
    e = math.floor(math.log10(x)) - digits + 1
    return math.floor(x / 10.0 ** e + 1e-9) * 10.0 ** e


def demo_plan(p, T_amb: float = 298.15) -> DemoPlan:
    """Choose the demo's load, temperature limit, step powers and reference for ``p``.

    Raises
    ------
    ValueError
        The parameter set cannot be heated by at least 20 K under the demo's load before a
        model limit (the message names the limit).
    """
    from tcp_muscle.experiments.scenarios import scenario
    from tcp_muscle.model import coil_equilibrium, presets, thermal

    ref_p = presets.paper_3x3()
    scale = _filament_area(p) / _filament_area(ref_p)
    sc = scenario("standard")
    F0 = STANDARD_LOAD * scale
    steps = [(t, F * scale) for t, F in sc.load_steps]
    loads = [F0] + [F for _, F in steps]
    T_top = min(453.15, STANDARD_T_MAX + LIMIT_MARGIN)
    T_fail, why = _first_limit(p, sorted(set(loads), reverse=True), T_amb, T_top)
    if T_fail is None:
        T_max, limit = STANDARD_T_MAX, "standard tracking limit"
    else:
        T_max = min(STANDARD_T_MAX, T_fail - LIMIT_MARGIN)
        limit = (f"{LIMIT_MARGIN:g} K below the first model limit at {T_fail:.2f} K ({why})"
                 if T_max < STANDARD_T_MAX else "standard tracking limit")
    if T_max < T_amb + 20.0:
        raise ValueError(f"this parameter set reaches a model limit at {T_fail:.2f} K under "
                         f"the demo's load {max(loads):.4g} N, less than {20 + LIMIT_MARGIN:g} K "
                         f"above the ambient {T_amb} K ({why})")
    P_hot = _round_down(thermal.power_for_temperature(p, T_max, T_amb))
    powers = [_round_down(P_hot / 3.0), P_hot]

    def rng(q, T_hi, F):
        return (coil_equilibrium(q, T_amb, F).contraction,
                coil_equilibrium(q, T_hi, F).contraction)

    mapping = []
    for (t, F_std), F in zip([(0.0, STANDARD_LOAD)] + list(sc.load_steps), loads, strict=True):
        lo, hi = rng(ref_p, STANDARD_T_MAX, F_std)
        lo2, hi2 = rng(p, T_max, F)
        k = (hi2 - lo2) / (hi - lo)
        mapping.append((float(t), lo2 - k * lo, k))
    return DemoPlan(F0, steps, T_amb, T_max, limit, powers, mapping)


def demo_scenario(plan: DemoPlan, duration: float | None = None):
    """The standard scenario's reference mapped by ``plan.mapping`` (a
    :class:`~tcp_muscle.experiments.scenarios.Reference`), and its duration [s]."""
    from tcp_muscle.experiments.scenarios import Reference, scenario

    sc = scenario("standard", duration)
    base = sc.reference
    starts = np.array([m[0] for m in plan.mapping])
    offset = np.array([m[1] for m in plan.mapping])
    gain = np.array([m[2] for m in plan.mapping])

    def fn(t):
        t = np.atleast_1d(t)
        i = np.clip(np.searchsorted(starts, t + 1e-9, side="right") - 1, 0, len(starts) - 1)
        return offset[i] + gain[i] * base(t)

    return Reference(fn, base.name, list(base.steps)), sc.duration


def heating_curve(p, out: Path, load: float = STANDARD_LOAD,
                  T_hot: float = STANDARD_T_MAX) -> dict:
    """Isotonic heating T_ref -> ``T_hot`` [K] at ``load`` [N]: contraction, actuation strain,
    recovery torque and bending moment (plotted in %, K and N mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tcp_muscle.model import coil_equilibrium

    T = np.linspace(p.T_ref, T_hot, 60)
    states, s = [], None
    for t in T:
        s = coil_equilibrium(p, float(t), load, guess=s)
        states.append(s)
    con = np.array([x.contraction for x in states])
    act = np.array([x.actuation_strain for x in states])
    MT = np.array([x.recovery_torque for x in states]) * 1e3
    MB = np.array([x.bending_moment for x in states]) * 1e3
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(T, 100 * con, "k-", label="contraction")
    ax.plot(T, 100 * act, "k:", label="actuation strain (change since T_ref)")
    ax.set_xlabel("temperature [K]")
    ax.set_ylabel("contraction, actuation strain [%]")
    ax2 = ax.twinx()
    ax2.plot(T, MT, "r-", label="recovery torque")
    ax2.plot(T, MB, "b--", label="bending moment")
    ax2.set_ylabel("moment [N mm]")
    fig.legend(loc="upper left", bbox_to_anchor=(0.12, 0.88), fontsize=8)
    ax.set_title(f"isotonic heating under {load:.3g} N (library model)")
    fig.tight_layout()
    png = out / "heating_curve.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return dict(png=png.name, load_N=load, T_hot_K=float(T_hot),
                contraction_cold=float(con[0]), contraction_hot=float(con[-1]),
                actuation_strain_hot=float(act[-1]),
                recovery_torque_hot_Nmm=float(MT[-1]), bending_moment_hot_Nmm=float(MB[-1]))


def build_and_validate(p, out: Path) -> dict:
    """Build the FMU into ``out`` and run fmpy's validator on it."""
    from fmpy.validation import validate_fmu

    from tcp_muscle.fmu_build.build import build_fmu

    fmu = build_fmu(out / "TCPMuscle.fmu", params=p, causality="isotonic")
    problems = validate_fmu(str(fmu))
    return dict(fmu=fmu.name, validation_problems=list(problems),
                size_kB=round(fmu.stat().st_size / 1024, 1))


def step_stage(p, out: Path, fmu: Path, quick: bool, plan: DemoPlan) -> dict:
    from tcp_muscle.experiments.step import run_step_experiment

    d = out / "step"
    s = run_step_experiment(plan.powers, plan.load, d, p,
                            heat_duration=30.0 if quick else 60.0, ambient=plan.T_amb,
                            fmu_path=fmu)
    return dict(dir="step", summary=s)


def track_stage(p, out: Path, fmu: Path, controller: str, quick: bool, plan: DemoPlan) -> dict:
    from tcp_muscle.experiments.loop import run_tracking

    d = out / f"track_{controller}"
    ref, duration = demo_scenario(plan, 60.0 if quick else None)
    s = run_tracking(controller, reference=ref, out_dir=d, params=p, fmu_path=fmu,
                     duration=duration, load=plan.load, load_steps=plan.load_steps,
                     T_max=plan.T_max, T_amb=plan.T_amb, bound=controller == "mpc")
    return dict(dir=d.name, summary=s)


def run_demo(out: Path, params=None, quick: bool = False, source: str = "") -> dict:
    """Run every stage; return the summary dict (also written as summary.json/summary.md).

    Parameters
    ----------
    out : Path
        Output folder (created).
    params : Params, optional
        The muscle; default ``presets.paper_3x3()``.
    quick : bool
        Shortened runs (30 s heating steps, 60 s of the tracking scenario).
    source : str
        Where the parameters came from (shown in the summary), e.g. ``"preset monofilament"``.
    """
    from tqdm import tqdm

    from tcp_muscle.model import presets

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = params if params is not None else presets.paper_3x3()
    plan = demo_plan(p)
    fmu = out / "TCPMuscle.fmu"
    stages = [("model", lambda: heating_curve(p, out, plan.load, plan.T_max)),
              ("fmu", lambda: build_and_validate(p, out)),
              ("step", lambda: step_stage(p, out, fmu, quick, plan)),
              ("mpc", lambda: track_stage(p, out, fmu, "mpc", quick, plan)),
              ("pid", lambda: track_stage(p, out, fmu, "pid", quick, plan))]
    summary: dict = {"quick": quick, "params": source or "preset paper_3x3",
                     "plan": {"load_N": plan.load, "load_steps": plan.load_steps,
                              "T_amb_K": plan.T_amb, "T_max_K": plan.T_max,
                              "T_max_reason": plan.limit, "step_powers_W": plan.powers,
                              "reference_mapping": plan.mapping}}
    t_all = time.perf_counter()
    bar = tqdm(stages, desc="demo", unit="stage")
    for name, fn in bar:
        bar.set_postfix_str(name)
        t0 = time.perf_counter()
        summary[name] = fn()
        summary[name]["seconds"] = round(time.perf_counter() - t0, 2)
    summary["total_seconds"] = round(time.perf_counter() - t_all, 2)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def _g(d: dict, *keys, fmt: str = "{:.4g}") -> str:
    for k in keys:
        if isinstance(d, dict) and k in d:
            d = d[k]
        else:
            return "n/a"
    try:
        return fmt.format(d)
    except (TypeError, ValueError):
        return str(d)


def summary_markdown(s: dict) -> str:
    m, f, plan = s["model"], s["fmu"], s["plan"]
    st = s["step"]["summary"]
    mpc, pid = s["mpc"]["summary"], s["pid"]["summary"]
    c0 = st["operating_point"]["contraction"]
    steps = ", ".join(f"{F:.4g} N at {t:g} s" for t, F in plan["load_steps"]) or "none"
    lines = ["# tcp-muscle demo", "",
             f"Everything below was produced by `tcp-muscle demo` with {s['params']}"
             + (" (shortened runs)." if s.get("quick") else "."), "",
             "*Contraction* is (fabricated length - length) / fabricated length: negative when "
             "the load stretches the coil beyond its fabricated length. *Actuation strain* is "
             "the contraction caused by heating alone: (L(T_ref, F) - L(T, F)) / L(T_ref, F) "
             "at the same load F. Plots use % for both, K for temperature.", "",
             "Operating point chosen from the parameters: load "
             f"{plan['load_N']:.4g} N (the filament stress of 100 g on the paper's 3x3 muscle), "
             f"load changes {steps}; temperature limit {plan['T_max_K']:.2f} K "
             f"({plan['T_max_reason']}); step powers "
             + ", ".join(f"{w:g} W" for w in plan["step_powers_W"])
             + " (the larger holds the temperature limit in steady state).", "",
             "## 1. Library model: isotonic heating", "",
             f"![heating curve]({m['png']})", "",
             "| quantity | value |", "|---|---|",
             f"| load | {m['load_N']:.4g} N |",
             f"| contraction at T_ref ({st['ambient_K']:.2f} K) | "
             f"{100 * m['contraction_cold']:.2f} % |",
             f"| contraction at {m['T_hot_K']:.2f} K | {100 * m['contraction_hot']:.2f} % |",
             f"| actuation strain at {m['T_hot_K']:.2f} K | "
             f"{100 * m['actuation_strain_hot']:.2f} % |",
             f"| recovery torque at {m['T_hot_K']:.2f} K | "
             f"{m['recovery_torque_hot_Nmm']:.3f} N mm |",
             f"| bending moment at {m['T_hot_K']:.2f} K | "
             f"{m['bending_moment_hot_Nmm']:.3f} N mm |", "",
             "## 2. FMU", "",
             f"`{f['fmu']}` ({f['size_kB']} kB), FMI 3.0 Model Exchange + Co-Simulation. "
             "fmpy validation: "
             + ("**no problems**." if not f["validation_problems"]
                else "problems: " + "; ".join(map(str, f["validation_problems"]))), "",
             "## 3. Step response through the FMU", "",
             "![step response](step/step_response.png)", "",
             f"Heating for {st['heating_duration_s']:g} s from {st['ambient_K']:.2f} K under "
             f"{st['load_N']:.4g} N, where the contraction is {100 * c0:.2f} %. "
             "\"after heating\" is the last sample of the heating phase"
             + ("" if all(r.get("settled") for r in st["responses"])
                else " (not yet steady: the heating phase is shorter than 5 time constants)")
             + "; \"change\" is what the heating caused.", "",
             "| power | T after heating | contraction after heating | change by heating | "
             "rise time | settling time | overshoot | first-order gain | time constant |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in st["responses"]:
        fo = r["first_order"]["contraction"]
        dc = r["step_info"]["contraction"].get("SteadyStateChange")
        lines.append(f"| {_g(r, 'power_W')} W | {_g(r, 'steady_state_T_K', fmt='{:.2f}')} K | "
                     f"{_g(r, 'steady_state_contraction', fmt='{:.2%}')} | "
                     f"{'n/a' if dc is None else f'{dc:+.2%}'} | "
                     f"{_g(r, 'rise_time_s')} s | "
                     f"{_g(r, 'settling_time_s')} s | {_g(r, 'overshoot_percent')} % | "
                     f"{_g(fo, 'gain_per_W')} 1/W | {_g(fo, 'time_constant_s')} s |")
    lin = st["linearisation"]
    lines += ["", f"Linearised library model at {_g(st, 'operating_point', 'T_K')} K: gain "
              f"{_g(lin, 'gain_contraction_per_W')} 1/W, time constant "
              f"{_g(lin, 'time_constant_s')} s (plotted over the FMU response)."]
    dur = mpc.get("duration_s", math.inf)
    inside = [(t, F) for t, F in plan["load_steps"] if t < dur]
    lines += ["", f"## 4. Tracking the standard scenario ({plan['load_N']:.4g} N"
              + (", unannounced load change" if inside else "") + ")", "",
              "The standard scenario's reference, mapped onto the contraction range this muscle "
              "reaches between ambient and the temperature limit under the load hanging at "
              "each time (for `paper_3x3` it is the standard scenario itself). "
              + (("Unannounced load change: " + ", ".join(f"{F:.4g} N at {t:g} s"
                                                          for t, F in inside) + ".")
                 if inside else f"The shortened run ({dur:g} s) ends before the load change."),
              "",
              "| | MPC | PID |", "|---|---|---|"]
    for key, unit in (("rmse", ""), ("max_abs_error_settled", ""), ("max_temperature", " K"),
                      ("limit_violations", ""), ("energy_J", " J"), ("solve_p50_ms", " ms"),
                      ("solve_p95_ms", " ms"), ("solve_max_ms", " ms")):
        lines.append(f"| {key} | {_g(mpc, key)}{unit} | {_g(pid, key)}{unit} |")
    if mpc.get("rmse_bound"):
        lines += ["", f"MPC / PID RMSE: {mpc['rmse'] / pid['rmse']:.3f}. Best RMSE any "
                  f"controller can reach on this run under the same limits, knowing the "
                  f"load change in advance (`tracking_bound`, clairvoyant): "
                  f"{mpc['rmse_bound']:.4g} ({mpc['rmse_bound'] / pid['rmse']:.3f} x the "
                  f"PID's); the MPC is at {mpc['rmse_over_bound']:.4f} x that bound"
                  + (f", and at {mpc['rmse_over_replanning']:.4f} x the RMSE of re-planning "
                     "at the load change when it happens"
                     if mpc.get("rmse_over_replanning") else "") + "."]
    for w in (mpc.get("warnings") or []) + (pid.get("warnings") or []):
        lines.append(f"\nwarning: {w}")
    horizon = mpc.get("horizon_s")
    lines += ["", "MPC:", "", f"![MPC tracking]({s['mpc']['dir']}/track.png)", "",
              "*MPC (EKF + NMPC). Preview: the MPC sees the reference "
              + (f"{horizon:.3g} s " if horizon else "")
              + "ahead, so it starts heating or cooling before each reference step; the load "
              "change is not announced to it (the estimator finds it from the measured length)."
              "*", "",
              "PID:", "", f"![PID tracking]({s['pid']['dir']}/track.png)", "",
              "*Tuned PID (SIMC). No preview: it acts only once the error appears.*", "",
              "## Files", "",
              "- `summary.json`: every number above",
              f"- `{m['png']}`: library heating curve",
              f"- `{f['fmu']}`: the FMU",
              "- `step/`: step_response.csv, step_response.png, summary.json",
              f"- `{s['mpc']['dir']}/`, `{s['pid']['dir']}/`: track.csv, track.png, summary.json",
              "", "| stage | seconds |", "|---|---|"]
    for k in ("model", "fmu", "step", "mpc", "pid"):
        lines.append(f"| {k} | {s[k]['seconds']} |")
    lines += [f"| total | {s['total_seconds']} |", ""]
    return "\n".join(lines)
