"""The fitting core shared by ``calibrate`` (static heating curve) and ``identify`` (time
series): bounded nonlinear least squares, uncertainties and correlations from the Jacobian, and
the warnings that say when the data do not determine a parameter.

The caller supplies a residual function of the physical parameter values (already divided by
the measurement standard deviations, so it is dimensionless) and the bounds. The solver is
``scipy.optimize.least_squares`` (trust region reflective) in the variables ``value / start``
(order one), with ``x_scale="jac"``.

Statistics, with ``J`` the Jacobian of the weighted residuals with respect to the values at
the solution, ``N`` residuals and ``P`` parameters:

* classical: ``cov = (J^T J)^-1 s^2`` with ``s^2 = RSS / (N - P)`` (the residuals set the noise
  scale), or ``s = 1`` when the residuals were divided by known standard deviations;
* robust to autocorrelated residuals (time series, ``groups`` given): the Newey-West
  heteroskedasticity and autocorrelation consistent (HAC) sandwich
  ``cov = B S B``, ``B = (J^T J)^-1``, ``S = sum over groups of the Bartlett-weighted
  autocovariances of the scores J_i r_i`` (``statsmodels.stats.sandwich_covariance``), with the
  number of lags of each group from Andrews' AR(1) plug-in rule (Andrews 1991, Econometrica 59,
  eq. 6.4: ``L = 1.1447 (alpha n)^(1/3)``, ``alpha = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2)``
  with ``rho`` the lag-1 autocorrelation of the group's residuals). With ``covariance="auto"``
  the HAC covariance is reported when any group's residuals fail the Ljung-Box whiteness test
  (p < :data:`WHITENESS_P`), the classical one otherwise; ``FitResult.covariance`` says which.
* with Huber's robust loss (``loss="huber"``, quadratic within :data:`HUBER_SCALE` of zero,
  linear beyond): ``cov = [sum psi^2 / (N - P)] / mean(psi')^2 (J^T J)^-1`` with ``psi`` the
  residuals clipped to the scale and ``J`` the model's Jacobian by forward differences at the
  solution (Huber 1981, Robust Statistics, sec. 7.6);
* ``sigma_i = sqrt(cov_ii)``, ``corr_ij = cov_ij / (sigma_i sigma_j)``.

Warnings (:func:`fit_warnings`), each a :class:`FitWarning` ``{kind, parameters, runs,
message}``: a parameter on (within 1e-6 of the span of) its bound (``bound``), a correlation
with ``|r| > 0.99`` (:data:`CORRELATION_LIMIT`, ``correlation``), an uncertainty above 50 % of
the parameter's scale (:data:`RELATIVE_SIGMA_LIMIT`; the scale is ``|value|`` unless the caller
gives one, e.g. for an offset whose value may be zero; ``excitation``: the data do not excite
it), or a singular ``J^T J`` or a solver that did not converge (``identifiability``). Each names
the parameter(s) and, through the caller's ``advice``, the experiment that would separate them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

#: |correlation| above which a pair of parameters is reported as not separated [1]
CORRELATION_LIMIT = 0.99
#: standard error, relative to the parameter's scale, above which it is not determined [1]
RELATIVE_SIGMA_LIMIT = 0.5
#: a value closer to a bound than this fraction of (upper - lower) counts as on the bound [1]
BOUND_TOLERANCE = 1e-6
#: Ljung-Box p-value below which a residual series counts as not white [1]
WHITENESS_P = 0.01
#: replicates of the block bootstrap (:func:`block_bootstrap`)
BOOTSTRAP_REPLICATES = 50
#: the losses :func:`fit` offers
LOSSES = ("linear", "huber")
#: Huber's loss is quadratic within this many standard deviations of zero (95 % efficiency
#: on Gaussian noise) [1]
HUBER_SCALE = 1.345
#: the kinds of :class:`FitWarning`
KINDS = ("misfit", "identifiability", "excitation", "bound", "correlation", "validation",
         "outlier", "export")


@dataclass(frozen=True)
class FitWarning:
    """One verdict of a fit, machine-readable.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    parameters : tuple of str
        The parameters it concerns (may be empty, e.g. for a misfit).
    runs : tuple of str
        The runs it concerns (empty: the fit as a whole).
    message : str
        One line for a reader, plain numbers.
    """

    kind: str
    parameters: tuple[str, ...] = ()
    runs: tuple[str, ...] = ()
    message: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"warning kind {self.kind!r} is unknown; allowed: {list(KINDS)}")

    def as_dict(self) -> dict:
        """``{kind, parameters, runs, message}`` with lists (JSON-ready)."""
        return dict(kind=self.kind, parameters=list(self.parameters), runs=list(self.runs),
                    message=self.message)

    def line(self) -> str:
        """The printed form: ``WARNING (kind): message``."""
        return f"WARNING ({self.kind}): {self.message}"


def num(x: float, digits: int = 6) -> str:
    """A plain number for a message (``4``, ``0.0123``, ``1.5e-05``), never ``np.float64(4.0)``."""
    return f"{float(x):.{digits}g}"


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit` (values in the parameters' own SI units).

    Attributes
    ----------
    names : tuple of str
        Fitted parameters, in order.
    values, sigma, start, lower, upper : numpy.ndarray
        Fitted values, standard errors, start values and bounds.
    correlation : numpy.ndarray
        Correlation matrix (P x P) [1].
    residuals : numpy.ndarray
        Weighted residuals at the solution [1].
    n_points, dof : int
        Number of residuals N and degrees of freedom N - P.
    noise_scale : float
        ``s``: the factor applied to ``(J^T J)^-1`` in the classical covariance is ``s^2`` [1].
    noise : str
        How ``s`` was obtained.
    success : bool
        Whether the solver reported convergence.
    message : str
        The solver's message.
    nfev : int
        Residual evaluations.
    warnings : tuple of FitWarning
        Identifiability warnings (:func:`fit_warnings`); empty when the fit is well posed.
    covariance : str
        ``"classical"`` or ``"HAC"`` (see the module docstring), with the lags used.
    sigma_classical : numpy.ndarray
        The classical standard errors (equal to ``sigma`` when ``covariance`` is classical).
    jacobian : numpy.ndarray
        ``J`` at the solution (N x P), for the caller's residual tests.
    """

    names: tuple[str, ...]
    values: np.ndarray
    sigma: np.ndarray
    correlation: np.ndarray
    start: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    residuals: np.ndarray
    n_points: int
    dof: int
    noise_scale: float
    noise: str
    success: bool
    message: str
    nfev: int
    warnings: tuple[FitWarning, ...] = field(default=())
    covariance: str = "classical"
    sigma_classical: np.ndarray = field(default_factory=lambda: np.zeros(0))
    jacobian: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)

    def value(self, name: str) -> float:
        """Fitted value of ``name``."""
        return float(self.values[self.names.index(name)])

    def stderr(self, name: str) -> float:
        """Standard error of ``name``."""
        return float(self.sigma[self.names.index(name)])

    @property
    def rss(self) -> float:
        """Sum of the squared weighted residuals [1]."""
        return float(self.residuals @ self.residuals)

    def as_dict(self) -> dict:
        """JSON-ready summary (lists, floats, the warnings as objects)."""
        return dict(names=list(self.names), values=self.values.tolist(),
                    sigma=_finite_or_none(self.sigma),
                    sigma_classical=_finite_or_none(self.sigma_classical),
                    covariance=self.covariance, start=self.start.tolist(),
                    lower=self.lower.tolist(), upper=self.upper.tolist(),
                    correlation=_nan_to_none(self.correlation), n_points=self.n_points,
                    dof=self.dof, noise_scale=self.noise_scale, noise=self.noise,
                    success=self.success, message=self.message, nfev=self.nfev,
                    warnings=[w.as_dict() for w in self.warnings])


