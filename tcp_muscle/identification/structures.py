"""Which thermal structure the data support: fit each, compare by AIC/BIC and residual tests.

The structures (:data:`STRUCTURES`) are the thermal options of the parameter set
(``thermal_nodes``, ``heat_loss_model``; :mod:`tcp_muscle.model.thermal`):

===============  ===============================================  ============================
name             model                                            fitted in addition / instead
===============  ===============================================  ============================
``one-linear``   one lumped node, heat loss ``h A_s (T - T_amb)``  as given
``one-natural``  one node, natural convection x                   ``convection_factor`` for
                 ``convection_factor`` + radiation                ``h_conv``
``two-linear``   a heated core (the mechanics) and a surface      ``core_fraction``,
                 node that loses heat linearly                    ``internal_conductance``
``two-natural``  core and surface nodes, the surface losing heat  ``convection_factor``,
                 by natural convection and radiation              ``core_fraction``,
                                                                  ``internal_conductance``
===============  ===============================================  ============================

``two-linear`` and ``two-natural`` are heated in the core; ``two-linear-surface-heater`` and
``two-natural-surface-heater`` are the same on the surface (``heater_node``; :func:`compare`'s
``heater_node = "auto"`` compares the two where the data can tell them apart). The natural
heat loss's ``convection_geometry`` and ``radiation_view`` are those of the start parameters.

The first structure is fitted on every sample from the start parameters; the others, a
screening, on every k-th sample (at most :data:`SCREEN_SAMPLES` in all; the model still steps
over every sample interval) from its result (warm start, :func:`warm_start`, at most
``WARM_NFEV`` evaluations per parameter). All are compared on those samples (the first by its
residuals there), and a chosen structure other than the first is refitted on every sample to
convergence. Each is fitted to the same runs with
the same weights (measurement sigmas given or estimated
from the data's second differences, independently of the model), so the Gaussian
log-likelihood is ``-2 ln L = RSS + const`` with ``RSS`` the weighted residual sum of squares,
and ``AIC = RSS + 2 k``, ``BIC = RSS + k ln N`` (k fitted parameters, N residuals). The data
support the structure of least BIC; the table also gives each one's misfits (the residual tests
of :mod:`.goodness`), so a structure that wins but still does not explain the data says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from tcp_muscle.model import Params, TCPModelError, thermal

from .core import FitWarning
from .data import Run
from .identify import Identification, default_fit, identify, strided_readings
from .parameters import bounds_for

#: the comparison fits every k-th sample, k such that at most this many remain [1]
SCREEN_SAMPLES = 3000
#: evaluations per fitted parameter allowed for the structures fitted after the first
WARM_NFEV = 2
#: solver tolerance of the refit of the chosen structure (a change of the weighted RSS of
#: 1e-8 relative is far below the chi-square's own spread)
REFIT_TOL = 1e-8
#: a BIC lead below this is no verdict (Kass & Raftery 1995, JASA 90: a difference above 10
#: is very strong evidence) [1]
DECISIVE_BIC = 10.0
#: an unconverged screening fit within this of the best BIC is named as not ruled out [1]
UNCONVERGED_BIC = 100.0


def _ordinal(k: int) -> str:
    """``2nd``, ``3rd``, ``4th``, ``11th``, ``21st``."""
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


#: the two-node fit starts with a core time constant of this many sample steps [1]
CORE_STEPS = 5.0

STRUCTURES = {
    "one-linear": dict(thermal_nodes="one", heat_loss_model="linear"),
    "one-natural": dict(thermal_nodes="one", heat_loss_model="natural"),
    "two-linear": dict(thermal_nodes="two", heat_loss_model="linear", heater_node="core"),
    "two-natural": dict(thermal_nodes="two", heat_loss_model="natural", heater_node="core"),
    "two-linear-surface-heater": dict(thermal_nodes="two", heat_loss_model="linear",
                                      heater_node="surface"),
    "two-natural-surface-heater": dict(thermal_nodes="two", heat_loss_model="natural",
                                       heater_node="surface"),
}
#: the heater node of a two-node structure: its name and the one of the other heater node
HEATED_SURFACE = {"two-linear": "two-linear-surface-heater",
                  "two-natural": "two-natural-surface-heater"}
#: ``heater_node`` values :func:`compare` takes (``auto``: both, where the data tell them apart)
HEATER_NODES = ("core", "surface", "auto")


def with_heater(structure: str, heater_node: str) -> str:
    """The name of ``structure`` with the heater in ``heater_node`` (``core`` or ``surface``;
    one-node structures have no heater node and are returned as they are)."""
    if heater_node not in ("core", "surface"):
        raise ValueError(f"heater_node = {heater_node!r}; allowed: 'core', 'surface'")
    core = {v: k for k, v in HEATED_SURFACE.items()}.get(structure, structure)
    if STRUCTURES.get(core, {}).get("thermal_nodes") != "two":
        return structure
    return HEATED_SURFACE[core] if heater_node == "surface" else core


#: the structures ``--structure auto`` compares (``two-natural`` is fitted when named: its
#: integration costs about as much as the other three together)
AUTO = ("one-linear", "one-natural", "two-linear")


def structure_of(p: Params) -> str:
    """The name in :data:`STRUCTURES` of ``p``'s thermal options."""
    for name, opts in sorted(STRUCTURES.items(), key=lambda kv: -len(kv[1])):
        if all(getattr(p, k) == v for k, v in opts.items()):
            return name
    return f"{p.thermal_nodes}-{p.heat_loss_model}"


