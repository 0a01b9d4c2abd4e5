"""Benchmark: tracking against plants unlike the controller's model (model mismatch).

Run: ``python benchmarks/bench_mismatch.py [--quick] [--workers N] [--out DIR]`` (prints the
case table and the summary rows); ``run()`` returns the summary rows for ``tcp-muscle bench``.
``--real-sensor`` runs only the sensor-and-rig cases instead (:func:`real_sensor_cases`: Plant
objects through ``TrackingSettings(plant=obj)``, the library plant behind the wrappers of
:mod:`tcp_muscle.runtime.sensors`).
The runs are the campaign ``benchmarks/campaigns/mismatch.toml``, run by the campaign engine
(:func:`tcp_muscle.experiments.campaign.run_campaign`, the code of ``tcp-muscle campaign``).
The controllers (MPC with its estimator, PID) always use the nominal ``paper_3x3``; each
plant is the FMU with perturbed parameters (heat-loss coefficient, heat capacity, stiffness,
coil radius and combinations) set at instantiation, so the controller is not told the
difference. Every case runs the standard scenario, an unreachable reference and an
unannounced +20 K ambient step, with the length alone and with the temperature measured as
well (seed 0).

Targets: with the temperature measured, no plant sample above T_max in any case and a mean
error over the middle of each reachable hold below 1e-3; length only, a plant maximum at most
T_max + 2 K and the MPC's RMSE at most the PID's in every case; no plant error; nominal plant:
RMSE within 2 % of 0.0100 on the standard scenario, MPC solve median <= 1.5 ms, p95 <= 5 ms.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

T_MAX = 393.15
SPEC = Path(__file__).resolve().parent / "campaigns" / "mismatch.toml"
#: the plants of ``--quick`` (and the standard scenario shortened to 100 s)
QUICK = ("nominal", "h_conv x0.6", "h_conv x1.5", "h x0.7 c_p x1.3 R_c x1.1 E1 x0.85")
SCENARIOS = ("standard", "unreachable", "ambient_step")
METRIC_KEYS = ("status", "rmse", "max_hold_offset", "max_abs_error_settled", "max_temperature",
               "limit_violations", "solve_p50_ms", "solve_p95_ms", "wall_s")


def _quick(data: dict) -> dict:
    data["plant"]["case"] = [c for c in data["plant"]["case"] if c["name"] in QUICK]
    for sc in data["scenario"]:
        if sc["name"] == "standard":
            sc["duration"] = 100.0
    return data


def load(quick: bool = False):
    """The mismatch campaign (``quick``: four plants, a 100 s standard scenario)."""
    from tcp_muscle.experiments.campaign import load_spec

    return load_spec(SPEC, _quick if quick else None)


def case_rows(table: list[dict]) -> list[dict]:
    """The campaign's table as one row per (case, scenario, measurement) with the MPC's and
    the PID's metrics side by side."""
    by: dict[tuple, dict[str, Any]] = {}
    for r in table:
        key = (r["plant"], r["scenario"], bool(r["use_temperature"]))
        row = by.setdefault(key, {"case": r["plant"], "scenario": r["scenario"],
                                  "use_temperature": bool(r["use_temperature"])})
        row[r["controller_type"]] = {k: r.get(k) for k in METRIC_KEYS}
    order = {name: i for i, name in enumerate(("nominal", *(
        c for c in dict.fromkeys(r["plant"] for r in table) if c != "nominal")))}
    return sorted(by.values(), key=lambda r: (order[r["case"]], SCENARIOS.index(r["scenario"]),
                                              r["use_temperature"]))


def run_cases(quick: bool = False, progress: bool = False, workers: int | None = None,
              out: str | Path | None = None) -> list[dict]:
    """Run the campaign (into ``out``, else a temporary folder) and return its case rows."""
    from tcp_muscle.experiments.campaign import run_campaign

    spec = load(quick)
    with tempfile.TemporaryDirectory() as tmp:
        res = run_campaign(spec, Path(out) if out else Path(tmp), workers=workers,
                           progress=progress)
        return case_rows(list(res.rows.values()))


