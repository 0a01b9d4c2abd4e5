"""Identification of a muscle from measured time series (one or more runs).

The model is the FMU's own (:mod:`.simulate`: exact zero-order-hold step of the library's
thermal ODE, then the coil equilibrium at every sample). The fit (:mod:`.core`) is bounded
nonlinear least squares on the length, and on the temperature when a run has a ``T`` column,
each divided by its measurement standard deviation:

``r = [(L_model + length_offset - L) / sigma_L, (T_model + T_offset - T) / sigma_T,
(R(T_model, c_model) - R) / sigma_R]`` over all runs and samples.

The resistance term enters for the runs that carry a resistance reading (:mod:`.data`: a
``resistance`` column, or voltage and current) when an electrical parameter
(:data:`.parameters.ELECTRICAL`: ``R_ref``, ``alpha_R``, ``R_contraction``) is fitted; the
model's resistance is :func:`tcp_muscle.model.electrical.resistance` at the simulated core
temperature and contraction. The heating power is the logged one (or the one computed from
voltage and current, with a note), held over each sample interval, so the electrical
parameters do not change the thermal response. Otherwise the resistance reading is scored as a
check of the model (goodness of fit, misfit warning) and not fitted.

``sigma_L`` [m], ``sigma_T`` [K] and ``sigma_R`` [Ohm] are given, or estimated from the data's
second differences (:func:`.data.noise_estimate`, pooled over the runs); with estimated sigmas
the classical covariance is scaled by the residuals' reduced chi-square. When the residuals are
not white the reported covariance is the Newey-West HAC one over each run's and output's
series (:func:`.core.fit`). Fitted: the parameters named in ``fit`` (from
:data:`.parameters.FITTABLE`), the bench's nuisance parameters (:data:`.parameters.NUISANCE`:
``length_offset`` [m], ``T_offset`` [K], ``switch_delay`` [s]) and, per run k = 1, 2, ...
(names ``"T0"``, ``"ambient_drift"``), the initial temperature ``T0[k]`` [K] and the ambient
drift ``ambient_drift[k]`` [K/s].

After the fit every output of every run is scored (:mod:`.goodness`): NRMSE fit, RMS against
the noise, residual whiteness and cross-correlation with the power; residuals the noise does
not explain give a ``misfit`` warning naming the run, the output and the figures.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tcp_muscle.model import Params, TCPModelError, coil_equilibrium_batch, electrical, presets
from tcp_muscle.model.coil import T_MAX, T_MIN

from . import core
from .core import FitWarning
from .data import Run, noise_estimate
from .goodness import OutputFit, assess, misfit_warning, outlier_warning, prewhiten
from .parameters import (
    ELECTRICAL,
    FITTABLE,
    NUISANCE,
    PARAMETER_SCALE,
    PER_RUN,
    advice,
    bounds_for,
    nuisance_bounds,
    nuisance_scale,
)
from .simulate import Simulation, simulate

DEFAULT_FIT = ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency", "T0")
#: added to :data:`DEFAULT_FIT` when a run carries a resistance reading
DEFAULT_ELECTRICAL = ("R_ref", "alpha_R")
#: every name ``fit`` accepts
ALLOWED = FITTABLE + NUISANCE + PER_RUN
#: the covariances ``identify`` offers
COVARIANCES = ("auto", "classical", "HAC", "bootstrap")
#: the nodes a thermometer may read
THERMOMETERS = ("core", "surface")
#: the noise models ``identify`` offers
NOISE_MODELS = ("auto", "white")
#: a measured length further than this factor from the fabricated length is refused
LENGTH_FACTOR = 2.0


@dataclass(frozen=True)
class Bench:
    """The bench's nuisance values of a fit (SI): offsets added to the model's outputs, the
    switching delay [s] and each run's ambient drift [K/s] (zero unless fitted)."""

    length_offset: float = 0.0
    T_offset: float = 0.0
    switch_delay: float = 0.0
    ambient_drift: tuple[float, ...] = ()

    def drift(self, k: int) -> float:
        """Ambient drift of run ``k`` (0-based) [K/s]."""
        return self.ambient_drift[k] if k < len(self.ambient_drift) else 0.0

    def as_dict(self) -> dict:
        return dict(length_offset=self.length_offset, T_offset=self.T_offset,
                    switch_delay=self.switch_delay, ambient_drift=list(self.ambient_drift))


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify` (SI units).

    Attributes
    ----------
    params : Params
        The fitted parameter set.
    fit : core.FitResult
        Values, standard errors, correlations and the fit's warnings.
    runs : tuple of Run
        The data.
    T0 : numpy.ndarray
        Initial temperature of each run [K] (fitted or held).
    simulations : tuple of Simulation
        The fitted model at every run's samples (without the sensor offsets).
    sigma_length, sigma_T : float
        Measurement standard deviations used as weights [m], [K] (``sigma_T`` is ``nan`` when
        no run has a temperature column).
    rms_length, rms_T : numpy.ndarray
        RMS of the fitted minus measured length [m] and temperature [K] per run (``nan`` for a
        run without ``T``).
    warnings : tuple of FitWarning
        Misfit and identifiability verdicts, machine-readable.
    fitted_T : tuple of bool
        Whether each run's ``T`` column was fitted (else its RMS is a check on the model).
    sigma_R : float
        Standard deviation of the resistance reading used as weight [Ohm] (``nan`` when no
        run carries one).
    fitted_R : tuple of bool
        Whether each run's resistance reading was fitted (else it is scored as a check).
    bench : Bench
        Sensor offsets, switching delay and ambient drifts (fitted or zero).
    goodness : tuple of OutputFit
        Per run and output: fit %, RMS against noise, whiteness, cross-correlation.
    notes : tuple of str
        What reading the data changed (unit conversions, repeated time stamps).
    validation : tuple of OutputFit
        Scores on held-out runs (:func:`validate`).
    extra : dict
        Further JSON-ready sections (structure comparison, LTI export).
    """

    params: Params
    fit: core.FitResult
    runs: tuple[Run, ...]
    T0: np.ndarray
    simulations: tuple[Simulation, ...]
    sigma_length: float
    sigma_T: float
    rms_length: np.ndarray
    rms_T: np.ndarray
    warnings: tuple[FitWarning, ...]
    fitted_T: tuple[bool, ...] = ()
    bench: Bench = field(default_factory=Bench)
    goodness: tuple[OutputFit, ...] = ()
    notes: tuple[str, ...] = ()
    validation: tuple[OutputFit, ...] = ()
    extra: dict = field(default_factory=dict)
    sigma_R: float = math.nan
    fitted_R: tuple[bool, ...] = ()
    thermometer: str = "core"

    def as_dict(self) -> dict:
        """JSON-ready summary (without the time series)."""
        f = self.fit.as_dict()
        return dict(fit=f, runs=[r.name for r in self.runs], T0=self.T0.tolist(),
                    sigma_length=self.sigma_length,
                    sigma_T=None if math.isnan(self.sigma_T) else self.sigma_T,
                    sigma_R=None if math.isnan(self.sigma_R) else self.sigma_R,
                    rms_length=self.rms_length.tolist(),
                    rms_T=[None if math.isnan(x) else float(x) for x in self.rms_T],
                    covariance=self.fit.covariance, bench=self.bench.as_dict(),
                    goodness=[g.as_dict() for g in self.goodness],
                    validation=[g.as_dict() for g in self.validation],
                    notes=list(self.notes),
                    warnings=[w.as_dict() for w in self.warnings],
                    thermometer=self.thermometer, **self.extra)

    def text(self) -> str:
        """The fit as printed by ``tcp-muscle identify``."""
        f = self.fit
        n = sum(len(r) for r in self.runs)
        lines = [f"identification of {len(f.names)} parameter(s) from {len(self.runs)} run(s), "
                 f"{n} samples: {'converged' if f.success else 'NOT converged'} "
                 f"({f.nfev} evaluations); {f.noise}; covariance {f.covariance}"]
        lines += [f"  note: {t}" for t in self.notes]
        for name, v, s, v0 in zip(f.names, f.values, f.sigma, f.start, strict=True):
            lines.append(f"  {name:28s} = {_fmt(name, v)} +- {_fmt(name, s, True)} "
                         f"(start {_fmt(name, v0)})")
        for g in self.goodness:
            lines.append(f"  {g.run}: {g.summary()}")
        for g in self.validation:
            lines.append(f"  validation {g.run}: {g.summary()}")
        for key in ("structures", "lti"):
            if key in self.extra and self.extra[key].get("summary"):
                lines += [f"  {t}" for t in self.extra[key]["summary"]]
        if self.warnings:
            lines.append(f"  {len(self.warnings)} warning(s):")
            lines += [f"  {w.line()}" for w in self.warnings]
        else:
            lines.append("  no warning: the residuals are the noise and every parameter is "
                         "determined")
        return "\n".join(lines)


def _fmt(name: str, v: float, err: bool = False) -> str:
    if name in ("bias_angle", "coil_angle"):
        return f"{math.degrees(v):.4g} deg"
    return f"{v:.4g}" if err else f"{v:.6g}"


def _expand(fit: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    names = tuple(dict.fromkeys(fit))
    if not names:
        raise ValueError("--fit names no parameter; allowed: " + ", ".join(ALLOWED))
    for n in names:
        if n not in ALLOWED:
            raise ValueError(f"fit parameter {n!r} is unknown; allowed: {list(ALLOWED)}")
    return (tuple(n for n in names if n in FITTABLE), tuple(n for n in names if n in NUISANCE),
            tuple(n for n in names if n in PER_RUN))


def has_resistance(r: Run) -> bool:
    """Whether run ``r`` carries a resistance reading (at two samples at least)."""
    return r.R is not None and r.R.size >= 2


def default_fit(runs: Sequence[Run]) -> tuple[str, ...]:
    """:data:`DEFAULT_FIT`, with :data:`DEFAULT_ELECTRICAL` when a run carries a resistance
    reading (a log without electrical columns fits exactly as without them)."""
    if any(has_resistance(r) for r in runs):
        return DEFAULT_FIT + DEFAULT_ELECTRICAL
    return DEFAULT_FIT


def _check_lengths(p: Params, runs: Sequence[Run]) -> None:
    for r in runs:
        m = float(np.median(r.length))
        if not p.coil_length / LENGTH_FACTOR <= m <= p.coil_length * LENGTH_FACTOR:
            raise ValueError(f"{r.name}: median length = {m:g} m is not within a factor "
                             f"{LENGTH_FACTOR:g} of the parameter set's fabricated length "
                             f"coil_length = {p.coil_length:g} m; lengths are in metres, and "
                             "the muscle's coil_length is set with --params")


#: a time column without a unit is taken for milliseconds when its median sample spacing is
#: above the start's thermal time constant, or the run is longer than this many of them [1]
MS_DURATION = 1000.0


def check_time_unit(p: Params, runs: Sequence[Run]) -> None:
    """Refuse a time column without a unit whose sample spacing says milliseconds: a median
    spacing above the thermal time constant of ``p`` (no transient would be sampled), or a run
    longer than :data:`MS_DURATION` time constants; the error names the column and the way to
    say its unit."""
    from tcp_muscle.model import thermal

    tau = float(thermal.time_constant(p))
    for r in runs:
        if r.time_unit_given or len(r) < 2:
            continue
        dt = float(np.median(np.diff(r.time)))
        span = float(np.ptp(r.time))
        if dt > max(tau, 1.0) or span > MS_DURATION * tau:
            raise ValueError(
                f"{r.name}: column 'time' has no unit and its median sample spacing is "
                f"{dt:g} (the run {span:g} long), against a thermal time constant of "
                f"{tau:.3g} s of the start parameters: is the time in milliseconds? name the "
                "column 'time [ms]' (or 'time_ms'), or 'time [s]' if it is in seconds")


def _check_sigma(flag: str, s: float | None) -> None:
    if s is not None and not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
        shown = f"{float(s):g}" if isinstance(s, (int, float)) else repr(s)
        raise ValueError(f"{flag} = {shown} is out of range; allowed: (0, inf)")


def identify(runs: Sequence[Run], p: Params | None = None, fit: Sequence[str] | None = None,
             sigma_length: float | None = None, sigma_T: float | None = None,
             use_temperature: bool = True, sigma_R: float | None = None,
             simulator: Callable[..., Simulation] = simulate,
             max_nfev: int | None = None, covariance: str = "auto",
             tol: float = 1e-10, stride: int = 1, loss: str = "linear",
             noise_model: str = "auto", thermometer: str = "core",
             bootstrap: int = core.BOOTSTRAP_REPLICATES) -> Identification:
    """Fit ``fit`` of ``p`` (default ``presets.paper_3x3()``, also the start and the held
    values) and the named nuisance parameters to the ``runs``.

    Parameters
    ----------
    runs : sequence of Run
        One or more measured runs (:func:`.data.read_run`, :func:`.data.make_run`).
    p : Params, optional
        Start and held parameters; ``coil_length`` must be the muscle's fabricated length.
    fit : sequence of str
        Names from :data:`ALLOWED`: model parameters, nuisance parameters, ``"T0"`` and
        ``"ambient_drift"`` (one per run) (default :func:`default_fit`: :data:`DEFAULT_FIT`,
        with ``R_ref`` and ``alpha_R`` when a run carries a resistance reading).
    sigma_length : float, optional
        Standard deviation of the length measurement [m] (default: estimated).
    sigma_T : float, optional
        Standard deviation of the temperature measurement [K] (default: estimated).
    use_temperature : bool
        Fit the ``T`` columns too (when present; otherwise they are scored as a check).
    sigma_R : float, optional
        Standard deviation of the resistance reading [Ohm] (default: estimated).
    simulator : callable
        ``simulator(p, run, T0, delay=..., drift=...) -> Simulation`` (default
        :func:`.simulate.simulate`).
    max_nfev : int, optional
        Limit on model evaluations of the fit.
    covariance : {"auto", "classical", "HAC", "bootstrap"}
        See :func:`.core.fit`; ``"bootstrap"``: a moving-block bootstrap of the final fit's
        residuals (:func:`.core.block_bootstrap`, ``bootstrap`` refits).
    bootstrap : int
        Replicates of the block bootstrap (``covariance="bootstrap"``).
    tol : float
        Tolerances of the solver (:func:`.core.fit`).
    stride : int
        Fit every ``stride``-th sample only (the model still steps over every sample
        interval); the goodness of fit is scored on all samples. For screening fits.
    loss : {"linear", "huber"}
        Least squares, or Huber's robust loss (:func:`.core.fit`): gross errors (outliers)
        pull with a bounded force.
    noise_model : {"auto", "white"}
        ``"auto"``: an output whose residuals are coloured noise (an AR(p) noise model by BIC
        explains them and they do not answer the input, :attr:`.goodness.OutputFit.coloured`)
        is refitted prewhitened by that model; ``"white"``: the noise is taken as white.
    thermometer : {"core", "surface"}
        The node the ``T`` column measures: the core (the heater, which carries the
        mechanics), or the surface node of a two-node structure (a thermocouple on the
        surface, an infrared camera).

    Returns
    -------
    Identification

    Raises
    ------
    ValueError
        Unknown names, bad sigmas, data inconsistent with the start parameters.
    """
    p = presets.paper_3x3() if p is None else p
    runs = tuple(runs)
    if thermometer not in THERMOMETERS:
        raise ValueError(f"thermometer = {thermometer!r}; allowed: {list(THERMOMETERS)}")
    if thermometer == "surface" and p.thermal_nodes != "two":
        raise ValueError("a surface thermometer needs a two-node thermal structure "
                         f"(thermal_nodes = 'two', got {p.thermal_nodes!r}): fit --structure "
                         "two-linear or two-natural")
    if not runs:
        raise ValueError("no run given; pass one or more --data files")
    names, shared, per_run = _expand(default_fit(runs) if fit is None else fit)
    _check_sigma("sigma_length", sigma_length)
    _check_sigma("sigma_T", sigma_T)
    _check_sigma("sigma_R", sigma_R)
    _check_lengths(p, runs)
    check_time_unit(p, runs)
    with_T = [use_temperature and r.T is not None for r in runs]
    if "T_offset" in shared and not any(with_T):
        raise ValueError("T_offset is fitted but no run has a fitted T column")
    elec = [n for n in names if n in ELECTRICAL]
    with_R = [bool(elec) and has_resistance(r) for r in runs]
    if elec and not any(with_R):
        raise ValueError(f"{elec[0]} is fitted but no run carries a resistance reading (a "
                         "resistance column, or voltage and current)")
    sR = math.nan
    if any(has_resistance(r) for r in runs):
        sR = sigma_R if sigma_R is not None else _pooled(
            [noise_estimate(r.R) for r in runs if r.R is not None and has_resistance(r)],
            1e-9 * p.R_ref)
    sL = sigma_length if sigma_length is not None else _pooled(
        [noise_estimate(r.length) for r in runs], 1e-9 * p.coil_length)
    sT = math.nan
    if any(r.T is not None for r in runs):
        sT = sigma_T if sigma_T is not None else _pooled(
            [noise_estimate(r.T) for r in runs if r.T is not None], 1e-6)
    known = (sigma_length is not None and (sigma_T is not None or not any(with_T))
             and (sigma_R is not None or not any(with_R)))

    dt = float(np.median(np.concatenate([np.diff(r.time) for r in runs])))
    T0_start = np.array([float(r.T[0]) if r.T is not None else float(r.T_amb[0])
                         for r in runs])
    K = len(runs)
    all_names = list(names) + list(shared)
    start = [float(getattr(p, n)) for n in names] + [0.0] * len(shared)
    bnds = [bounds_for(p, n) for n in names]
    bnds += [nuisance_bounds(p, n, dt, max(float(np.ptp(r.time)) for r in runs))
             for n in shared]
    scales = [PARAMETER_SCALE.get(n, math.nan) for n in names]
    scales += [nuisance_scale(p, n, dt, 1.0) for n in shared]
    for n in per_run:
        all_names += [f"{n}[{k + 1}]" for k in range(K)]
        if n == "T0":
            start += T0_start.tolist()
            bnds += [(T_MIN, T_MAX)] * K
            scales += [math.nan] * K
        else:
            start += [0.0] * K
            bnds += [nuisance_bounds(p, n, dt, float(np.ptp(r.time))) for r in runs]
            scales += [nuisance_scale(p, n, dt, float(np.ptp(r.time))) for r in runs]
    lo, hi = (np.array(b, dtype=float) for b in zip(*bnds, strict=True))
    G, S = len(names), len(shared)

    # the last parameter set built: a Jacobian column of a run's T0, a drift or a nuisance
    # parameter leaves the model parameters (and their validation, a large share of an
    # evaluation) unchanged
    last_q: dict[tuple[float, ...], Params] = {}

    def unpack(v: np.ndarray) -> tuple[Params, np.ndarray, Bench]:
        key = tuple(float(x) for x in v[:G])
        q = last_q.get(key) if G else p
        if q is None:
            q = p.replace(**dict(zip(names, key, strict=True)))
            last_q.clear()
            last_q[key] = q
        nb = dict(zip(shared, (float(x) for x in v[G:G + S]), strict=True))
        T0s, drift = T0_start, tuple[float, ...]()
        i = G + S
        for n in per_run:
            vals = np.asarray(v[i:i + K], dtype=float)
            if n == "T0":
                T0s = vals
            else:
                drift = tuple(float(x) for x in vals)
            i += K
        return q, T0s, Bench(ambient_drift=drift, **nb)

    # a start that cannot simulate the data is an input error, not a fit problem
    for r, T0 in zip(runs, T0_start, strict=True):
        try:
            simulator(p, r, float(T0))
        except (TCPModelError, ValueError) as e:
            raise ValueError(f"{r.name}: the starting parameters cannot simulate this run "
                             f"({type(e).__name__}: {str(e).split(';')[0]}); start from a "
                             "parameter set closer to the muscle (--params)") from None

    if not (isinstance(stride, int) and stride >= 1):
        raise ValueError(f"stride = {stride!r} is out of range; allowed: integers >= 1")
    k_ = stride
    # the resistance samples on the fitted (strided) grid: which readings, at which positions
    R_pick = [strided_readings(r, k_) if wR else None for r, wR in zip(runs, with_R, strict=True)]
    penalty = [np.concatenate([np.asarray(r.length[::k_]) / sL]
                              + ([np.asarray(r.T[::k_]) / sT] if w and r.T is not None else [])
                              + ([r.R[pk[0]] / sR] if pk is not None and r.R is not None
                                 else []))
               for r, w, pk in zip(runs, with_T, R_pick, strict=True)]
    groups, i0 = [], 0
    for r, w, pk in zip(runs, with_T, R_pick, strict=True):
        n_r = len(r.time[::k_])
        for n_g in [n_r] * (2 if w else 1) + ([pk[0].size] if pk is not None else []):
            groups.append(slice(i0, i0 + n_g))
            i0 += n_g
    thermal_names = [n for n in names if n not in ELECTRICAL]

    def residual(v: np.ndarray) -> np.ndarray:
        try:
            q, T0s, b = unpack(v)
        except ValueError:
            return np.concatenate(penalty)
        return residual_at(q, T0s, b)

    # per run, the simulations of recent parameter sets: a Jacobian column of run j's T0 or
    # drift leaves the other runs' simulations unchanged
    memo: list[dict] = [{} for _ in runs]

    def residual_at(q: Params, T0s: np.ndarray, b: Bench) -> np.ndarray:
        out = []
        for k, (r, T0, w, pen) in enumerate(zip(runs, T0s, with_T, penalty, strict=True)):
            # the electrical parameters do not change the simulation: not in the key
            key = (tuple(getattr(q, n) for n in thermal_names), float(T0), b.switch_delay,
                   b.drift(k))
            s = memo[k].get(key)
            if s is None:
                try:
                    s = _run_sim(simulator, q, r, float(T0), b, k, k_, thermometer)
                except (TCPModelError, ValueError):
                    out.append(pen)        # as if the model predicted nothing: 100 % error
                    continue
                if len(memo[k]) >= 16:
                    memo[k].clear()
                memo[k][key] = s
            pk = R_pick[k]
            try:
                R_model = None if pk is None else model_resistance(q, r, s, k_)[pk[1]]
            except (TCPModelError, ValueError):
                out.append(pen)
                continue
            out.append((s.length + b.length_offset - r.length[::k_]) / sL)
            if w and r.T is not None:
                out.append((s.T + b.T_offset - r.T[::k_]) / sT)
            if R_model is not None and pk is not None and r.R is not None:
                out.append((R_model - r.R[pk[0]]) / sR)
        return np.concatenate(out)

    if covariance not in COVARIANCES:
        raise ValueError(f"covariance = {covariance!r}; allowed: {list(COVARIANCES)}")
    boot = covariance == "bootstrap"
    cov_fit = "classical" if boot else covariance
    res = core.fit(residual, all_names, start, lo, hi, sigma_known=known, advice=advice,
                   max_nfev=max_nfev, scales=scales, groups=groups, covariance=cov_fit,
                   tol=tol, loss=loss)
    final_residual: Callable[[np.ndarray], np.ndarray] = residual
    fitted = set(names) | set(shared) | set(per_run)
    labels = [(r.name, o) for r, w, wR in zip(runs, with_T, with_R, strict=True)
              for o in (("length", "T") if w else ("length",)) + (("R",) if wR else ())]

    def assess_at(res_: core.FitResult, raw: core.FitResult):
        q, T0s, bench = unpack(res_.values)
        sims = tuple(_run_sim(simulator, q, r, float(T0), bench, k, 1, thermometer)
                     for k, (r, T0) in enumerate(zip(runs, T0s, strict=True)))
        scores = nuisance_scores(raw, residual_at, q, T0s, bench, fitted, runs, with_T, sL, sT,
                                 dict(zip(labels, groups, strict=True)))
        good = tuple(score_runs(q, runs, sims, bench, sigma_length, sigma_T, with_T, fitted, p,
                                scores=scores, sigma_R=sigma_R, fitted_R=with_R))
        return q, T0s, bench, sims, good

    q, T0s, bench, sims, good = assess_at(res, res)
    notes = tuple(t for r in runs for t in r.notes)
    if noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model = {noise_model!r}; allowed: {list(NOISE_MODELS)}")
    if noise_model == "auto" and stride == 1:
        # coloured residual noise (an AR(p) noise model explains the residuals, which do not
        # answer the input): refit with each such series prewhitened by its noise model and
        # divided by its innovations' standard deviation (generalised least squares, the
        # prediction-error fit with the noise model held), so that the classical covariance
        # of the white prewhitened residuals holds
        by_label = {(g.run, g.output): g for g in good if g.fitted}
        filters = []
        for lab, g in zip(labels, groups, strict=True):
            gf = by_label.get(lab)
            if gf is not None and gf.coloured:
                r_g = res.residuals[g]
                s_a = math.sqrt(gf.innovation_ratio * float(np.mean(r_g * r_g)))
                filters.append((g, np.asarray(gf.ar), 1.0 / s_a if s_a > 0 else 1.0))
                notes += (f"{lab[0]}: {lab[1]} residuals are coloured noise, AR({len(gf.ar)}) "
                          f"with coefficients {', '.join(f'{a:.3g}' for a in gf.ar)} (long-run "
                          f"variance {gf.kappa:.3g}x the white noise's): refitted with them "
                          "prewhitened by it",)
        if filters:
            def residual_w(v: np.ndarray) -> np.ndarray:
                r_ = np.array(residual(v), dtype=float)
                for g, phi, k in filters:
                    r_[g] = prewhiten(r_[g], phi) * k
                return r_

            res_w = core.fit(residual_w, all_names, res.values, lo, hi, sigma_known=False,
                             advice=advice, max_nfev=max_nfev, scales=scales, groups=groups,
                             covariance=cov_fit, tol=tol, loss=loss)
            final_residual = residual_w
            raw = replace(res, values=res_w.values)
            q, T0s, bench, sims, good = assess_at(res_w, raw)
            res = replace(res_w, noise=res_w.noise + "; coloured series prewhitened by their "
                          "AR noise models")
    if boot:
        res = core.block_bootstrap(final_residual, res, groups, replicates=bootstrap,
                                   advice=advice, scales=scales, loss=loss)
    rmsL = np.array([math.sqrt(float(np.mean((s.length + bench.length_offset - r.length) ** 2)))
                     for s, r in zip(sims, runs, strict=True)])
    rmsT = np.array([math.sqrt(float(np.mean((s.T + bench.T_offset - r.T) ** 2)))
                     if r.T is not None else math.nan for s, r in zip(sims, runs, strict=True)])
    warns: list[FitWarning] = [m for g in good if (m := misfit_warning(g)) is not None]
    warns += [m for g in good if (m := outlier_warning(g, loss)) is not None]
    run_of = {f"{n}[{k + 1}]": r.name for n in PER_RUN for k, r in enumerate(runs)}
    for fw in res.warnings:
        rn = tuple(dict.fromkeys(run_of[x] for x in fw.parameters if x in run_of))
        warns.append(replace(fw, runs=rn) if rn and not fw.runs else fw)
    return Identification(q, res, runs, T0s, sims, float(sL), float(sT), rmsL, rmsT,
                          tuple(warns), tuple(with_T), bench, good, notes,
                          sigma_R=float(sR), fitted_R=tuple(with_R), thermometer=thermometer)


def strided_readings(r: Run, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """The resistance readings of ``r`` at every ``stride``-th sample: their indices into
    ``r.R`` and their positions on the strided sample grid."""
    at = np.asarray(r.R_at if r.R_at is not None else [], dtype=int)
    keep = np.flatnonzero(at % stride == 0)
    return keep, at[keep] // stride


def model_resistance(q: Params, r: Run, s: Simulation, stride: int = 1) -> np.ndarray:
    """The model's resistance R(T, c) [Ohm] (:func:`electrical.resistance`) at the simulated
    core temperature and contraction of ``s`` (run ``r`` at every ``stride``-th sample)."""
    T = s.T if s.T_core is None else s.T_core
    c = s.contraction
    if c is None or c.size != T.size:
        c = coil_equilibrium_batch(q, T, r.F_load[::stride]).contraction
    return np.asarray(electrical.resistance(q, T, c), dtype=float)


#: the nuisance parameters the score test proposes, with the advice of their suggestion
CANDIDATES = {
    "length_offset": "a length sensor zero error (fit length_offset)",
    "T_offset": "a thermocouple zero error (fit T_offset)",
    "switch_delay": ("power switching between samples (fit switch_delay, or log each switch "
                     "as two rows at one time stamp)"),
    "ambient_drift": "an unlogged ambient drift (fit ambient_drift, or log T_amb)",
}


def nuisance_scores(res: core.FitResult, residual_at: Callable[..., np.ndarray], q: Params,
                    T0s: np.ndarray, bench: Bench, fitted: set[str], runs: Sequence[Run],
                    with_T: Sequence[bool], sL: float, sT: float,
                    groups: dict[tuple[str, str], slice]) -> dict[tuple[str, str],
                                                                  dict[str, float]]:
    """Per (run, output), the share of its residual sum of squares that adding each unfitted
    nuisance parameter would remove (the score test of :mod:`.goodness`), from its
    sensitivity (analytic for the offsets, a finite difference for the delay and the drifts)
    projected orthogonally to the fitted parameters' columns of ``J``."""
    r0, J = res.residuals, res.jacobian
    N = r0.size
    cols: dict[str, np.ndarray] = {}
    if "length_offset" not in fitted:
        c = np.zeros(N)
        for (_, o), g in groups.items():
            if o == "length":
                c[g] = 1.0 / sL
        cols["length_offset"] = c[:, None]
    if "T_offset" not in fitted and any(with_T):
        c = np.zeros(N)
        for (_, o), g in groups.items():
            if o == "T":
                c[g] = 1.0 / sT
        cols["T_offset"] = c[:, None]
    dt = float(np.median(np.concatenate([np.diff(r.time) for r in runs])))
    try:
        if "switch_delay" not in fitted:
            d = 0.05 * dt
            cols["switch_delay"] = ((residual_at(q, T0s, replace(bench, switch_delay=d))
                                     - r0) / d)[:, None]
        if "ambient_drift" not in fitted:
            m = []
            for k, r in enumerate(runs):
                d = 1e-3 / float(np.ptp(r.time))
                drift = [0.0] * len(runs)
                drift[k] = d
                m.append((residual_at(q, T0s, replace(bench, ambient_drift=tuple(drift)))
                          - r0) / d)
            cols["ambient_drift"] = np.column_stack(m)
    except (TCPModelError, ValueError):
        pass
    live = np.all(np.isfinite(J), axis=0) & (np.linalg.norm(J, axis=0) > 0)
    Q = np.linalg.qr(J[:, live])[0] if np.any(live) else np.zeros((N, 0))
    out: dict[tuple[str, str], dict[str, float]] = {key: {} for key in groups}
    for name, Jc in cols.items():
        Pc = Jc - Q @ (Q.T @ Jc)
        for key, g in groups.items():
            A, rg = Pc[g], r0[g]
            ss = float(rg @ rg)
            if ss <= 0 or not np.any(A):
                continue
            b = A.T @ rg
            red = float(b @ np.linalg.lstsq(A.T @ A, b, rcond=None)[0])
            out[key][CANDIDATES[name]] = min(max(red / ss, 0.0), 1.0)
    return out


def _run_sim(simulator, q: Params, r: Run, T0: float, b: Bench, k: int,
             stride: int = 1, thermometer: str = "core") -> Simulation:
    kw: dict = {} if stride == 1 else dict(stride=stride)
    if b.switch_delay == 0.0 and b.drift(k) == 0.0:
        s = simulator(q, r, T0, **kw)
    else:
        s = simulator(q, r, T0, delay=b.switch_delay, drift=b.drift(k), **kw)
    if thermometer == "surface":
        # the thermometer reads the surface node: ``T`` is what it sees, the core (the
        # heater, the mechanics) stays in ``T_core``
        if s.T_surface is None:
            raise ValueError("a surface thermometer needs a two-node thermal structure "
                             "(thermal_nodes = 'two')")
        s = replace(s, T=s.T_surface, T_surface=s.T, T_core=s.T)
    return s


def _noise(given: float | None, y: np.ndarray, floor: float) -> float:
    return given if given is not None else max(noise_estimate(y), floor)


def signatures(r: Run, s: Simulation, output: str, fitted: set[str],
               p: Params) -> dict[str, np.ndarray]:
    """Mechanisms the one-node linear model lacks, each with the residual shape it would
    leave in ``output`` of run ``r`` under the fitted model ``s`` (see
    :func:`.goodness.suggestions`): heat loss rising with temperature (the squared temperature
    rise) and a second thermal node (the heating rate). The nuisance parameters are proposed
    by the score test instead (:func:`nuisance_scores`)."""
    out: dict[str, np.ndarray] = {}
    rise = s.T - r.T_amb
    out["heat loss rising with temperature (a natural-convection and radiation heat-loss "
        "model)"] = rise**2
    out["a second thermal node (a core and a surface temperature)"] = np.gradient(s.T, r.time)
    return out


def score_runs(q: Params, runs: Sequence[Run], sims: Sequence[Simulation], bench: Bench,
               sigma_length: float | None, sigma_T: float | None, fitted_T: Sequence[bool],
               fitted: set[str], p: Params, validation: bool = False,
               scores: dict | None = None, sigma_R: float | None = None,
               fitted_R: Sequence[bool] | None = None) -> list[OutputFit]:
    """:func:`.goodness.assess` of every output of every run (length, ``T`` and the resistance
    ``R`` when the run has them), with the misfit candidates of :func:`signatures` and the
    score tests ``scores[(run, output)]`` (:func:`nuisance_scores`)."""
    scores = scores or {}
    out = []
    fR = list(fitted_R) if fitted_R is not None else [False] * len(runs)
    for r, s, wT, wR in zip(runs, sims, fitted_T, fR, strict=True):
        sL = _noise(sigma_length, r.length, 1e-9 * p.coil_length)
        out.append(assess(r.name, "length", r.length, s.length + bench.length_offset, sL,
                          r.P_heat, fitted=not validation,
                          signatures=signatures(r, s, "length", fitted, p),
                          scores=scores.get((r.name, "length"))))
        if r.T is not None:
            sT = _noise(sigma_T, r.T, 1e-6)
            out.append(assess(r.name, "T", r.T, s.T + bench.T_offset, sT, r.P_heat,
                              fitted=bool(wT) and not validation,
                              signatures=signatures(r, s, "T", fitted, p),
                              scores=scores.get((r.name, "T"))))
        if has_resistance(r) and r.R is not None and r.R_at is not None:
            try:
                Rm = model_resistance(q, r, s)[r.R_at]
            except (TCPModelError, ValueError):
                continue             # a resistance that is not positive: no score
            sR = _noise(sigma_R, r.R, 1e-9 * q.R_ref)
            sig = {}
            if "R_contraction" not in fitted and s.contraction is not None:
                sig["a resistance term in the contraction (fit R_contraction)"] = (
                    s.contraction[r.R_at])
            out.append(assess(r.name, "R", r.R, Rm, sR, r.P_heat[r.R_at],
                              fitted=bool(wR) and not validation, signatures=sig,
                              scores=scores.get((r.name, "R"))))
    return out


def validate(ident: Identification, runs: Sequence[Run],
             sigma_length: float | None = None, sigma_T: float | None = None,
             sigma_R: float | None = None,
             simulator: Callable[..., Simulation] = simulate) -> Identification:
    """Score the fitted model on held-out ``runs`` (not fitted): each starts at its first
    ``T`` sample less the fitted ``T_offset`` (else at its first ambient temperature), with
    the fitted sensor offsets and switching delay and no ambient drift. Adds the scores to
    ``validation`` and a ``validation`` warning for every output the model does not predict
    within the noise; a run the fitted model cannot simulate gets a ``validation`` warning
    saying why and is not scored (the fit stands)."""
    runs = tuple(runs)
    _check_lengths(ident.params, runs)
    b = replace(ident.bench, ambient_drift=())
    sims, kept, failed = [], [], []
    for r in runs:
        T0 = float(r.T[0]) - b.T_offset if r.T is not None else float(r.T_amb[0])
        try:
            sims.append(_run_sim(simulator, ident.params, r, T0, b, 0, 1, ident.thermometer))
            kept.append(r)
        except (TCPModelError, ValueError) as e:
            # a later stage keeps the fit: the run is not scored, a warning says why
            failed.append(FitWarning("validation", (), (r.name,), (
                f"{r.name}: the fitted model cannot simulate this held-out run "
                f"({type(e).__name__}: {' '.join(str(e).split(';')[0].split())}); not "
                "scored")))
    runs = tuple(kept)
    good = score_runs(ident.params, runs, sims, b, sigma_length, sigma_T,
                      [False] * len(runs), set(ident.fit.names), ident.params, validation=True,
                      sigma_R=sigma_R)
    out = []
    for g in good:
        if g.misfit and g.output in ("length", "T"):
            k = next(i for i, r in enumerate(runs) if r.name == g.run)
            T_k = runs[k].T
            T0 = float(T_k[0]) - b.T_offset if T_k is not None else float(runs[k].T_amb[0])
            g = replace(g, suggestions=validation_causes(ident, runs[k], sims[k], b, T0,
                                                         g.output, g.sigma, simulator))
        out.append(g)
    good = out
    warns = failed + [m for g in good if (m := misfit_warning(g, kind="validation"))
                      is not None]
    notes = tuple(t for r in runs for t in r.notes)
    return replace(ident, validation=ident.validation + tuple(good),
                   warnings=ident.warnings + tuple(warns), notes=ident.notes + notes)


def validation_causes(ident: Identification, r: Run, s: Simulation, b: Bench, T0: float,
                      output: str, sigma: float,
                      simulator: Callable[..., Simulation] = simulate) -> tuple[str, ...]:
    """What could make the held-out run ``r`` differ from the fitted model's prediction ``s``
    in ``output``, best first: each candidate's direction (a sensor zero error: a constant;
    an ambient drift, a switching delay and every fitted model parameter moved: the
    sensitivity of the simulated output, by finite differences; heat loss rising with the
    temperature and a second node: their signatures with a constant) is fitted to the
    residual by least squares, and candidates are ranked by the RMS they leave, in units of
    the noise ``sigma``. When even the best leaves more than
    :data:`.goodness.MISFIT_RMS_RATIO` times the noise, the answer is that none of them
    explains it (naming the best), never a wrong cause."""
    from .goodness import MISFIT_RMS_RATIO

    q = ident.params
    y = r.length if output == "length" else r.T
    assert y is not None
    off = b.length_offset if output == "length" else b.T_offset

    def out_of(sim: Simulation) -> np.ndarray:
        return (sim.length if output == "length" else sim.T) + off

    e = y - out_of(s)
    dirs: dict[str, tuple[np.ndarray, bool]] = {}
    if output == "length":
        dirs["a length sensor zero error (length_offset)"] = (np.ones_like(e), False)
    dt = float(np.median(np.diff(r.time)))
    # (parameters, bench, start temperature, constant added to T): a thermocouple zero error
    # also moves the start, taken from the first T sample less the offset
    h_T = 0.01
    trials: dict[str, tuple[Params, Bench, float, float]] = {
        "a thermocouple zero error (T_offset)": (q, b, T0 - h_T, h_T),
        "an unlogged ambient drift (ambient_drift)":
            (q, replace(b, ambient_drift=(1e-3 / max(float(np.ptp(r.time)), dt),)), T0, 0.0),
        "a switching delay (switch_delay)": (q, replace(b, switch_delay=0.05 * dt), T0, 0.0)}
    if r.T is None:
        trials.pop("a thermocouple zero error (T_offset)")
    for n in ident.fit.names:
        if n in FITTABLE and n not in ELECTRICAL:
            v = float(getattr(q, n))
            h = 1e-4 * (abs(v) if v != 0 else 1.0)
            try:
                trials[f"{n} differs on this run"] = (q.replace(**{n: v + h}), b, T0, 0.0)
            except (TCPModelError, ValueError):
                continue
    for text, (qq, bb, T0_, add) in trials.items():
        try:
            x = out_of(_run_sim(simulator, qq, r, T0_, bb, 0, 1, ident.thermometer)) - out_of(s)
        except (TCPModelError, ValueError):
            continue
        if output == "T":
            x = x + add
        if np.any(x != 0):
            dirs[text] = (x, False)
    for text, x in signatures(r, s, output, set(ident.fit.names), q).items():
        dirs[text] = (x, True)
    ranked = []
    for text, (x, with_const) in dirs.items():
        A = np.column_stack([np.ones_like(x), x]) if with_const and np.ptp(x) > 0 else x[:, None]
        coef, *_ = np.linalg.lstsq(A, e, rcond=None)
        left = e - A @ coef
        ranked.append((math.sqrt(float(np.mean(left * left))) / sigma, text))
    ranked.sort()
    if not ranked:
        return ()
    shown = [f"{t} (leaves {v:.3g}x the noise)" for v, t in ranked[:3]
             if v <= MISFIT_RMS_RATIO]
    if ranked[0][0] > MISFIT_RMS_RATIO:
        return (f"none of the candidates explains it (the best, {ranked[0][1]}, leaves "
                f"{ranked[0][0]:.3g}x the noise)",)
    return tuple(shown)


def _pooled(estimates: list[float], floor: float) -> float:
    e = np.asarray(estimates, dtype=float)
    s = math.sqrt(float(np.mean(e * e))) if e.size else 0.0
    return s if s > floor else floor


def write_params(path: str | Path, ident: Identification) -> Path:
    """Write the fitted parameter set, loadable by ``--params`` (``Params.from_json`` reads
    the ``params`` entry), with the fit's summary and warnings beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = dict(params=ident.params.to_dict(), identification=ident.as_dict())
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path
