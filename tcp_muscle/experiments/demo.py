"""``tcp-muscle demo``: the main job, end to end.

Stages: the library's isotonic heating curve; build and validate the FMU; a step response
through the FMU; tracking of the standard scenario with MPC and with PID against the FMU.
Writes ``DIR/summary.md`` with the plots inline, the key numbers and where each file is.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np


def heating_curve(p, out: Path, load: float = 0.981) -> dict:
    """Isotonic heating 298 -> 393 K at ``load`` [N]: contraction, torque, bending moment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tcp_muscle.model import coil_equilibrium

    T = np.linspace(p.T_ref, 393.15, 60)
    states, s = [], None
    for t in T:
        s = coil_equilibrium(p, float(t), load, guess=s)
        states.append(s)
    act = np.array([x.actuation_strain for x in states])
    MT = np.array([x.recovery_torque for x in states]) * 1e3
    MB = np.array([x.bending_moment for x in states]) * 1e3
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(T - 273.15, 100 * act, "k-", label="actuation strain")
    ax.set_xlabel("temperature [degC]")
    ax.set_ylabel("actuation strain [%]")
    ax2 = ax.twinx()
    ax2.plot(T - 273.15, MT, "r-", label="recovery torque")
    ax2.plot(T - 273.15, MB, "b--", label="bending moment")
    ax2.set_ylabel("moment [N mm]")
    fig.legend(loc="upper left", bbox_to_anchor=(0.12, 0.88), fontsize=8)
    ax.set_title(f"isotonic heating under {load:.3g} N (library model)")
    fig.tight_layout()
    png = out / "heating_curve.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return dict(png=png.name, load_N=load, actuation_strain_393K=float(act[-1]),
                recovery_torque_393K_Nmm=float(MT[-1]), bending_moment_393K_Nmm=float(MB[-1]),
                contraction_393K=float(states[-1].contraction))


def build_and_validate(p, out: Path) -> dict:
    """Build the FMU into ``out`` and run fmpy's validator on it."""
    from fmpy.validation import validate_fmu

    from tcp_muscle.fmu_build.build import build_fmu

    fmu = build_fmu(out / "TCPMuscle.fmu", params=p, causality="isotonic")
    problems = validate_fmu(str(fmu))
    return dict(fmu=fmu.name, validation_problems=list(problems),
                size_kB=round(fmu.stat().st_size / 1024, 1))


def step_stage(p, out: Path, fmu: Path, quick: bool) -> dict:
    from tcp_muscle.experiments.step import run_step_experiment

    d = out / "step"
    s = run_step_experiment([1.0, 3.0], 0.981, d, p, heat_duration=30.0 if quick else 60.0,
                            fmu_path=fmu)
    return dict(dir="step", summary=s)


def track_stage(p, out: Path, fmu: Path, controller: str, quick: bool) -> dict:
    from tcp_muscle.experiments.loop import run_tracking

    d = out / f"track_{controller}"
    s = run_tracking(controller, "standard", out_dir=d, params=p, fmu_path=fmu,
                     duration=60.0 if quick else None, bound=controller == "mpc")
    return dict(dir=d.name, summary=s)


def run_demo(out: Path, params=None, quick: bool = False) -> dict:
    """Run every stage; return the summary dict (also written as summary.json/summary.md)."""
    from tqdm import tqdm

    from tcp_muscle.model import presets

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = params if params is not None else presets.paper_3x3()
    fmu = out / "TCPMuscle.fmu"
    stages = [("model", lambda: heating_curve(p, out)),
              ("fmu", lambda: build_and_validate(p, out)),
              ("step", lambda: step_stage(p, out, fmu, quick)),
              ("mpc", lambda: track_stage(p, out, fmu, "mpc", quick)),
              ("pid", lambda: track_stage(p, out, fmu, "pid", quick))]
    summary: dict = {"quick": quick}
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
    m, f = s["model"], s["fmu"]
    st = s["step"]["summary"]
    mpc, pid = s["mpc"]["summary"], s["pid"]["summary"]
    lines = ["# tcp-muscle demo", "",
             "Everything below was produced by `tcp-muscle demo`"
             + (" (shortened scenario)." if s.get("quick") else "."), "",
             "## 1. Library model: isotonic heating", "",
             f"![heating curve]({m['png']})", "",
             "| quantity | value |", "|---|---|",
             f"| load | {m['load_N']:.4g} N |",
             f"| actuation strain at 393.15 K | {100 * m['actuation_strain_393K']:.2f} % |",
             f"| recovery torque at 393.15 K | {m['recovery_torque_393K_Nmm']:.3f} N mm |",
             f"| bending moment at 393.15 K | {m['bending_moment_393K_Nmm']:.3f} N mm |", "",
             "## 2. FMU", "",
             f"`{f['fmu']}` ({f['size_kB']} kB), FMI 3.0 Model Exchange + Co-Simulation. "
             "fmpy validation: "
             + ("**no problems**." if not f["validation_problems"]
                else "problems: " + "; ".join(map(str, f["validation_problems"]))), "",
             "## 3. Step response through the FMU", "",
             "![step response](step/step_response.png)", "",
             "| power | rise time | settling time | overshoot | steady contraction | "
             "first-order gain | time constant |", "|---|---|---|---|---|---|---|"]
    for r in st["responses"]:
        fo = r["first_order"]["contraction"]
        lines.append(f"| {_g(r, 'power_W')} W | {_g(r, 'rise_time_s')} s | "
                     f"{_g(r, 'settling_time_s')} s | {_g(r, 'overshoot_percent')} % | "
                     f"{_g(r, 'steady_state_contraction')} | {_g(fo, 'gain_per_W')} 1/W | "
                     f"{_g(fo, 'time_constant_s')} s |")
    lin = st["linearisation"]
    lines += ["", f"Linearised library model at {_g(st, 'operating_point', 'T_K')} K: gain "
              f"{_g(lin, 'gain_contraction_per_W')} 1/W, time constant "
              f"{_g(lin, 'time_constant_s')} s (plotted over the FMU response)."]
    lines += ["", "## 4. Tracking the standard scenario (100 g, unannounced +50 % load)", "",
              "| | MPC | PID |", "|---|---|---|"]
    for key, unit in (("rmse", ""), ("max_abs_error_settled", ""), ("max_temperature", " K"),
                      ("limit_violations", ""), ("energy_J", " J"), ("solve_p50_ms", " ms"),
                      ("solve_p95_ms", " ms"), ("solve_max_ms", " ms")):
        lines.append(f"| {key} | {_g(mpc, key)}{unit} | {_g(pid, key)}{unit} |")
    if mpc.get("rmse_bound"):
        lines += ["", f"MPC / PID RMSE: {mpc['rmse'] / pid['rmse']:.3f}. Best RMSE any "
                  f"controller can reach on this run under the same limits, learning of the "
                  f"load change when it happens (`tracking_bound`): {mpc['rmse_bound']:.4g} "
                  f"({mpc['rmse_bound'] / pid['rmse']:.3f} x the PID's); the MPC is at "
                  f"{mpc['rmse_over_bound']:.4f} x that bound."]
    for w in (mpc.get("warnings") or []) + (pid.get("warnings") or []):
        lines.append(f"\nwarning: {w}")
    lines += ["", "MPC:", "", f"![MPC tracking]({s['mpc']['dir']}/track.png)", "",
              "PID:", "", f"![PID tracking]({s['pid']['dir']}/track.png)", "",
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