def _max(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return max(xs) if xs else math.nan


def summary_rows(rows: list[dict]) -> list[dict]:
    """The figures against the targets (rows in the ``tcp-muscle bench`` format)."""
    nom = next(r for r in rows if r["case"] == "nominal" and r["scenario"] == "standard"
               and not r["use_temperature"])
    withT = [r for r in rows if r["use_temperature"]]
    lenonly = [r for r in rows if not r["use_temperature"]]
    errors = sum(r[c]["status"] != "ok" for r in rows for c in ("mpc", "pid"))
    worse = [r for r in lenonly if r["mpc"]["rmse"] > r["pid"]["rmse"]]
    reach = [r for r in withT if r["scenario"] != "unreachable"]
    return [
        dict(name="nominal plant: MPC RMSE, standard scenario", value=nom["mpc"]["rmse"],
             unit="1", target="0.0100+-2%", baseline="PID, same run",
             baseline_value=nom["pid"]["rmse"], ratio=nom["mpc"]["rmse"] / nom["pid"]["rmse"]),
        dict(name="nominal plant: MPC solve median", value=nom["mpc"]["solve_p50_ms"],
             unit="ms", target="<= 1.5", baseline="", baseline_value=None, ratio=None),
        dict(name="nominal plant: MPC solve p95", value=nom["mpc"]["solve_p95_ms"],
             unit="ms", target="<= 5", baseline="", baseline_value=None, ratio=None),
        dict(name="with T: MPC samples above T_max (all cases)",
             value=sum(r["mpc"]["limit_violations"] for r in withT), unit="samples",
             target="0", baseline="PID with T guard",
             baseline_value=sum(r["pid"]["limit_violations"] for r in withT), ratio=None),
        dict(name="with T: MPC worst plant maximum", value=_max(r["mpc"]["max_temperature"]
                                                               for r in withT),
             unit="K", target=f"<= {T_MAX}", baseline="PID with T guard",
             baseline_value=_max(r["pid"]["max_temperature"] for r in withT), ratio=None),
        dict(name="with T: MPC worst hold mean error", value=_max(
            abs(r["mpc"]["max_hold_offset"]) for r in reach
            if r["mpc"]["max_hold_offset"] is not None), unit="1", target="< 1e-3",
             baseline="PID", baseline_value=_max(abs(r["pid"]["max_hold_offset"])
                                                 for r in reach), ratio=None),
        dict(name="length only: MPC worst plant maximum", value=_max(
            r["mpc"]["max_temperature"] for r in lenonly), unit="K",
             target=f"<= {T_MAX + 2:.2f}", baseline="PID",
             baseline_value=_max(r["pid"]["max_temperature"] for r in lenonly), ratio=None),
        dict(name="length only: cases with MPC RMSE > PID RMSE", value=len(worse),
             unit="cases", target="0", baseline=f"of {len(lenonly)} cases",
             baseline_value=len(lenonly), ratio=None),
        dict(name="runs ending in a plant error", value=errors, unit="runs", target="0",
             baseline=f"of {2 * len(rows)} runs", baseline_value=2 * len(rows), ratio=None),
    ]


def format_cases(rows: list[dict]) -> str:
    head = (f"{'plant':36s} {'scenario':12s} {'T':1s} | {'MPC rmse':>8s} {'PID rmse':>8s} | "
            f"{'MPC off':>8s} {'PID off':>8s} | {'MPC maxT':>8s} {'viol':>4s} | "
            f"{'PID maxT':>8s} {'viol':>4s}")
    out = [head, "-" * len(head)]
    for r in rows:
        m, q = r["mpc"], r["pid"]
        flag = "" if m["status"] == "ok" and q["status"] == "ok" else "  plant error"
        meas = "T" if r["use_temperature"] else "-"
        out.append(f"{r['case'][:36]:36s} {r['scenario']:12s} {meas}"
                   f" | {m['rmse']:8.4f} {q['rmse']:8.4f} | {m['max_hold_offset']:8.1e} "
                   f"{q['max_hold_offset']:8.1e} | {m['max_temperature']:8.1f} "
                   f"{m['limit_violations']:4d} | {q['max_temperature']:8.1f} "
                   f"{q['limit_violations']:4d}{flag}")
    return "\n".join(out)


def run(quick: bool = False) -> list[dict]:
    """Summary rows for ``tcp-muscle bench`` (the campaign's progress bar on stderr)."""
    return summary_rows(run_cases(quick, progress=True))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="four plants, 100 s standard scenario")
    ap.add_argument("--workers", type=int, help="worker processes (default: the cores)")
    ap.add_argument("--out", help="keep the campaign's table and report in this folder")
    ap.add_argument("--real-sensor", action="store_true",
                    help="only the sensor-and-rig cases (outliers, lost samples, untold load, "
                         "thermometer position, resistance model, delay)")
    args = ap.parse_args(argv)
    if args.real_sensor:
        print(format_real_sensor(run_real_sensor()))
        return 0
    rows = run_cases(args.quick, progress=True, workers=args.workers, out=args.out)
    print(file=sys.stderr)
    print(format_cases(rows))
    print()
    for r in summary_rows(rows):
        bv = r["baseline_value"]
        print(f"{r['name']:48s} {r['value']:10.4g} {r['unit']:8s} target {r['target']:12s}"
              + (f" ({r['baseline']}: {bv:.4g})" if bv is not None else ""))
    return 0



