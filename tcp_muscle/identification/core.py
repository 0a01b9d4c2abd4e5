"""The fitting core shared by ``calibrate`` (static heating curve) and ``identify`` (time
series): bounded nonlinear least squares, uncertainties and correlations from the Jacobian, and
the warnings that say when the data do not determine a parameter.

The caller supplies a residual function of the physical parameter values (already divided by
the measurement standard deviations, so it is dimensionless) and the bounds. The solver is
``scipy.optimize.least_squares`` (trust region reflective) in the variables ``value / start``
(order one), with ``x_scale="jac"``.

Statistics, with ``J`` the Jacobian of the weighted residuals with respect to the values at
the solution, ``N`` residuals and ``P`` parameters:

* ``cov = (J^T J)^-1 s^2`` with ``s^2 = RSS / (N - P)`` (the residuals set the noise scale),
  or ``s = 1`` when the residuals were divided by known standard deviations;
* ``sigma_i = sqrt(cov_ii)``, ``corr_ij = cov_ij / (sigma_i sigma_j)``.

Warnings (:func:`fit_warnings`): a parameter on (within 1e-6 of the span of) its bound, a
correlation with ``|r| > 0.99`` (:data:`CORRELATION_LIMIT`), a relative uncertainty above
50 % (:data:`RELATIVE_SIGMA_LIMIT`), or a singular ``J^T J``. Each names the parameter(s) and,
through the caller's ``advice``, the experiment that would separate them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

#: |correlation| above which a pair of parameters is reported as not separated [1]
CORRELATION_LIMIT = 0.99
#: relative standard error above which a parameter is reported as not identified [1]
RELATIVE_SIGMA_LIMIT = 0.5
#: a value closer to a bound than this fraction of (upper - lower) counts as on the bound [1]
BOUND_TOLERANCE = 1e-6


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
        ``s``: the factor applied to ``(J^T J)^-1`` is ``s^2`` [1].
    noise : str
        How ``s`` was obtained.
    success : bool
        Whether the solver reported convergence.
    message : str
        The solver's message.
    nfev : int
        Residual evaluations.
    warnings : tuple of str
        Identifiability warnings (:func:`fit_warnings`); empty when the fit is well posed.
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
    warnings: tuple[str, ...] = field(default=())

    def value(self, name: str) -> float:
        """Fitted value of ``name``."""
        return float(self.values[self.names.index(name)])

    def stderr(self, name: str) -> float:
        """Standard error of ``name``."""
        return float(self.sigma[self.names.index(name)])

    def as_dict(self) -> dict:
        """JSON-ready summary (lists, floats, the warnings)."""
        return dict(names=list(self.names), values=self.values.tolist(),
                    sigma=[float(x) if math.isfinite(x) else None for x in self.sigma],
                    start=self.start.tolist(),
                    lower=self.lower.tolist(), upper=self.upper.tolist(),
                    correlation=_nan_to_none(self.correlation), n_points=self.n_points,
                    dof=self.dof, noise_scale=self.noise_scale, noise=self.noise,
                    success=self.success, message=self.message, nfev=self.nfev,
                    warnings=list(self.warnings))


def _nan_to_none(a: np.ndarray) -> list:
    return [[None if not math.isfinite(x) else float(x) for x in row] for row in a]


def fit(residual: Callable[[np.ndarray], np.ndarray], names: Sequence[str], start, lower,
        upper, *, sigma_known: bool = False,
        advice: Callable[[tuple[str, ...]], str] | None = None,
        max_nfev: int | None = None, tol: float = 1e-10) -> FitResult:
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
    start, lo, hi = (np.asarray(v, dtype=float).ravel() for v in (start, lower, upper))
    if not (start.size == lo.size == hi.size == P):
        raise ValueError(f"start, lower and upper must have {P} entries each")
    for n, a, b in zip(names, lo, hi, strict=True):
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(f"fit parameter {n!r}: bounds [{a!r}, {b!r}] must be finite with "
                             "lower < upper")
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
                        xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev or 100 * P)
    r = np.asarray(res.fun, dtype=float)
    dof = N - P
    rss = float(r @ r)
    if sigma_known:
        s2 = 1.0
        noise = "s = 1 (residuals divided by the given measurement sigma)"
    else:
        s2 = rss / dof
        noise = f"s = sqrt(RSS/(N-P)) = {math.sqrt(s2):.3g} from the residuals"
    J = np.asarray(res.jac, dtype=float) / scale[None, :]
    values = res.x * scale
    cov, singular = covariance(J, s2)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    warns = fit_warnings(names, values, sd, corr, lo, hi, advice=advice)
    if singular:
        warns.insert(0, "J^T J is singular: some parameter combination has no effect on the "
                        "data (uncertainties from a pseudo-inverse)"
                        + _advise(advice, names))
    if not res.success:
        warns.insert(0, f"the solver did not converge ({res.message}, {res.nfev} evaluations)")
    return FitResult(names, values, sd, corr, start, lo, hi, r, N, dof, math.sqrt(s2), noise,
                     bool(res.success), str(res.message), int(res.nfev), tuple(warns))


def covariance(J: np.ndarray, s2: float) -> tuple[np.ndarray, bool]:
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


def _advise(advice, names) -> str:
    text = advice(tuple(names)) if advice is not None else ""
    return f"; {text}" if text else ""


def fit_warnings(names: Sequence[str], values, sigma, correlation, lower, upper,
                 advice: Callable[[tuple[str, ...]], str] | None = None) -> list[str]:
    """The identifiability warnings of a fit (see the module docstring), one line each."""
    names = tuple(names)
    out = []
    for n, v, lo, hi in zip(names, values, lower, upper, strict=True):
        tol = BOUND_TOLERANCE * (hi - lo)
        if v - lo <= tol or hi - v <= tol:
            side, b = ("lower", lo) if v - lo <= tol else ("upper", hi)
            out.append(f"{n} = {v:.6g} ended on its {side} bound {b:.6g}: the data push it "
                       "outside the allowed range, so it is not an estimate (check the units "
                       "and the fixed parameters)" + _advise(advice, (n,)))
    P = len(names)
    for i in range(P):
        for j in range(i + 1, P):
            r = correlation[i, j]
            if math.isfinite(r) and abs(r) > CORRELATION_LIMIT:
                out.append(f"{names[i]} and {names[j]} are correlated (r = {r:+.4f}, "
                           f"|r| > {CORRELATION_LIMIT}): the data fix a combination of them, "
                           "not each one" + _advise(advice, (names[i], names[j])))
    for n, v, s in zip(names, values, sigma, strict=True):
        rel = s / abs(v) if v != 0 else math.inf
        if not rel <= RELATIVE_SIGMA_LIMIT:
            out.append(f"{n} = {v:.6g} has a relative uncertainty of {100 * rel:.3g} % "
                       f"(> {100 * RELATIVE_SIGMA_LIMIT:.0f} %): these data do not determine "
                       "it" + _advise(advice, (n,)))
    return out
