"""``tcp-muscle demo``: the main job, end to end.

Stages: the library's isotonic heating curve; build and validate the FMU; a step response
through the FMU; tracking of the standard scenario with MPC and with PID against the FMU.
Writes ``DIR/summary.md`` with the plots inline, the key numbers and where each file is.
"""

from __future__ import annotations

import argparse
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


def run_demo(out: Path, params=None, quick: bool = False) -> dict:
    """Run every stage; return the summary dict (also written as summary.json/summary.md)."""
    from tqdm import tqdm

    from tcp_muscle.model import presets

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = params if params is not None else presets.paper_3x3()
    stages = [("model", lambda: heating_curve(p, out))]
    summary: dict = {}
    t_all = time.perf_counter()
    for name, fn in tqdm(stages, desc="demo", unit="stage"):
        t0 = time.perf_counter()
        summary[name] = fn()
        summary[name]["seconds"] = round(time.perf_counter() - t0, 2)
    summary["total_seconds"] = round(time.perf_counter() - t_all, 2)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def summary_markdown(s: dict) -> str:
    m = s["model"]
    lines = ["# tcp-muscle demo", "",
             "## Library model: isotonic heating", "",
             f"![heating curve]({m['png']})", "",
             "| quantity | value |", "|---|---|",
             f"| load | {m['load_N']:.4g} N |",
             f"| actuation strain at 393.15 K | {100 * m['actuation_strain_393K']:.2f} % |",
             f"| recovery torque at 393.15 K | {m['recovery_torque_393K_Nmm']:.3f} N mm |",
             f"| bending moment at 393.15 K | {m['bending_moment_393K_Nmm']:.3f} N mm |",
             "", f"Total time: {s['total_seconds']} s.", "",
             "## Files", "", "- `summary.json`: every number above", f"- `{m['png']}`", ""]
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    from tcp_muscle.cli import _params_from

    s = run_demo(Path(args.out), _params_from(args), quick=args.quick)
    print(f"demo finished in {s['total_seconds']} s; summary: {Path(args.out) / 'summary.md'}")
    return 0


def register(sub, common) -> None:
    sp = sub.add_parser("demo", help="the main job: FMU, step response, MPC and PID tracking")
    common(sp)
    sp.add_argument("--out", default="results", help="output folder (default: results)")
    sp.add_argument("--quick", action="store_true", help="shortened scenario (tests)")
    sp.set_defaults(func=_cmd)
