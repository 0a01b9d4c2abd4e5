"""The report folder of an identification: per run a plot of measured and fitted length (and
temperature) against time with the residuals and their autocorrelation (with the 99 %
white-noise band), a CSV of the same series, the parameter table with uncertainties, the
goodness of fit per run and output, the validation scores and the warnings (``report.md``), and
the fit's summary (``fit.json``)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from .identify import Identification, has_resistance, model_resistance


def write_report(ident: Identification, out: str | Path) -> Path:
    """Write the report folder ``out`` and return the path of its ``report.md``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = []
    for k, (run, sim) in enumerate(zip(ident.runs, ident.simulations, strict=True), start=1):
        has_T = run.T is not None
        R_fit = (model_resistance(ident.params, run, sim) if has_resistance(run)
                 and run.R is not None and run.R_at is not None else None)
        rows = 3 + has_T + (R_fit is not None)
        fig, axes_all = plt.subplots(rows, 1, figsize=(8, 2 * rows + 1.5),
                                     constrained_layout=True)
        axes = axes_all[:-1]
        ax = axes[0]
        ax.plot(run.time, 1e3 * run.length, ".", ms=2, color="0.5", label="measured")
        ax.plot(run.time, 1e3 * sim.length, "-", color="C0", lw=1.2, label="fitted model")
        ax.set_ylabel("length [mm]")
        ax.set_title(f"run {k}: {run.name}", fontsize=9)
        ax = axes[1]
        ax.plot(run.time, 1e6 * (run.length - sim.length), ".", ms=2, color="C3",
                label=f"measured - fitted (RMS {1e6 * ident.rms_length[k - 1]:.3g} um)")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel("length residual [um]")
        ax.legend(loc="best")
        if has_T:
            ax = axes[2]
            ax.plot(run.time, run.T, ".", ms=2, color="0.5", label="measured T")
            ax.plot(run.time, sim.T, "-", color="C1", lw=1.2,
                    label=f"fitted T (RMS {ident.rms_T[k - 1]:.3g} K)")
            ax.set_ylabel("temperature [K]")
            ax.legend(loc="best")
        if R_fit is not None and run.R is not None and run.R_at is not None:
            ax = axes[2 + has_T]
            ax.plot(run.time[run.R_at], run.R, ".", ms=2, color="0.5", label="measured R")
            ax.plot(run.time, R_fit, "-", color="C4", lw=1.2, label="fitted R(T, c)")
            ax.set_ylabel("resistance [Ohm]")
            ax.legend(loc="best")
        ax2 = axes[0].twinx()
        ax2.step(run.time, run.P_heat, where="post", color="C2", lw=0.8, alpha=0.6,
                 label="P_heat")
        ax2.set_ylabel("P_heat [W]", color="C2")
        h1, l1 = axes[0].get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        axes[0].legend(h1 + h2, l1 + l2, loc="best")
        axes[-1].set_xlabel("time [s]")
        ax = axes_all[-1]
        for i, g in enumerate(x for x in ident.goodness if x.run == run.name):
            lags = np.arange(len(g.acf))
            ax.plot(lags + 0.15 * i, g.acf, "o-", ms=3, lw=0.8, label=f"{g.output} residual")
            band = g.acf_band
        if any(x.run == run.name for x in ident.goodness):
            ax.axhspan(-band, band, color="0.85", label="99 % band of white noise")
            ax.legend(loc="best", fontsize=8)
        ax.set_xlabel("lag [samples]")
        ax.set_ylabel("autocorrelation")
        name = f"run{k}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figures.append(name)
        with open(out / f"run{k}.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["time [s]", "P_heat [W]", "F_load [N]", "length [m]",
                        "length_fit [m]", "T [K]", "T_fit [K]", "R [Ohm]", "R_fit [Ohm]"])
            T = run.T if has_T and run.T is not None else np.full(len(run), math.nan)
            R = np.full(len(run), math.nan)
            if R_fit is not None and run.R is not None and run.R_at is not None:
                R[run.R_at] = run.R
            Rf = R_fit if R_fit is not None else np.full(len(run), math.nan)
            for row in zip(run.time, run.P_heat, run.F_load, run.length, sim.length, T, sim.T,
                           R, Rf, strict=True):
                w.writerow(["" if not math.isfinite(x) else repr(float(x)) for x in row])
    (out / "fit.json").write_text(json.dumps(ident.as_dict(), indent=2) + "\n",
                                  encoding="utf-8")
    md = out / "report.md"
    md.write_text(_markdown(ident, figures), encoding="utf-8")
    return md