# ------------------------------------------------------------------------------ real sensors
def _library(params=None, T_noise: float = 0.0, seed: int = 0):
    from tcp_muscle.model import presets
    from tcp_muscle.runtime.library_plant import LibraryPlant

    noise = {"length": 1e-5} | ({"T": T_noise} if T_noise > 0 else {})
    return LibraryPlant(params or presets.paper_3x3(), {"T": 298.15, "T_amb": 298.15,
                                                       "F_load": 0.981}, noise=noise, seed=seed)


def real_sensor_cases() -> list[tuple[str, str, Any, dict]]:
    """(name, controller, plant factory, settings) of the sensor-and-rig cases: outliers,
    a lost sample, an untold load, an untold thermometer position, a wrong resistance model,
    an untold delay; each a Plant object run through ``TrackingSettings(plant=obj)``."""
    import dataclasses

    from tcp_muscle.model import presets, thermal
    from tcp_muscle.runtime import sensors

    p = presets.paper_3x3()

    def two_node(ratio):
        q = dataclasses.replace(p, thermal_nodes="two", core_fraction=0.5,
                                internal_conductance=ratio * thermal.conductance(p))
        return lambda: sensors.structural_plant(_library(q, T_noise=0.1), T_sensor="surface")

    wrong_R = dataclasses.replace(p, R_ref=0.95 * p.R_ref, alpha_R=0.8 * p.alpha_R)
    cases: list[tuple[str, str, Any, dict]] = []
    for c in ("mpc", "pid"):
        cases += [
            ("nominal", c, _library, {}),
            ("1 % length outliers of 1 mm", c,
             lambda: sensors.OutlierSensor(_library(), 0.01, 1e-3, seed=1), {}),
            ("one NaN length at 40 s", c, lambda: sensors.DropoutSensor(_library(), at=[200]),
             {}),
            ("load 2.5x untold, no load step", c,
             lambda: sensors.ScaledLoad(_library(), 2.5), {"load_steps": []}),
            ("untold 0.2 s length delay", c,
             lambda: sensors.DelayedSensor(_library(), 0.2), {}),
        ]
    for r in (4.0, 10.0):
        cases.append((f"two-node {r:g}x, surface thermometer, unreachable", "mpc", two_node(r),
                      {"scenario": "unreachable", "use_temperature": True}))
    cases.append(("self-sensing R_ref -5 % alpha_R -20 %, unreachable", "mpc", lambda: "library",
                  {"scenario": "unreachable", "plant_params": wrong_R, "drive": "voltage",
                   "measure_resistance": True}))
    return cases


def run_real_sensor() -> list[dict]:
    """Run :func:`real_sensor_cases`: one row each (RMSE, plant maximum, warnings)."""
    from tcp_muscle.experiments.loop import TrackingSettings, run_experiment

    rows = []
    for name, c, make, kw in real_sensor_cases():
        plant = make()
        s = run_experiment(TrackingSettings(controller=c, plant=plant, **kw), png=False)
        warn = [w for w in s["warnings"] if w.startswith("estimator inconsistent")]
        rows.append({"case": name, "controller": c, "rmse": s["rmse"],
                     "max_temperature": s["max_temperature"], "status": s["status"],
                     "warnings": len(s["warnings"]), "inconsistency_warnings": len(warn),
                     "outliers": sum((s.get("estimator") or {}).get("outliers_rejected",
                                                                    {}).values()),
                     "load_warning": any(w.startswith("load estimate") for w in s["warnings"])})
    return rows


def format_real_sensor(rows: list[dict]) -> str:
    head = (f"{'case':52s} {'ctrl':4s} | {'rmse':>8s} {'maxT-Tmax':>9s} | {'warn':>4s} "
            f"{'incons':>6s} {'outl':>4s} {'load':>4s}")
    out = [head, "-" * len(head)]
    for r in rows:
        out.append(f"{r['case'][:52]:52s} {r['controller']:4s} | {r['rmse']:8.5f} "
                   f"{r['max_temperature'] - T_MAX:+9.2f} | {r['warnings']:4d} "
                   f"{r['inconsistency_warnings']:6d} {r['outliers']:4d} "
                   f"{'yes' if r['load_warning'] else '-':>4s}")
    return "\n".join(out)


if __name__ == "__main__":
    raise SystemExit(main())
