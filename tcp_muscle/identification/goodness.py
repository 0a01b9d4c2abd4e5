"""Goodness of fit of one output of one run, and the misfit warning it implies.

For residuals ``e = measured - model`` of one output (length or temperature) of one run, with
the measurement noise ``sigma`` (given, or estimated from the data's second differences, so
independently of the model):

* NRMSE fit ``100 (1 - ||e|| / ||y - mean(y)||)`` [%] (as MATLAB's ``compare`` gives it);
* the RMS ratio ``rms(e) / sigma`` and the reduced chi-square ``sum((e / sigma)^2) / n``;
* the residual autocorrelation up to :data:`MAX_LAG` lags (``statsmodels.tsa.stattools.acf``)
  with its 99 % band ``2.576 / sqrt(n)`` for white noise, and the Ljung-Box whiteness test
  (:func:`tcp_muscle.identification.core.whiteness_p`);
* the cross-correlation of the residuals with the power changes ``dP`` at lags 0 ..
  :data:`MAX_LAG` (residual after the change; ``statsmodels.tsa.stattools.ccf``), with the same
  band: a residual that answers the input is model error, not noise.

A **misfit** (:func:`misfit_warning`): the RMS is above :data:`MISFIT_RMS_RATIO` times the
noise and the residuals are not white (Ljung-Box p < ``core.WHITENESS_P``), or the RMS is
above :data:`GROSS_RMS_RATIO` times the noise. The warning names the run, the output and the
figures, and lists what could be missing, ordered by the share of the residual sum of squares
each candidate would remove: for a nuisance parameter that is not fitted, the score
(Lagrange-multiplier) test of adding it, ``r^T Pc (Pc^T Pc)^-1 Pc^T r`` with ``Pc`` its
sensitivity projected orthogonally to the fitted parameters' (computed by the caller); for a
mechanism the model lacks, the share a signature of it explains (:func:`suggestions`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .core import WHITENESS_P, FitWarning, lag1_autocorrelation, num, whiteness_p

#: lags of the residual autocorrelation and cross-correlation reported [samples]
MAX_LAG = 20
#: z of the two-sided 99 % band of a white-noise correlation estimate [1]
BAND_Z = 2.576
#: RMS / noise above which non-white residuals are a misfit [1]
MISFIT_RMS_RATIO = 1.5
#: RMS / noise above which residuals are a misfit whatever their whiteness [1]
GROSS_RMS_RATIO = 3.0
#: share of the residual variance a candidate's signature must explain to be suggested [1]
SUGGEST_R2 = 0.2

UNITS = {"length": "m", "T": "K", "R": "Ohm"}


@dataclass(frozen=True)
class OutputFit:
    """Goodness of fit of one output of one run (module docstring); SI units.

    Attributes
    ----------
    run, output : str
        The run's name and ``"length"`` or ``"T"``.
    fitted : bool
        Whether this output entered the fit (else it is a check of the model).
    n : int
        Samples.
    sigma : float
        Measurement noise used [m] or [K].
    rms, mean : float
        RMS and mean of the residuals [m] or [K].
    rms_ratio, chi2_reduced, nrmse_fit : float
        ``rms / sigma`` [1], reduced chi-square [1], NRMSE fit [%].
    lag1, acf_band, ljung_box_p : float
        Lag-1 residual autocorrelation, its 99 % white-noise band, Ljung-Box p-value [1].
    acf : tuple of float
        Autocorrelation at lags 0 .. MAX_LAG [1].
    ccf_power, ccf_lag : float, int
        Largest |cross-correlation| of the residuals with the power changes and its lag
        (``nan``, -1 when the power never changes).
    suggestions : tuple of str
        What could be missing (empty unless a misfit).
    """

    run: str
    output: str
    fitted: bool
    n: int
    sigma: float
    rms: float
    mean: float
    rms_ratio: float
    chi2_reduced: float
    nrmse_fit: float
    lag1: float
    acf_band: float
    ljung_box_p: float
    acf: tuple[float, ...] = field(default=())
    ccf_power: float = math.nan
    ccf_lag: int = -1
    suggestions: tuple[str, ...] = ()

    @property
    def white(self) -> bool:
        """The residuals pass the Ljung-Box test."""
        return self.ljung_box_p >= WHITENESS_P

    @property
    def misfit(self) -> bool:
        """The residuals are not explained by the noise (module docstring)."""
        return (self.rms_ratio > GROSS_RMS_RATIO
                or (self.rms_ratio > MISFIT_RMS_RATIO and not self.white))

    def as_dict(self) -> dict:
        """JSON-ready (``None`` for undefined numbers)."""
        def f(x):
            return float(x) if math.isfinite(x) else None
        return dict(run=self.run, output=self.output, unit=UNITS[self.output],
                    fitted=self.fitted, n=self.n, sigma=f(self.sigma), rms=f(self.rms),
                    mean=f(self.mean), rms_ratio=f(self.rms_ratio),
                    chi2_reduced=f(self.chi2_reduced), nrmse_fit=f(self.nrmse_fit),
                    lag1=f(self.lag1), acf_band=f(self.acf_band),
                    ljung_box_p=f(self.ljung_box_p), white=self.white, misfit=self.misfit,
                    acf=[f(x) for x in self.acf], ccf_power=f(self.ccf_power),
                    ccf_lag=self.ccf_lag, suggestions=list(self.suggestions))

    def summary(self) -> str:
        """One line: the figures of this output."""
        u = UNITS[self.output]
        ccf = ("" if not math.isfinite(self.ccf_power) else
               f", max |ccf with dP| {self.ccf_power:.2f} at lag {self.ccf_lag}")
        return (f"{self.output} fit {self.nrmse_fit:.2f} %, RMS {num(self.rms, 3)} {u} = "
                f"{self.rms_ratio:.3g}x the noise {num(self.sigma, 3)} {u}, chi2_red "
                f"{self.chi2_reduced:.3g}, lag-1 autocorrelation {self.lag1:.3f} (band "
                f"+-{self.acf_band:.3f}), Ljung-Box p {num(self.ljung_box_p, 2)}{ccf}"
                + ("" if self.fitted else " (not fitted: a check)"))


def assess(run: str, output: str, y: np.ndarray, y_model: np.ndarray, sigma: float,
           P_heat: np.ndarray, fitted: bool = True,
           signatures: dict[str, np.ndarray] | None = None,
           scores: dict[str, float] | None = None) -> OutputFit:
    """The goodness of fit of ``y_model`` against ``y`` (module docstring).

    Parameters
    ----------
    run, output : str
        Names for the messages (``output`` is ``"length"``, ``"T"`` or ``"R"``).
    y, y_model : numpy.ndarray
        Measured and model output at the samples (n) [m], [K] or [Ohm].
    sigma : float
        Measurement noise [m] or [K], > 0.
    P_heat : numpy.ndarray
        Power at the samples (n) [W], for the cross-correlation.
    fitted : bool
        Whether the output was fitted.
    signatures : dict, optional
        Candidate explanation -> signal (n); see :func:`suggestions`.
    scores : dict, optional
        Candidate explanation -> share of this output's residual sum of squares it removes
        (score test) [1].
    """
    from statsmodels.tsa.stattools import acf, ccf

    y = np.asarray(y, dtype=float)
    e = y - np.asarray(y_model, dtype=float)
    n = e.size
    rms = math.sqrt(float(np.mean(e * e)))
    spread = float(np.linalg.norm(y - y.mean()))
    nrmse = 100.0 * (1.0 - float(np.linalg.norm(e)) / spread) if spread > 0 else math.nan
    band = BAND_Z / math.sqrt(n)
    K = min(MAX_LAG, n - 2)
    a = acf(e, nlags=K, fft=True) if np.ptp(e) > 0 else np.r_[1.0, np.zeros(K)]
    dP = np.diff(np.asarray(P_heat, dtype=float), prepend=float(P_heat[0]))
    c_max, c_lag = math.nan, -1
    if np.ptp(dP) > 0 and np.ptp(e) > 0:
        c = np.abs(ccf(e, dP, adjusted=False, fft=True)[:K + 1])
        c_lag = int(np.argmax(c))
        c_max = float(c[c_lag])
    of = OutputFit(run, output, fitted, n, float(sigma), rms, float(e.mean()), rms / sigma,
                   float(np.mean((e / sigma) ** 2)), nrmse, lag1_autocorrelation(e), band,
                   whiteness_p(e), tuple(float(x) for x in a), c_max, c_lag)
    if of.misfit and (signatures or scores):
        of = OutputFit(**{**of.__dict__,
                          "suggestions": suggestions(e, signatures or {}, scores)})
    return of


def suggestions(e: np.ndarray, signatures: dict[str, np.ndarray],
                scores: dict[str, float] | None = None) -> tuple[str, ...]:
    """Candidate explanations of the residuals ``e``, best first, each with its share of the
    residual sum of squares: ``scores`` as given, ``signatures`` by the share the signal (with
    a constant) explains; those of at least :data:`SUGGEST_R2`, or all when none is."""
    e = np.asarray(e, dtype=float)
    ss = float(e @ e)
    scored = [(float(v), t) for t, v in (scores or {}).items()]
    for text, x in signatures.items():
        x = np.asarray(x, dtype=float)
        A = np.column_stack([np.ones_like(x), x]) if np.ptp(x) > 0 else np.ones((e.size, 1))
        coef, *_ = np.linalg.lstsq(A, e, rcond=None)
        r = e - A @ coef
        scored.append((1.0 - float(r @ r) / ss if ss > 0 else 0.0, text))
    scored.sort(key=lambda s: -s[0])
    good = [f"{t} (removes {100 * r2:.0f} % of the residual)" for r2, t in scored
            if r2 >= SUGGEST_R2]
    return tuple(good) if good else tuple(t for _, t in scored)


def misfit_warning(of: OutputFit, kind: str = "misfit") -> FitWarning | None:
    """The misfit (or, ``kind="validation"``, the failed validation) warning of ``of``, or
    ``None`` when its residuals are explained by the noise."""
    if not of.misfit:
        return None
    what = ("the model does not explain these data" if kind == "misfit" else
            "the fitted model does not predict this held-out run")
    lead = (f"{of.run}: {of.output} residual RMS {of.rms_ratio:.3g}x the noise "
            f"({num(of.rms, 3)} {UNITS[of.output]}), lag-1 autocorrelation {of.lag1:.3f}"
            f" (white noise: within +-{of.acf_band:.3f}), fit {of.nrmse_fit:.2f} %")
    if not of.fitted and kind == "misfit":
        lead += " (this output was not fitted)"
    tail = "; see the residual plot"
    if of.suggestions:
        tail += "; could be missing: " + "; ".join(of.suggestions)
    return FitWarning(kind, (), (of.run,), f"{lead}: {what}{tail}")