def _markdown(ident: Identification, figures: list[str]) -> str:
    f = ident.fit
    lines = ["# Identification report", "",
             f"{len(ident.runs)} run(s), {sum(len(r) for r in ident.runs)} samples; "
             f"{'converged' if f.success else 'NOT converged'} after {f.nfev} evaluations. "
             f"Weights: sigma_length = {ident.sigma_length:.3g} m"
             + ("" if math.isnan(ident.sigma_T) else f", sigma_T = {ident.sigma_T:.3g} K")
             + ("" if math.isnan(ident.sigma_R) else f", sigma_R = {ident.sigma_R:.3g} Ohm")
             + f"; {f.noise}.", "",
             "| parameter | fitted | standard error | relative | start | bounds |",
             "|---|---|---|---|---|---|"]
    for n, v, s, v0, lo, hi in zip(f.names, f.values, f.sigma, f.start, f.lower, f.upper,
                                   strict=True):
        rel = f"{100 * s / abs(v):.3g} %" if v else "-"
        lines.append(f"| `{n}` | {v:.6g} | {s:.3g} | {rel} | {v0:.6g} | "
                     f"[{lo:.4g}, {hi:.4g}] |")
    lines += ["", "Units: SI (W/(m2.K), J/(kg.K), m, rad, K).", "",
              "| run | samples | RMS length [m] | RMS T [K] |", "|---|---|---|---|"]
    for k, (r, rl, rt) in enumerate(zip(ident.runs, ident.rms_length, ident.rms_T,
                                        strict=True), start=1):
        lines.append(f"| {k}: {r.name} | {len(r)} | {rl:.3g} | "
                     f"{'-' if math.isnan(rt) else f'{rt:.3g}'} |")
    lines += ["", f"Covariance: {f.covariance}.", "", "## Goodness of fit", "",
              "| run | output | fitted | fit [%] | RMS / noise | chi2_red | lag-1 acf (band) "
              "| Ljung-Box p | max ccf with dP (lag) |", "|---|---|---|---|---|---|---|---|---|"]
    for label, rows in (("", ident.goodness), ("validation: ", ident.validation)):
        for g in rows:
            ccf = "-" if not math.isfinite(g.ccf_power) else f"{g.ccf_power:.2f} ({g.ccf_lag})"
            lines.append(f"| {label}{g.run} | {g.output} | {'yes' if g.fitted else 'no'} | "
                         f"{g.nrmse_fit:.2f} | {g.rms_ratio:.3g} | {g.chi2_reduced:.3g} | "
                         f"{g.lag1:.3f} (+-{g.acf_band:.3f}) | {g.ljung_box_p:.2g} | {ccf} |")
    for key in ("structures", "lti"):
        sec = ident.extra.get(key)
        if sec and sec.get("markdown"):
            lines += ["", *sec["markdown"]]
    if ident.notes:
        lines += ["", "## Notes on the data", ""] + [f"- {n}" for n in ident.notes]
    lines += ["", "## Correlations", "",
              "| | " + " | ".join(f"`{n}`" for n in f.names) + " |",
              "|---|" + "---|" * len(f.names)]
    for n, row in zip(f.names, f.correlation, strict=True):
        lines.append(f"| `{n}` | " + " | ".join(
            "-" if not math.isfinite(x) else f"{x:+.3f}" for x in row) + " |")
    lines += ["", "## Warnings", ""]
    lines += [f"- **{w.kind}**: {w.message}" for w in ident.warnings] or [
        "None: the residuals are the noise and every parameter is determined by the data."]
    lines += ["", "## Runs", ""]
    lines += [f"![run {k}]({name})" for k, name in enumerate(figures, start=1)]
    return "\n".join(lines) + "\n"