def _finite_or_none(a: np.ndarray) -> list:
    return [float(x) if math.isfinite(x) else None for x in np.asarray(a, dtype=float)]


def _nan_to_none(a: np.ndarray) -> list:
    return [[None if not math.isfinite(x) else float(x) for x in row] for row in a]


def fit(residual: Callable[[np.ndarray], np.ndarray], names: Sequence[str], start, lower,
        upper, *, sigma_known: bool = False,
        advice: Callable[[tuple[str, ...]], str] | None = None,
        max_nfev: int | None = None, tol: float = 1e-10, scales=None,
        groups: Sequence[slice] | None = None, covariance: str = "auto",
        loss: str = "linear") -> FitResult:
    """Bounded least squares of ``residual(values)`` over ``names`` with statistics.

    Parameters
    ----------
    residual : callable
        Maps the parameter values (array, SI units) to the weighted residuals [1] (fixed
        length N).
    names : sequence of str
        Parameter names (for the result and the warnings).
    start, lower, upper : array_like
        Start values and bounds, ``lower < upper``; the start is moved inside the bounds.
    sigma_known : bool
        The residuals are divided by known measurement standard deviations: ``s = 1``.
        Otherwise ``s^2 = RSS / (N - P)``, which needs N > P.
    advice : callable, optional
        ``advice(names)`` returns the experiment that would determine the one or two
        parameters in ``names`` (appended to their warning), or ``""``.
    max_nfev : int, optional
        Limit on residual evaluations (default ``100 * P``).
    tol : float
        ``ftol``, ``xtol`` and ``gtol`` of the solver.
    scales : array_like, optional
        Per parameter, the scale its standard error is compared with (``nan``: ``|value|``).
    groups : sequence of slice, optional
        Contiguous time series in the residual vector (e.g. one per run and output): enables
        the HAC covariance.
    covariance : {"auto", "classical", "HAC"}
        Which covariance to report (see the module docstring).
    loss : {"linear", "huber"}
        ``"linear"``: least squares; ``"huber"``: Huber's robust loss (quadratic within
        :data:`HUBER_SCALE` of zero, linear beyond, so a gross error pulls with a bounded
        force), with Huber's covariance (module docstring).

    Returns
    -------
    FitResult

    Raises
    ------
    ValueError
        No parameter, inconsistent lengths or bounds, or too few residuals.
    """
    names = tuple(names)
    P = len(names)
    if P == 0:
        raise ValueError("no parameter to fit")
    if len(set(names)) != P:
        raise ValueError(f"fit parameters {list(names)} repeat a name")
    if covariance not in ("auto", "classical", "HAC"):
        raise ValueError(f"covariance = {covariance!r}; allowed: 'auto', 'classical', 'HAC'")
    if loss not in LOSSES:
        raise ValueError(f"loss = {loss!r}; allowed: {list(LOSSES)}")
    start, lo, hi = (np.asarray(v, dtype=float).ravel() for v in (start, lower, upper))
    if not (start.size == lo.size == hi.size == P):
        raise ValueError(f"start, lower and upper must have {P} entries each")
    for n, a, b in zip(names, lo, hi, strict=True):
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(f"fit parameter {n!r}: bounds [{num(a)}, {num(b)}] must be finite "
                             "with lower < upper")
    scale = np.where(np.abs(start) > 0, np.abs(start), np.maximum(np.abs(hi - lo), 1e-300))
    span = hi - lo
    x0 = np.clip(start, lo + 1e-9 * span, hi - 1e-9 * span) / scale
    r0 = np.asarray(residual(x0 * scale), dtype=float)
    N = r0.size
    if N < P or (not sigma_known and N == P):
        raise ValueError(f"{N} residual(s) for {P} fitted parameter(s): need more data points "
                         "than parameters" + ("" if sigma_known else
                                              " (or give the measurement sigma)"))

    def fun(x):
        return residual(x * scale)

    res = least_squares(fun, x0, bounds=(lo / scale, hi / scale), method="trf", x_scale="jac",
                        xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev or 100 * P,
                        loss=loss, f_scale=HUBER_SCALE)
    r = np.asarray(res.fun, dtype=float)
    dof = N - P
    rss = float(r @ r)
    J = np.asarray(res.jac, dtype=float) / scale[None, :]
    values = res.x * scale
    if loss == "huber":
        # the solver's Jacobian is the loss-weighted one (zero rows beyond the scale): the
        # covariance needs the model's own, by forward differences at the solution
        J = _forward_jacobian(fun, res.x, r, lo / scale, hi / scale) / scale[None, :]
        psi = np.clip(r, -HUBER_SCALE, HUBER_SCALE)
        inside = float(np.mean(np.abs(r) <= HUBER_SCALE))
        # Huber (1981, Robust Statistics, eq. 7.6.5 without the small-sample factor K):
        # cov = [sum psi^2 / (N - P)] / mean(psi')^2 (J^T J)^-1
        s2 = float(psi @ psi) / dof / max(inside, 1.0 / N) ** 2
        noise = (f"s = {math.sqrt(s2):.3g} from the Huber residuals (scale {HUBER_SCALE:g}, "
                 f"{100 * (1 - inside):.3g} % of the residuals beyond it)")
        r_cov = psi / max(inside, 1.0 / N)
    elif sigma_known:
        s2 = 1.0
        noise = "s = 1 (residuals divided by the given measurement sigma)"
        r_cov = r
    else:
        s2 = rss / dof
        noise = f"s = sqrt(RSS/(N-P)) = {math.sqrt(s2):.3g} from the residuals"
        r_cov = r
    cov, singular = covariance_matrix(J, s2)
    sd_classical = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    kind = "classical"
    if groups and covariance != "classical":
        white = all(whiteness_p(r[g]) >= WHITENESS_P for g in groups if r[g].size > 10)
        if covariance == "HAC" or not white:
            cov_h, lags = hac_covariance(J, r_cov, groups)
            dead = ~np.isfinite(np.diag(cov))      # no effect: keep the infinite variance
            cov_h[dead, :], cov_h[:, dead] = cov[dead, :], cov[:, dead]
            cov = cov_h
            kind = f"HAC (Newey-West, Bartlett kernel, up to {max(lags)} lags)"
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    sc = np.full(P, np.nan) if scales is None else np.asarray(scales, dtype=float).ravel()
    warns = fit_warnings(names, values, sd, corr, lo, hi, advice=advice, scales=sc)
    if singular:
        warns.insert(0, FitWarning(
            "identifiability", names, (),
            "J^T J is singular: some parameter combination has no effect on the data "
            "(uncertainties from a pseudo-inverse)" + _advise(advice, names)))
    if not res.success:
        warns.insert(0, FitWarning("identifiability", names, (),
                                   f"the solver did not converge ({res.message}, {res.nfev} "
                                   "evaluations)"))
    return FitResult(names, values, sd, corr, start, lo, hi, r, N, dof, math.sqrt(s2), noise,
                     bool(res.success), str(res.message), int(res.nfev), tuple(warns), kind,
                     sd_classical, J)


