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

* the AR(p) noise model of the residuals (:func:`noise_model`), the cross-correlation of the
  residuals with the power changes both prewhitened by it (:func:`input_correlation`, a
  family-wise band), and the count of gross errors (:data:`OUTLIER_Z`; clipped for the tests).

The residuals are **coloured noise** (:attr:`OutputFit.coloured`) when the noise model
whitens them, is fast against the run, and neither the input, a constant, a ramp nor a
candidate signature stands out of it. A **misfit** (:func:`misfit_warning`): residuals that
are not white and answer the input, at an RMS above :data:`INPUT_RMS_RATIO` of the noise;
otherwise, unless they are coloured
noise, the RMS is above :data:`MISFIT_RMS_RATIO` times the noise and the residuals are not
white (Ljung-Box p < ``core.WHITENESS_P``), or the RMS is above :data:`GROSS_RMS_RATIO` times
the noise. The warning names the run, the output and the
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
#: RMS / noise above which non-white residuals that answer the input are a misfit (far below
#: the noise they are rounding, or the noise estimate of noise-free data) [1]
INPUT_RMS_RATIO = 0.5
#: RMS / noise above which residuals are a misfit whatever their whiteness [1]
GROSS_RMS_RATIO = 3.0
#: share of the residual variance a candidate's signature must explain to be suggested [1]
SUGGEST_R2 = 0.2

#: highest order of the autoregressive noise model (:func:`noise_model`) [1]
AR_MAX = 5
#: a noise model whose long-run variance ratio (spectral density at zero over the variance,
#: ``(1 + rho) / (1 - rho)`` for AR(1)) exceeds the samples over this number is no noise
#: model: so slow a "noise" is a missing mechanism (a drift, an offset) [1]
KAPPA_SAMPLES = 10.0
#: Ljung-Box p-value above which the noise model's innovations count as white (lower than
#: the residuals' level: the noise model was fitted to these very residuals) [1]
INNOVATION_P = 1e-3
#: family-wise level of the residual-input cross-correlation test over its lags [1]
CCF_LEVEL = 0.01
#: a residual mean, or a misfit signature's regression coefficient (a ramp, the candidates of
#: :func:`suggestions`), further than this many of its standard errors under the noise model
#: from zero is a missing mechanism, not noise [1]
MEAN_Z = 4.0

