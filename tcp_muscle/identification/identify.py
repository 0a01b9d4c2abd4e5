"""Identification of a muscle from measured time series (one or more runs).

The model is the FMU's own (:mod:`.simulate`: exact zero-order-hold step of the library's
thermal ODE, then the coil equilibrium at every sample). The fit (:mod:`.core`) is bounded
nonlinear least squares on the length, and on the temperature when a run has a ``T`` column,
each divided by its measurement standard deviation:

``r = [(L_model - L) / sigma_L, (T_model - T) / sigma_T]`` over all runs and samples.

``sigma_L`` [m] and ``sigma_T`` [K] are given, or estimated from the data's second differences
(:func:`.data.noise_estimate`, pooled over the runs); with estimated sigmas the covariance is
scaled by the residuals' reduced chi-square. Fitted: the parameters named in ``fit`` (from
:data:`.parameters.FITTABLE`) and, with the name ``"T0"``, each run's initial temperature
``T0[k]`` [K] (k = 1, 2, ... in the order of the runs).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tcp_muscle.model import Params, TCPModelError, presets
from tcp_muscle.model.coil import T_MAX, T_MIN

from . import core
from .data import Run, excitation_warnings, noise_estimate
from .parameters import FITTABLE, advice, bounds_for
from .simulate import Simulation, simulate

DEFAULT_FIT = ("h_conv", "specific_heat", "coil_radius", "thermal_torsion_efficiency", "T0")
#: a measured length further than this factor from the fabricated length is refused
LENGTH_FACTOR = 2.0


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
        The fitted model at every run's samples.
    sigma_length, sigma_T : float
        Measurement standard deviations used as weights [m], [K] (``sigma_T`` is ``nan`` when
        no run has a temperature column).
    rms_length, rms_T : numpy.ndarray
        RMS of the fitted minus measured length [m] and temperature [K] per run (``nan`` for a
        run without ``T``).
    fitted_T : tuple of bool
        Whether each run's ``T`` column was fitted (else its RMS is a check on the model).
    warnings : tuple of str
        What the data could not identify: the data's excitation and the fit's warnings.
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
    warnings: tuple[str, ...]
    fitted_T: tuple[bool, ...] = ()

    def as_dict(self) -> dict:
        """JSON-ready summary (without the time series)."""
        f = self.fit.as_dict()
        return dict(fit=f, runs=[r.name for r in self.runs], T0=self.T0.tolist(),
                    sigma_length=self.sigma_length,
                    sigma_T=None if math.isnan(self.sigma_T) else self.sigma_T,
                    rms_length=self.rms_length.tolist(),
                    rms_T=[None if math.isnan(x) else float(x) for x in self.rms_T],
                    warnings=list(self.warnings))

    def text(self) -> str:
        """The fit as printed by ``tcp-muscle identify``."""
        f = self.fit
        n = sum(len(r) for r in self.runs)
        lines = [f"identification of {len(f.names)} parameter(s) from {len(self.runs)} run(s), "
                 f"{n} samples: {'converged' if f.success else 'NOT converged'} "
                 f"({f.nfev} evaluations); {f.noise}"]
        for name, v, s, v0 in zip(f.names, f.values, f.sigma, f.start, strict=True):
            lines.append(f"  {name:28s} = {_fmt(name, v)} +- {_fmt(name, s, True)} "
                         f"(start {_fmt(name, v0)})")
        fitted = self.fitted_T or (True,) * len(self.runs)
        for r, rl, rt, ft in zip(self.runs, self.rms_length, self.rms_T, fitted, strict=True):
            t = "" if math.isnan(rt) else f", T {rt:.3g} K" + ("" if ft else " (not fitted)")
            lines.append(f"  RMS {r.name}: length {rl:.3g} m{t}")
        if self.warnings:
            lines.append(f"  {len(self.warnings)} warning(s):")
            lines += [f"  WARNING: {w}" for w in self.warnings]
        else:
            lines.append("  no identifiability warning")
        return "\n".join(lines)


def _fmt(name: str, v: float, err: bool = False) -> str:
    if name in ("bias_angle", "coil_angle"):
        return f"{math.degrees(v):.4g} deg"
    return f"{v:.4g}" if err else f"{v:.6g}"


def _expand(fit: Sequence[str]) -> tuple[tuple[str, ...], bool]:
    names = tuple(dict.fromkeys(fit))
    if not names:
        raise ValueError("--fit names no parameter; allowed: " + ", ".join(FITTABLE + ("T0",)))
    for n in names:
        if n not in FITTABLE and n != "T0":
            raise ValueError(f"fit parameter {n!r} is unknown; allowed: "
                             f"{list(FITTABLE + ('T0',))}")
    globals_ = tuple(n for n in names if n != "T0")
    return globals_, "T0" in names


def _check_lengths(p: Params, runs: Sequence[Run]) -> None:
    for r in runs:
        m = float(np.median(r.length))
        if not p.coil_length / LENGTH_FACTOR <= m <= p.coil_length * LENGTH_FACTOR:
            raise ValueError(f"{r.name}: median length = {m:g} m is not within a factor "
                             f"{LENGTH_FACTOR:g} of the parameter set's fabricated length "
                             f"coil_length = {p.coil_length:g} m; lengths are in metres, and "
                             "the muscle's coil_length is set with --params")


def identify(runs: Sequence[Run], p: Params | None = None, fit: Sequence[str] = DEFAULT_FIT,
             sigma_length: float | None = None, sigma_T: float | None = None,
             use_temperature: bool = True,
             simulator: Callable[[Params, Run, float], Simulation] = simulate,
             max_nfev: int | None = None) -> Identification:
    """Fit ``fit`` of ``p`` (default ``presets.paper_3x3()``, also the start and the held
    values) to the ``runs``.

    Parameters
    ----------
    runs : sequence of Run
        One or more measured runs (:func:`.data.read_run`, :func:`.data.make_run`).
    p : Params, optional
        Start and held parameters; ``coil_length`` must be the muscle's fabricated length.
    fit : sequence of str
        Names from :data:`.parameters.FITTABLE`, and ``"T0"`` for the runs' initial
        temperatures (default :data:`DEFAULT_FIT`).
    sigma_length : float, optional
        Standard deviation of the length measurement [m] (default: estimated).
    sigma_T : float, optional
        Standard deviation of the temperature measurement [K] (default: estimated).
    use_temperature : bool
        Fit the ``T`` columns too (when present).
    simulator : callable
        ``simulator(p, run, T0) -> Simulation`` (default :func:`.simulate.simulate`).
    max_nfev : int, optional
        Limit on model evaluations of the fit.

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
    if not runs:
        raise ValueError("no run given; pass one or more --data files")
    names, fit_T0 = _expand(fit)
    for flag, s in (("sigma_length", sigma_length), ("sigma_T", sigma_T)):
        if s is not None and not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
            raise ValueError(f"{flag} = {s!r} is out of range; allowed: (0, inf)")
    _check_lengths(p, runs)
    with_T = [use_temperature and r.T is not None for r in runs]
    sL = sigma_length if sigma_length is not None else _pooled(
        [noise_estimate(r.length) for r in runs], 1e-9 * p.coil_length)
    sT = math.nan
    if any(with_T):
        sT = sigma_T if sigma_T is not None else _pooled(
            [noise_estimate(r.T) for r, w in zip(runs, with_T, strict=True) if w], 1e-6)
    known = sigma_length is not None and (sigma_T is not None or not any(with_T))

    T0_start = np.array([float(r.T[0]) if r.T is not None else float(r.T_amb[0])
                         for r in runs])
    all_names = names + (tuple(f"T0[{k + 1}]" for k in range(len(runs))) if fit_T0 else ())
    start = [float(getattr(p, n)) for n in names] + (T0_start.tolist() if fit_T0 else [])
    bnds = [bounds_for(p, n) for n in names] + ([(T_MIN, T_MAX)] * len(runs) if fit_T0 else [])
    lo, hi = (np.array(b, dtype=float) for b in zip(*bnds, strict=True))
    G = len(names)

    def unpack(v: np.ndarray) -> tuple[Params, np.ndarray]:
        q = p.replace(**{n: float(x) for n, x in zip(names, v[:G], strict=True)}) if G else p
        return q, (np.asarray(v[G:], dtype=float) if fit_T0 else T0_start)

    # a start that cannot simulate the data is an input error, not a fit problem
    for r, T0 in zip(runs, T0_start, strict=True):
        try:
            simulator(p, r, float(T0))
        except (TCPModelError, ValueError) as e:
            raise ValueError(f"{r.name}: the starting parameters cannot simulate this run "
                             f"({type(e).__name__}: {str(e).split(';')[0]}); start from a "
                             "parameter set closer to the muscle (--params)") from None

    penalty = [np.concatenate([r.length / sL] + ([r.T / sT] if w else []))
               for r, w in zip(runs, with_T, strict=True)]

    def residual(v: np.ndarray) -> np.ndarray:
        try:
            q, T0s = unpack(v)
        except ValueError:
            return np.concatenate(penalty)
        out = []
        for r, T0, w, pen in zip(runs, T0s, with_T, penalty, strict=True):
            try:
                s = simulator(q, r, float(T0))
            except (TCPModelError, ValueError):
                out.append(pen)        # as if the model predicted nothing: 100 % error
                continue
            out.append((s.length - r.length) / sL)
            if w:
                out.append((s.T - r.T) / sT)
        return np.concatenate(out)

    res = core.fit(residual, all_names, start, lo, hi, sigma_known=known, advice=advice,
                   max_nfev=max_nfev)
    q, T0s = unpack(res.values)
    sims = tuple(simulator(q, r, float(T0)) for r, T0 in zip(runs, T0s, strict=True))
    rmsL = np.array([math.sqrt(float(np.mean((s.length - r.length) ** 2)))
                     for s, r in zip(sims, runs, strict=True)])
    rmsT = np.array([math.sqrt(float(np.mean((s.T - r.T) ** 2))) if r.T is not None
                     else math.nan for s, r in zip(sims, runs, strict=True)])
    warns = tuple(excitation_warnings(list(runs)) + list(res.warnings))
    return Identification(q, res, runs, T0s, sims, float(sL), float(sT), rmsL, rmsT, warns,
                          tuple(with_T))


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