def _forward_jacobian(fun, x: np.ndarray, f0: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray) -> np.ndarray:
    """``d fun / d x`` by forward differences (backward at an upper bound) at ``x``."""
    J = np.empty((f0.size, x.size))
    for j in range(x.size):
        h = 1.4901161193847656e-08 * max(1.0, abs(float(x[j])))
        if x[j] + h > hi[j]:
            h = -h
        xp = x.copy()
        xp[j] += h
        J[:, j] = (np.asarray(fun(xp), dtype=float) - f0) / h
    return J


def block_bootstrap(residual: Callable[[np.ndarray], np.ndarray], res: FitResult,
                    groups: Sequence[slice], replicates: int = BOOTSTRAP_REPLICATES,
                    seed: int = 0, advice: Callable[[tuple[str, ...]], str] | None = None,
                    scales=None, loss: str = "linear", tol: float = 1e-8) -> FitResult:
    """``res`` with the covariance of a moving-block bootstrap of its residuals.

    Each replicate resamples, within every group (a run's output series), blocks of
    consecutive residuals of the length of Andrews' rule (:func:`andrews_lags`, at least 1,
    at most a quarter of the series) with replacement, ``r*``, and refits the residual
    function ``residual(v) - r_hat + r*`` (the data the fitted model plus the resampled
    residuals would be) from the solution; the covariance is the sample covariance of the
    ``replicates`` estimates (Kuensch 1989, Ann. Stat. 17). Seeded: the same inputs give the
    same intervals. The identifiability warnings of ``res`` are kept, the others recomputed
    from the bootstrap's standard errors.
    """
    rng = np.random.default_rng(seed)
    r_hat = res.residuals
    P = len(res.names)
    est = []
    for _ in range(replicates):
        star = r_hat.copy()
        for g in groups:
            rg = r_hat[g]
            n = rg.size
            if n < 4:
                continue
            L = min(max(1, andrews_lags(rg)), max(1, n // 4))
            starts = rng.integers(0, n - L + 1, size=math.ceil(n / L))
            star[g] = np.concatenate([rg[i:i + L] for i in starts])[:n]
        shift = star - r_hat

        def fun(v, shift=shift):
            return np.asarray(residual(v), dtype=float) + shift

        b = fit(fun, res.names, res.values, res.lower, res.upper, sigma_known=True,
                max_nfev=20 * P, tol=tol, covariance="classical", loss=loss)
        est.append(b.values)
    E = np.asarray(est)
    cov = np.cov(E, rowvar=False).reshape(P, P)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    sc = np.full(P, np.nan) if scales is None else np.asarray(scales, dtype=float).ravel()
    warns = [w for w in res.warnings if w.kind == "identifiability"]
    warns += fit_warnings(res.names, res.values, sd, corr, res.lower, res.upper, advice=advice,
                          scales=sc)
    return replace(res, sigma=sd, correlation=corr, warnings=tuple(warns),
                    covariance=f"block bootstrap ({replicates} replicates, moving blocks of "
                    "Andrews' length)")


def covariance_matrix(J: np.ndarray, s2: float) -> tuple[np.ndarray, bool]:
    """``(J^T J)^-1 s^2`` and whether ``J^T J`` was singular.

    Columns are scaled to unit norm first (units differ by decades). A parameter without any
    effect (a zero column) gets an infinite variance; directions of a (near-)singular matrix
    get the variance of its smallest eigenvalues, floored at 1e-16 of the largest, so an
    unidentified combination shows as a huge uncertainty, never as a small one.
    """
    P = J.shape[1]
    JTJ = J.T @ J
    d = np.sqrt(np.clip(np.diag(JTJ), 0.0, None))
    live = (d > 0) & np.isfinite(d)
    cov = np.full((P, P), np.nan)
    cov[np.diag_indices(P)] = np.inf
    if not np.any(live):
        return cov, True
    A = JTJ[np.ix_(live, live)] / np.outer(d[live], d[live])
    w, V = np.linalg.eigh(A)
    floor = 1e-16 * max(float(w[-1]), 1e-300)
    singular = bool(w[0] <= 1e-14 * w[-1]) or not np.all(live)
    Ainv = (V / np.maximum(w, floor)) @ V.T
    cov[np.ix_(live, live)] = Ainv / np.outer(d[live], d[live]) * s2
    return cov, singular


def lag1_autocorrelation(r: np.ndarray) -> float:
    """Lag-1 autocorrelation of ``r`` (mean removed) [1]; 0 for a constant series."""
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    d = float(r @ r)
    return float(r[1:] @ r[:-1]) / d if d > 0 else 0.0


def andrews_lags(r: np.ndarray) -> int:
    """Bartlett-kernel bandwidth of Andrews' AR(1) plug-in rule for the residual series ``r``
    (module docstring), at least 1 and at most ``len(r) // 2``."""
    n = r.size
    rho = min(max(lag1_autocorrelation(r), 0.0), 0.999)
    alpha = 4.0 * rho**2 / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    return int(min(max(1, math.ceil(1.1447 * (alpha * n) ** (1.0 / 3.0))), max(1, n // 2)))


def hac_covariance(J: np.ndarray, r: np.ndarray,
                   groups: Sequence[slice]) -> tuple[np.ndarray, list[int]]:
    """The Newey-West HAC sandwich covariance ``B S B`` (module docstring) and the lags used
    per group."""
    from statsmodels.stats.sandwich_covariance import S_hac_simple

    P = J.shape[1]
    JTJ = J.T @ J
    d = np.sqrt(np.clip(np.diag(JTJ), 0.0, None))
    d = np.where(d > 0, d, 1.0)
    Js = J / d
    B = np.linalg.pinv(Js.T @ Js)
    S = np.zeros((P, P))
    lags = []
    for g in groups:
        rg = r[g]
        if rg.size < 2:
            continue
        L = andrews_lags(rg)
        lags.append(L)
        S += S_hac_simple(Js[g] * rg[:, None], nlags=L)
    cov = B @ S @ B / np.outer(d, d)
    return cov, lags or [0]


def whiteness_p(r: np.ndarray, lags: int | None = None) -> float:
    """Ljung-Box p-value of the residual series ``r`` up to ``lags`` (default
    ``min(20, n // 5)``) [1]: ``Q = n (n + 2) sum_k acf_k^2 / (n - k)`` against chi-square with
    ``lags`` degrees of freedom (Ljung & Box 1978, Biometrika 65), the autocorrelations by
    ``statsmodels.tsa.stattools.acf`` with FFT (statsmodels' ``acorr_ljungbox`` computes them
    directly, O(n^2), too slow for long runs)."""
    from scipy.stats import chi2
    from statsmodels.tsa.stattools import acf

    r = np.asarray(r, dtype=float)
    n = r.size
    if n < 10 or float(np.ptp(r)) == 0.0:
        return 1.0
    k = lags or max(1, min(20, n // 5))
    a = acf(r, nlags=k, fft=True)[1:]
    q = n * (n + 2) * float(np.sum(a * a / (n - np.arange(1, k + 1))))
    return float(chi2.sf(q, k))


def _advise(advice, names) -> str:
    text = advice(tuple(names)) if advice is not None else ""
    return f"; {text}" if text else ""


def fit_warnings(names: Sequence[str], values, sigma, correlation, lower, upper,
                 advice: Callable[[tuple[str, ...]], str] | None = None,
                 scales=None) -> list[FitWarning]:
    """The identifiability warnings of a fit (see the module docstring)."""
    names = tuple(names)
    P = len(names)
    sc = np.full(P, np.nan) if scales is None else np.asarray(scales, dtype=float)
    out = []
    for n, v, lo, hi in zip(names, values, lower, upper, strict=True):
        tol = BOUND_TOLERANCE * (hi - lo)
        if v - lo <= tol or hi - v <= tol:
            side, b = ("lower", lo) if v - lo <= tol else ("upper", hi)
            out.append(FitWarning(
                "bound", (n,), (),
                f"{n} = {num(v)} ended on its {side} bound {num(b)}: the data push it outside "
                "the allowed range, so it is not an estimate (check the units and the fixed "
                "parameters)" + _advise(advice, (n,))))
    for i in range(P):
        for j in range(i + 1, P):
            r = correlation[i, j]
            if math.isfinite(r) and abs(r) > CORRELATION_LIMIT:
                out.append(FitWarning(
                    "correlation", (names[i], names[j]), (),
                    f"{names[i]} and {names[j]} are correlated (r = {r:+.4f}, |r| > "
                    f"{CORRELATION_LIMIT}): the data fix a combination of them, not each one"
                    + _advise(advice, (names[i], names[j]))))
    for n, v, s, ref in zip(names, values, sigma, sc, strict=True):
        absolute = math.isfinite(ref)
        base = ref if absolute else abs(v)
        rel = s / base if base != 0 else math.inf
        if not rel <= RELATIVE_SIGMA_LIMIT:
            what = (f"an uncertainty of {num(s, 3)} ({num(100 * rel, 3)} % of its scale "
                    f"{num(ref, 3)})" if absolute else
                    f"a relative uncertainty of {num(100 * rel, 3)} %")
            out.append(FitWarning(
                "excitation", (n,), (),
                f"{n} = {num(v)} has {what} (> {100 * RELATIVE_SIGMA_LIMIT:.0f} %): these data "
                "do not determine it" + _advise(advice, (n,))))
    return out