#: a residual further than this many robust standard deviations (1.4826 x the median
#: absolute deviation, at least the measurement noise) from the residuals' median is a gross
#: error: about 1e-15 of Gaussian
#: samples are, and a noise whose level varies twofold over a run (a resistance read as
#: V / I at a changing current) reaches about 6 [1]
OUTLIER_Z = 8.0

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
    outliers : int
        Residuals further than :data:`OUTLIER_Z` robust standard deviations from their median
        (gross errors; :func:`outlier_warning`).
    outlier_max : float
        The largest ``|e - median(e)|`` in robust standard deviations [1].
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
    outliers: int = 0
    outlier_max: float = 0.0
    rms_inlier_ratio: float = math.nan
    ar: tuple[float, ...] = ()
    innovation_ratio: float = 1.0
    kappa: float = 1.0
    innovation_p: float = 1.0
    ccf_input: float = math.nan
    ccf_input_lag: int = -1
    ccf_band: float = math.nan
    mean_z: float = 0.0
    signature_z: float = 0.0

    @property
    def white(self) -> bool:
        """The residuals pass the Ljung-Box test."""
        return self.ljung_box_p >= WHITENESS_P

    @property
    def input_correlated(self) -> bool:
        """The prewhitened residuals correlate with the prewhitened power at some lag
        (beyond the family-wise band): the residual answers the input, a model error."""
        return math.isfinite(self.ccf_input) and self.ccf_input > self.ccf_band

    @property
    def coloured(self) -> bool:
        """The residuals are not white but coloured noise explains them: the AR noise model
        leaves white innovations, its correlation time is short against the run, the
        residuals do not answer the input and their mean is within its noise."""
        return (not self.white and len(self.ar) > 0 and self.innovation_p >= INNOVATION_P
                and self.kappa <= self.n / KAPPA_SAMPLES and not self.input_correlated
                and abs(self.mean_z) <= MEAN_Z and self.signature_z <= MEAN_Z)

    @property
    def misfit(self) -> bool:
        """The residuals are not explained by the noise (module docstring)."""
        ratio = self.rms_inlier_ratio if math.isfinite(self.rms_inlier_ratio) \
            else self.rms_ratio
        if not self.white and self.input_correlated and ratio > INPUT_RMS_RATIO:
            return True
        if self.coloured:
            return False
        return (ratio > GROSS_RMS_RATIO
                or (ratio > MISFIT_RMS_RATIO and not self.white))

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
                    ccf_lag=self.ccf_lag, suggestions=list(self.suggestions),
                    outliers=self.outliers, outlier_max=f(self.outlier_max),
                    noise_model=dict(ar=list(self.ar), innovation_ratio=f(self.innovation_ratio),
                                     long_run_ratio=f(self.kappa),
                                     innovation_ljung_box_p=f(self.innovation_p)),
                    coloured=self.coloured, ccf_input=f(self.ccf_input),
                    ccf_input_lag=self.ccf_input_lag, ccf_band=f(self.ccf_band),
                    input_correlated=self.input_correlated)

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
    med = float(np.median(e))
    dev = np.abs(e - med)
    # gross against both the residuals' robust spread and the measurement noise (residuals
    # far below the noise have no outliers)
    robust = max(1.482602218505602 * float(np.median(dev)), float(sigma))
    z = dev / robust if robust > 0 else np.zeros(n)
    # the tests below see the gross errors clipped (they are counted and warned about apart)
    ec = np.clip(e, med - OUTLIER_Z * robust, med + OUTLIER_Z * robust) if robust > 0 else e
    rms_in = math.sqrt(float(np.mean(ec * ec)))
    nm = noise_model(ec)
    ccf_in, ccf_lag_in, ccf_band = input_correlation(ec, P_heat, nm[0])
    mean_z = float(np.mean(ec)) / math.sqrt(max(nm[2] * float(np.var(ec)), 1e-300) / n)
    sig_z = signature_significance(ec, nm[0], {"ramp": np.arange(n, dtype=float),
                                               **(signatures or {})})
    of = OutputFit(run, output, fitted, n, float(sigma), rms, float(e.mean()), rms / sigma,
                   float(np.mean((e / sigma) ** 2)), nrmse, lag1_autocorrelation(e), band,
                   whiteness_p(ec), tuple(float(x) for x in a), c_max, c_lag,
                   outliers=int(np.count_nonzero(z > OUTLIER_Z)),
                   outlier_max=float(np.max(z, initial=0.0)), rms_inlier_ratio=rms_in / sigma,
                   ar=tuple(float(x) for x in nm[0]), innovation_ratio=nm[1], kappa=nm[2],
                   innovation_p=nm[3], ccf_input=ccf_in, ccf_input_lag=ccf_lag_in,
                   ccf_band=ccf_band, mean_z=mean_z, signature_z=sig_z)
    if of.misfit and (signatures or scores):
        of = OutputFit(**{**of.__dict__,
                          "suggestions": suggestions(e, signatures or {}, scores)})
    return of


def noise_model(e: np.ndarray, max_order: int = AR_MAX
                ) -> tuple[np.ndarray, float, float, float]:
    """The autoregressive noise model AR(p) of the residuals ``e``, ``p`` in 0 ..
    ``max_order`` by the least BIC ``n ln s_p^2 + p ln n`` (Yule-Walker by the
    Levinson-Durbin recursion, ``statsmodels.tsa.stattools.levinson_durbin``).

    Returns
    -------
    phi : numpy.ndarray
        ``e_k = phi_1 e_{k-1} + ... + phi_p e_{k-p} + a_k`` (p; empty for white noise).
    innovation_ratio : float
        ``var(a) / var(e)`` [1].
    kappa : float
        Long-run variance ratio ``var(a) / (1 - sum phi)^2 / var(e)`` [1]: the factor by which
        the variance of a mean exceeds that of white noise.
    innovation_p : float
        Ljung-Box p-value of the innovations ``a`` [1].
    """
    from statsmodels.tsa.stattools import acovf, levinson_durbin

    e = np.asarray(e, dtype=float) - float(np.mean(e))
    n = e.size
    g = acovf(e, nlag=max_order, fft=True)
    if n < 4 * max_order + 10 or g[0] <= 0:
        return np.zeros(0), 1.0, 1.0, whiteness_p(e)
    ld = levinson_durbin(g, nlags=max_order, isacov=True)
    s2 = np.r_[g[0], np.asarray(ld[3])[1:]]
    bic = n * np.log(np.maximum(s2, 1e-300)) + np.arange(max_order + 1) * math.log(n)
    p = int(np.argmin(bic))
    if p == 0:
        return np.zeros(0), 1.0, 1.0, whiteness_p(e)
    phi = np.asarray(ld[4])[1:p + 1, p]
    a = prewhiten(e, phi)[p:]
    ratio = float(s2[p] / g[0])
    kappa = ratio / max((1.0 - float(np.sum(phi))) ** 2, 1e-12)
    return phi, ratio, kappa, whiteness_p(a)