#: parameters without effect in a structure (left out of its fit)
NATURAL_ONLY = ("convection_factor", "emissivity")
TWO_ONLY = ("core_fraction", "internal_conductance")


def fit_names(structure: str, fit: Sequence[str]) -> tuple[str, ...]:
    """The names to fit for ``structure`` given the list ``fit``: the natural heat loss fits
    ``convection_factor`` for ``h_conv`` (or ``surface_factor``), two nodes add
    ``core_fraction`` and ``internal_conductance``; a parameter without effect in the
    structure (``emissivity`` with the linear heat loss, the two-node ones with one node) is
    left out."""
    names = list(dict.fromkeys(fit))
    if STRUCTURES[structure]["heat_loss_model"] == "natural":
        names = ["convection_factor" if n in ("h_conv", "surface_factor") else n for n in names]
    else:
        names = [n for n in names if n not in NATURAL_ONLY]
    if STRUCTURES[structure]["thermal_nodes"] == "two":
        names += list(TWO_ONLY)
    else:
        names = [n for n in names if n not in TWO_ONLY]
    return tuple(dict.fromkeys(names))


def warm_start(first: Identification, structure: str) -> Params:
    """Start parameters for ``structure`` from the fit ``first`` of another one: its values,
    with the new heat-loss parameter set so that the steady conductance at the runs' mean
    fitted temperature is the one ``first`` found; a second node starts with a core time
    constant of :data:`CORE_STEPS` sample steps."""
    p0 = first.params
    q = p0.replace(**STRUCTURES[structure])
    T = float(np.mean(np.concatenate([s.T for s in first.simulations])))
    Ta = float(np.mean(np.concatenate([r.T_amb for r in first.runs])))
    if abs(T - Ta) < 1.0:
        return q
    G0 = float(thermal.conductance(p0, T, Ta))
    two = STRUCTURES[structure]["thermal_nodes"] == "two" and p0.thermal_nodes != "two"
    if two:
        # a core time constant of CORE_STEPS sample steps: visible in the data (the preset's
        # internal conductance may give one far below the sample step, where the fit is flat)
        dt = float(np.median(np.concatenate([np.diff(r.time) for r in first.runs])))
        C_core = thermal.node_capacities(q)[0]
        q = q.replace(internal_conductance=max(C_core / (CORE_STEPS * dt), 2.0 * G0))
    if STRUCTURES[structure]["heat_loss_model"] == "natural":
        lo, hi = bounds_for(q, "convection_factor")
        # the secant conductance is nearly proportional to the factor: a few fixed-point
        # steps (one for one node, as the series conductance of two nodes is not)
        for _ in range(3 if two else 1):
            G1 = float(thermal.conductance(q, T, Ta))
            if not G1 > 0:
                break
            q = q.replace(convection_factor=float(np.clip(q.convection_factor * G0 / G1,
                                                          lo * 1.01, hi / 1.01)))
        return q
    if two:
        G_i = q.internal_conductance
        G_s = G0 * G_i / (G_i - G0)
        return q.replace(h_conv=q.h_conv * G_s / float(thermal.surface_conductance(q)))
    return q


def strided_residuals(ident: Identification, stride: int) -> np.ndarray:
    """The weighted residuals of ``ident`` (fitted on every sample) at every ``stride``-th
    sample of each run's length and fitted temperature series."""
    out, i = [], 0
    r = ident.fit.residuals
    fitted = ident.fitted_T or (False,) * len(ident.runs)
    fitted_R = ident.fitted_R or (False,) * len(ident.runs)
    for run, wT, wR in zip(ident.runs, fitted, fitted_R, strict=True):
        for _ in range(2 if wT else 1):
            out.append(r[i:i + len(run)][::stride])
            i += len(run)
        if wR:
            n_R = run.R.size if run.R is not None else 0
            out.append(r[i:i + n_R][strided_readings(run, stride)[0]])
            i += n_R
    return np.concatenate(out)