def signature_significance(e: np.ndarray, phi: np.ndarray,
                           signatures: dict[str, np.ndarray]) -> float:
    """The largest ``|t|`` of the regression of the residuals ``e`` on each signature (with a
    constant), both prewhitened by the noise model ``phi`` (generalised least squares): how
    far a misfit candidate's shape stands out of coloured noise [1]."""
    p = len(phi)
    a = prewhiten(np.asarray(e, dtype=float) - float(np.mean(e)), phi)[p:]
    one = prewhiten(np.ones(len(e)), phi)[p:]
    worst = 0.0
    for x in signatures.values():
        x = np.asarray(x, dtype=float)
        if x.size != len(e) or not np.ptp(x) > 0:
            continue
        A = np.column_stack([one, prewhiten(x - float(np.mean(x)), phi)[p:]])
        coef, *_ = np.linalg.lstsq(A, a, rcond=None)
        res = a - A @ coef
        dof = max(a.size - 2, 1)
        s2 = float(res @ res) / dof
        try:
            var = s2 * float(np.linalg.inv(A.T @ A)[1, 1])
        except np.linalg.LinAlgError:
            continue
        if var > 0:
            worst = max(worst, abs(float(coef[1])) / math.sqrt(var))
    return worst


def prewhiten(x: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``x_k - phi_1 x_{k-1} - ... - phi_p x_{k-p}`` (zero before the first sample)."""
    from scipy.signal import lfilter

    if len(phi) == 0:
        return np.asarray(x, dtype=float)
    return lfilter(np.r_[1.0, -np.asarray(phi, dtype=float)], [1.0], np.asarray(x, dtype=float))


def input_correlation(e: np.ndarray, P_heat: np.ndarray,
                      phi: np.ndarray) -> tuple[float, int, float]:
    """Largest ``|ccf|`` of the residuals ``e`` with the power changes at lags 0 ..
    :data:`MAX_LAG` (residual after the change), both prewhitened by the noise model
    ``phi`` (as ``resid`` does with a noise model), its lag, and the family-wise band
    ``z / sqrt(n)`` (``z`` the two-sided :data:`CCF_LEVEL` quantile, Bonferroni over the
    lags). ``nan``, -1 when the power never changes."""
    from scipy.stats import norm
    from statsmodels.tsa.stattools import ccf

    e = np.asarray(e, dtype=float)
    n = e.size
    K = min(MAX_LAG, n - 2)
    z = float(norm.isf(CCF_LEVEL / (2.0 * (K + 1))))
    P = np.asarray(P_heat, dtype=float)
    dP = np.diff(P, prepend=float(P[0]))
    if not (np.ptp(dP) > 0 and np.ptp(e) > 0):
        return math.nan, -1, z / math.sqrt(n)
    a, u = prewhiten(e - e.mean(), phi), prewhiten(dP, phi)
    p = len(phi)
    c = np.abs(ccf(a[p:], u[p:], adjusted=False, fft=True)[:K + 1])
    lag = int(np.argmax(c))
    return float(c[lag]), lag, z / math.sqrt(n - p)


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
    if of.input_correlated:
        lead += (f", prewhitened residuals correlated with the power changes "
                 f"({of.ccf_input:.3f} at lag {of.ccf_input_lag}, band +-{of.ccf_band:.3f})")
    if not of.fitted and kind == "misfit":
        lead += " (this output was not fitted)"
    tail = "; see the residual plot"
    if of.suggestions:
        tail += "; could be missing: " + "; ".join(of.suggestions)
    return FitWarning(kind, (), (of.run,), f"{lead}: {what}{tail}")


def outlier_warning(of: OutputFit, loss: str = "linear") -> FitWarning | None:
    """The ``outlier`` warning of ``of`` (``None`` without gross errors): how many residuals
    lie beyond :data:`OUTLIER_Z` robust standard deviations, and what to do with them."""
    if of.outliers == 0:
        return None
    share = 100.0 * of.outliers / of.n
    what = ("the robust loss bounds their pull on the estimates" if loss == "huber" else
            "least squares lets each pull with its square: refit with the robust loss "
            "(--loss huber) or remove them")
    return FitWarning("outlier", (), (of.run,), (
        f"{of.run}: {of.outliers} {of.output} sample(s) ({share:.2g} % of {of.n}) lie beyond "
        f"{OUTLIER_Z:g} robust standard deviations of the residuals (up to "
        f"{of.outlier_max:.3g}): gross errors in the data (or a model error at those "
        f"samples); {what}"))