def compare(runs: Sequence[Run], p: Params, fit: Sequence[str] | None = None,
            structures: Sequence[str] = AUTO, heater_node: str | None = None,
            **kwargs) -> Identification:
    """Fit every structure in ``structures`` (``fit`` and ``kwargs`` as
    :func:`.identify.identify`, adapted to each by :func:`fit_names`) and return the
    identification of the one of least BIC, with the comparison in ``extra["structures"]``
    (``{chosen, table, summary, markdown}``).

    ``heater_node`` (two-node structures): ``None`` the structures as named (``two-linear``
    and ``two-natural`` with the heater where ``p`` has it), ``"core"`` or
    ``"surface"`` each two-node structure with its heater there (:func:`with_heater`),
    ``"auto"`` both: the surface-heated one is fitted where the data can tell them apart, i.e.
    unless the core-heated fit converged, explains the data (no misfit) and has a fast time
    constant below the runs' median sample step (the fast mode then settles within a sample
    step and only the slow mode, which both explain, is seen: the table says it was not
    compared, and why); it starts
    from the core-heated fit when that converged, else as the other structures
    (:func:`warm_start`)."""
    fit = default_fit(runs) if fit is None else fit
    variant_of: dict[str, str] = {}
    if heater_node is None and p.heater_node == "surface":
        structures = tuple(dict.fromkeys(HEATED_SURFACE.get(s, s) for s in structures))
    elif heater_node is not None:
        if heater_node not in HEATER_NODES:
            raise ValueError(f"heater_node = {heater_node!r}; allowed: {list(HEATER_NODES)}")
        if heater_node == "auto":
            listed: list[str] = []
            for s in structures:
                base = with_heater(s, "core") if s in STRUCTURES else s
                listed.append(base)
                if base in HEATED_SURFACE:
                    listed.append(HEATED_SURFACE[base])
                    variant_of[HEATED_SURFACE[base]] = base
            structures = tuple(dict.fromkeys(listed))
        else:
            structures = tuple(dict.fromkeys(with_heater(s, heater_node) if s in STRUCTURES
                                             else s for s in structures))
    if kwargs.get("thermometer", "core") == "surface":
        # a surface thermometer exists in the two-node structures only
        structures = tuple(s for s in structures if STRUCTURES.get(s, {}).get(
            "thermal_nodes") == "two") or ("two-linear",)
    unknown = [s for s in structures if s not in STRUCTURES]
    if unknown or not structures:
        raise ValueError(f"structure(s) {unknown} unknown; allowed: {list(STRUCTURES)}")
    results: dict[str, Identification] = {}
    failed: dict[str, str] = {}
    first: Identification | None = None
    stride = max(1, math.ceil(sum(len(r) for r in runs) / SCREEN_SAMPLES))
    for s in structures:
        names = fit_names(s, fit)
        # the first structure starts at p; the others at its fit (fewer iterations), with at
        # most WARM_NFEV evaluations per parameter
        q = p.replace(**STRUCTURES[s]) if first is None else warm_start(first, s)
        if s in variant_of:
            base = variant_of[s]
            if base not in results:
                failed[s] = f"not compared: {base} was not fitted"
                continue
            qb = results[base].params
            fast = float(min(thermal.time_constants(qb)))
            dt = float(np.median(np.concatenate([np.diff(r.time) for r in runs])))
            explained = results[base].fit.success and not any(
                g.misfit for g in results[base].goodness)
            if explained and fast < dt:
                failed[s] = (f"not compared: the data cannot tell the heater node, the fast "
                             f"mode of {base} ({fast:.3g} s) settles within a sample step "
                             f"({dt:.3g} s)")
                continue
            if results[base].fit.success:
                q = qb.replace(**STRUCTURES[s])
        # the comparison on the same (white-noise) weights for all; the chosen one's noise
        # model comes in its final fit
        kw = dict(kwargs, stride=1 if first is None else stride, noise_model="white")
        if kw.get("covariance") == "bootstrap":       # for the chosen one's final fit only
            kw["covariance"] = "auto"
        if first is not None and kw.get("max_nfev") is None:
            kw["max_nfev"] = WARM_NFEV * len(names)
        try:
            results[s] = identify(runs, q, fit=names, **kw)
        except (TCPModelError, ValueError) as e:
            if first is None and s == structures[0]:
                raise          # the data or the start do not fit the model at all
            failed[s] = f"{type(e).__name__}: {str(e).split(';')[0]}"
            continue
        first = first or results[s]
    if not results:
        raise ValueError("no thermal structure could be fitted: "
                         + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    rows: list[dict[str, Any]] = []
    for s, ident in results.items():
        f = ident.fit
        k = len(f.names)
        # every structure on the same samples: the first was fitted on all of them, its RSS
        # on every stride-th is that of its residuals there
        r_s = f.residuals if ident is not first else strided_residuals(ident, stride)
        N, rss = r_s.size, float(r_s @ r_s)
        mis = [g for g in ident.goodness if g.misfit]
        rows.append(dict(structure=s, k=k, n=N, rss=rss, aic=rss + 2 * k,
                         bic=rss + k * math.log(N), misfits=len(mis),
                         worst_rms_ratio=max(g.rms_ratio for g in ident.goodness),
                         white=sum(g.white for g in ident.goodness),
                         outputs=len(ident.goodness), converged=f.success))
    least = min(rows, key=lambda r: r["bic"])
    for r in rows:
        r["delta_bic"] = r["bic"] - least["bic"]
        r["delta_aic"] = r["aic"] - min(x["aic"] for x in rows)
    # a BIC lead below DECISIVE_BIC is no verdict: of the structures that close, the one
    # with the fewest parameters (the first listed on a tie) is kept
    close = [r for r in rows if r["delta_bic"] < DECISIVE_BIC]
    best = min(close, key=lambda r: (r["k"], rows.index(r)))
    undecided = [r["structure"] for r in close if r is not best]
    # a screening fit that did not converge and came close is not ruled out by its BIC
    open_ = [r["structure"] for r in rows if not r["converged"] and r is not best
             and r["delta_bic"] < UNCONVERGED_BIC]
    chosen = results[best["structure"]]
    coloured = kwargs.get("noise_model", "auto") == "auto" and any(
        g.coloured and g.fitted for g in chosen.goodness)
    coloured = coloured or kwargs.get("covariance") == "bootstrap"
    if chosen is first and coloured:
        # the noise model (or the bootstrap) of the chosen structure: a refit from its own
        # result
        chosen = identify(runs, chosen.params, fit=fit_names(best["structure"], fit),
                          **{"tol": REFIT_TOL, **kwargs})
    elif chosen is not first:
        # the comparison was a screening: refit the chosen structure on every sample, to
        # convergence
        kw = {"tol": REFIT_TOL, **kwargs}
        chosen = identify(runs, chosen.params, fit=fit_names(best["structure"], fit), **kw)
    # the misfits of the chosen structure as finally fitted (a refit on every sample may
    # remove those of its screening fit)
    misfits = sum(g.misfit for g in chosen.goodness)
    worst = max(g.rms_ratio for g in chosen.goodness)
    others = [r["bic"] - best["bic"] for r in rows if r is not best]
    second = min(others) if others else math.inf
    on = f" on every {_ordinal(stride)} sample" if stride > 1 else ""
    if undecided:
        verdict = (f"thermal structure: the data do not distinguish {best['structure']} from "
                   f"{', '.join(undecided)} (BIC within {DECISIVE_BIC:g}{on}): kept "
                   f"{best['structure']}, the one with the fewest parameters")
    else:
        verdict = (f"thermal structure: the data support {best['structure']} (least BIC{on}"
                   + (f", next by {second:.4g}" if math.isfinite(second) else "") + ")")
    if open_:
        verdict += (f"; the screening fit of {', '.join(open_)} did not converge: not ruled "
                    "out")
    verdict += (f"; it still leaves {misfits} misfit(s)" if misfits else
                ", its residuals pass the tests")
    summary = [verdict] + [
        f"  {r['structure']:12s} k {r['k']:2d}  RSS {r['rss']:.6g}  AIC {r['aic']:.6g}  "
        f"BIC {r['bic']:.6g} (+{r['delta_bic']:.4g})  misfits {r['misfits']}/{r['outputs']}, "
        f"worst RMS {r['worst_rms_ratio']:.3g}x the noise"
        + ("" if r["converged"] else " (screening fit, not converged)") for r in rows]
    summary += [f"  {s}: not fitted ({why})" for s, why in failed.items()]
    md = ["## Thermal structure", "", verdict + ".", "",
          "| structure | parameters | RSS | AIC | BIC | dBIC | misfits | worst RMS / noise | "
          "converged |", "|---|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['structure']} | {r['k']} | {r['rss']:.6g} | {r['aic']:.6g} | {r['bic']:.6g} "
           f"| {r['delta_bic']:.4g} | {r['misfits']}/{r['outputs']} | "
           f"{r['worst_rms_ratio']:.3g} | {'yes' if r['converged'] else 'no (screening)'} |"
           for r in rows]
    md += [f"| {s} | - | - | - | - | - | not fitted: {why} | - | - |"
           for s, why in failed.items()]
    section = dict(chosen=best["structure"], table=rows, failed=failed, summary=summary,
                   markdown=md, stride=stride)
    warns = chosen.warnings
    if misfits and len(rows) > 1:
        warns = warns + (FitWarning("misfit", (), (), (
            f"none of the thermal structures {list(results)} explains the data: the best "
            f"({best['structure']}) leaves {misfits} misfit(s), worst residual RMS "
            f"{worst:.3g}x the noise; look for offsets, drift or timing")),)
    return replace(chosen, warnings=warns, extra={**chosen.extra, "structures": section})
