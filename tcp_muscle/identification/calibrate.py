"""Calibration of the unstated parameters to a measured isotonic heating curve.

Data: a CSV file with columns ``temperature`` [K], ``load`` [N], ``contraction`` [1] (one row
per measurement; several loads allowed). ``contraction`` is the actuation strain of
:class:`~tcp_muscle.model.coil.CoilState`: (L(T_ref, F) - L(T, F)) / L(T_ref, F), positive when
the muscle is shorter than its loaded length at the parameter set's reference temperature.

Fitted parameters (bounded; the paper does not state them):

==============================  ===========================================  =================
name                            meaning                                      bounds
==============================  ===========================================  =================
``coil_radius`` (default)       coil radius R_c0 [m] (mandrel, Sec. 2.3)     [1.05 a, 3 R_start]
``thermal_torsion_efficiency``  scale on the untwisting thermal shear         [0.05, 5]
  (default)                     (closure 9) [1]
``bias_angle`` (optional)       surface bias angle [rad]                     [5, 85] deg
``coil_angle`` (optional)       coil pitch angle theta_c0 [rad]              [contact + 0.5, 60] deg
==============================  ===========================================  =================

``a`` is the rope envelope radius. The fit is ``scipy.optimize.least_squares`` (trust region
reflective, bounds) on the residuals ``model - data`` in the variables ``value / start`` (so the
parameters are of order one). A data point at which the model fails (overload, coil contact,
no convergence, a parameter set that fails validation) contributes a residual of
:data:`PENALTY` for that trial step.

Uncertainties: ``cov = (J^T J)^-1 s^2`` with the Jacobian ``J`` at the solution and
``s^2 = sum(r^2) / (N - P)`` (N points, P parameters), or ``s = sigma`` when the measurement
standard deviation is given (then N >= P suffices). The correlation matrix is
``cov_ij / (sigma_i sigma_j)``.

Bad data raise ``ValueError`` with a one-line message naming the problem (the CLI maps it to
exit code 2).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import least_squares

from tcp_muscle.model import presets
from tcp_muscle.model.coil import T_MAX, T_MIN, coil_equilibrium
from tcp_muscle.model.errors import TCPModelError
from tcp_muscle.model.parameters import Params, rope_envelope_radius

DEG = math.pi / 180.0
DEFAULT_FIT = ("coil_radius", "thermal_torsion_efficiency")
FITTABLE = ("coil_radius", "thermal_torsion_efficiency", "bias_angle", "coil_angle")
COLUMNS = ("temperature", "load", "contraction")
#: residual of a data point at which the model fails for a trial parameter set [1]
PENALTY = 1.0


# ---------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HeatingData:
    """A measured isotonic heating curve (arrays of equal length, SI units)."""

    temperature: np.ndarray
    load: np.ndarray
    contraction: np.ndarray

    def __len__(self) -> int:
        return int(self.temperature.size)


def make_data(temperature, load, contraction, source: str = "data",
              first_line: int | None = None) -> HeatingData:
    """Validate arrays and build :class:`HeatingData` (``ValueError`` on bad values).

    Errors name the row (1-based), or the file line when ``first_line`` (the line of the
    first data row) is given."""

    def where(i: int) -> str:
        return f"row {i + 1}" if first_line is None else f"line {i + first_line}"

    cols = {}
    for name, v in zip(COLUMNS, (temperature, load, contraction), strict=True):
        try:
            a = np.asarray(v, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"{source}: column '{name}' holds non-numeric values") from None
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{source}: {where(bad[0])}, column '{name}' = {a[bad[0]]!r} is "
                             "not a finite number")
        cols[name] = a
    n = {k: v.size for k, v in cols.items()}
    if len(set(n.values())) != 1:
        raise ValueError(f"{source}: columns have different lengths {n}")
    T, F = cols["temperature"], cols["load"]
    if T.size == 0:
        raise ValueError(f"{source}: no data rows")
    out = np.flatnonzero((T < T_MIN) | (T > T_MAX))
    if out.size:
        raise ValueError(f"{source}: {where(out[0])}, temperature = {T[out[0]]:g} K is out of "
                         f"the model's range [{T_MIN}, {T_MAX}] K (temperatures are in kelvin)")
    neg = np.flatnonzero(F < 0)
    if neg.size:
        raise ValueError(f"{source}: {where(neg[0])}, load = {F[neg[0]]:g} N is negative; "
                         "allowed: [0, inf) N (a hanging load pulls)")
    return HeatingData(T, F, cols["contraction"])


def read_csv(path: str) -> HeatingData:
    """Read a heating-curve CSV (header row with the columns of :data:`COLUMNS`)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in COLUMNS if c not in header]
        if missing:
            raise ValueError(f"data file {path}: missing column(s) {missing}; need "
                             f"{list(COLUMNS)}, found {header}")
        rows = []
        for k, raw in enumerate(reader, start=2):
            rec = {(key or "").strip(): val for key, val in raw.items()}
            vals = []
            for c in COLUMNS:
                text = (rec.get(c) or "").strip()
                try:
                    vals.append(float(text))
                except ValueError:
                    raise ValueError(f"data file {path}: line {k}, column '{c}' = {text!r} is "
                                     "not a number") from None
                if not math.isfinite(vals[-1]):
                    raise ValueError(f"data file {path}: line {k}, column '{c}' = {text!r} is "
                                     "not a finite number")
            rows.append(vals)
    if not rows:
        raise ValueError(f"data file {path}: no data rows")
    a = np.array(rows, dtype=float)
    return make_data(a[:, 0], a[:, 1], a[:, 2], source=f"data file {path}",
                     first_line=2)


def write_csv(path: str, data: HeatingData) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for t, f, c in zip(data.temperature, data.load, data.contraction, strict=True):
            w.writerow([repr(float(t)), repr(float(f)), repr(float(c))])


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


def model_contraction(p: Params, data: HeatingData, penalty: float | None = None) -> np.ndarray:
    """The model's contraction at every data point (warm-started along each load's curve).

    With ``penalty=None`` a model failure is raised; otherwise the point gets
    ``data + penalty`` (a residual of ``penalty``).
    """
    out = np.empty(len(data))
    for F in np.unique(data.load):
        idx = np.flatnonzero(data.load == F)
        idx = idx[np.argsort(data.temperature[idx], kind="stable")]
        guess = None
        for i in idx:
            try:
                s = coil_equilibrium(p, float(data.temperature[i]), float(F), guess=guess)
                out[i], guess = s.actuation_strain, s
            except TCPModelError:
                if penalty is None:
                    raise
                out[i], guess = data.contraction[i] + penalty, None
    return out


def bounds_for(p: Params, name: str) -> tuple[float, float]:
    """Bounds of a fitted parameter around the start ``p`` (see the module table)."""
    if name == "coil_radius":
        return 1.05 * rope_envelope_radius(p), 3.0 * p.coil_radius
    if name == "thermal_torsion_efficiency":
        return 0.05, 5.0
    if name == "bias_angle":
        return 5 * DEG, 85 * DEG
    if name == "coil_angle":
        contact = math.atan(rope_envelope_radius(p) / (math.pi * p.coil_radius))
        return contact + 0.5 * DEG, 60 * DEG
    raise ValueError(f"fit parameter {name!r} is unknown; allowed: {list(FITTABLE)}")


# ---------------------------------------------------------------------------------------------
# Fit
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitReport:
    """Result of :func:`calibrate` (SI units, angles in radians)."""

    params: Params
    names: tuple[str, ...]
    values: np.ndarray
    sigma: np.ndarray
    correlation: np.ndarray
    start: np.ndarray
    rms: float
    n_points: int
    dof: int
    noise: str            # how s was obtained
    success: bool
    message: str
    nfev: int
    label: str = ""

    def as_dict(self) -> dict:
        return dict(label=self.label, names=list(self.names), values=self.values.tolist(),
                    sigma=self.sigma.tolist(), correlation=self.correlation.tolist(),
                    start=self.start.tolist(), rms=self.rms, n_points=self.n_points,
                    dof=self.dof, noise=self.noise, success=self.success,
                    message=self.message, nfev=self.nfev)

    def text(self) -> str:
        lines = []
        if self.label:
            lines.append(self.label)
        lines.append(f"fit of {len(self.names)} parameter(s) to {self.n_points} point(s): "
                     f"RMS residual {self.rms:.4g} (contraction, [1]); {self.noise}; "
                     f"{'converged' if self.success else 'NOT converged'} ({self.message}, "
                     f"{self.nfev} evaluations)")
        for n, v, s, v0 in zip(self.names, self.values, self.sigma, self.start, strict=True):
            if n in ("bias_angle", "coil_angle"):
                lines.append(f"  {n:28s} = {v / DEG:.6g} +- {s / DEG:.3g} deg "
                             f"(start {v0 / DEG:.6g} deg)")
            else:
                lines.append(f"  {n:28s} = {v:.6g} +- {s:.3g} (start {v0:.6g})")
        if len(self.names) > 1:
            lines.append("  correlation:")
            for n, r in zip(self.names, self.correlation, strict=True):
                lines.append(f"    {n:28s} " + " ".join(f"{x:+.3f}" for x in r))
        return "\n".join(lines)


def _check_carry(p: Params, data: HeatingData) -> None:
    for F in np.unique(data.load):
        idx = np.flatnonzero(data.load == F)
        T = float(np.max(data.temperature[idx]))
        try:
            model_contraction(p, HeatingData(data.temperature[idx], data.load[idx],
                                             data.contraction[idx]))
        except TCPModelError as e:
            raise ValueError(f"load = {F:g} N is outside the model's range for the starting "
                             f"parameters (up to {T:g} K): {type(e).__name__}: "
                             f"{str(e).split(';')[0]}") from None


def calibrate(data: HeatingData, p: Params | None = None, fit=DEFAULT_FIT,
              sigma: float | None = None, label: str = "") -> FitReport:
    """Fit ``fit`` (names from :data:`FITTABLE`) of ``p`` (default ``presets.paper_3x3()``) to
    ``data`` by bounded least squares; see the module docstring for the statistics.

    ``sigma`` [1]: known standard deviation of the measured contraction; when omitted it is
    estimated from the residuals (needs more points than parameters).
    """
    p = presets.paper_3x3() if p is None else p
    names = tuple(dict.fromkeys(fit))
    if not names:
        raise ValueError("no parameter to fit; allowed: " + ", ".join(FITTABLE))
    for n in names:
        if n not in FITTABLE:
            raise ValueError(f"fit parameter {n!r} is unknown; allowed: {list(FITTABLE)}")
    N, P = len(data), len(names)
    if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma = {sigma!r} is out of range; allowed: (0, inf)")
    if N < P or (sigma is None and N == P):
        raise ValueError(f"{N} data point(s) for {P} fitted parameter(s): need more points than "
                         "parameters" + ("" if sigma is not None else
                                         " (or give the measurement sigma)"))
    _check_carry(p, data)
    start = np.array([float(getattr(p, n)) for n in names])
    lo, hi = np.array([bounds_for(p, n) for n in names]).T
    scale = np.where(start > 0, start, 1.0)
    x0 = np.clip(start, lo + 1e-9 * scale, hi - 1e-9 * scale) / scale

    def params_at(x) -> Params:
        return p.replace(**{n: float(v) for n, v in zip(names, x * scale, strict=True)})

    def resid(x):
        try:
            q = params_at(x)
        except ValueError:
            return np.full(N, PENALTY)
        return model_contraction(q, data, penalty=PENALTY) - data.contraction

    res = least_squares(resid, x0, bounds=(lo / scale, hi / scale), method="trf",
                        x_scale=1.0, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200 * P)
    r = res.fun
    dof = N - P
    if sigma is None:
        s2 = float(r @ r) / dof
        noise = f"s = sqrt(RSS/(N-P)) = {math.sqrt(s2):.3g} from the residuals"
    else:
        s2 = sigma * sigma
        noise = f"s = given measurement sigma {sigma:.3g}"
    J = res.jac * scale[None, :] ** -1            # d r / d value
    JTJ = J.T @ J
    try:
        cov = np.linalg.inv(JTJ) * s2
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(JTJ) * s2
        noise += " (J^T J singular: pseudo-inverse, parameters not identifiable)"
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return FitReport(params_at(res.x), names, res.x * scale, sd, corr, start,
                     float(math.sqrt(float(r @ r) / N)), N, dof, noise, bool(res.success),
                     str(res.message), int(res.nfev), label)


def calibrate_file(path: str, p: Params | None = None, fit=DEFAULT_FIT,
                   sigma: float | None = None, out: str | None = None) -> FitReport:
    """Read ``path``, fit, and write the fitted parameter set to ``out`` (Params.to_json)."""
    rep = calibrate(read_csv(path), p, fit, sigma, label=f"calibration to {path}")
    if out:
        rep.params.to_json(out)
    return rep


# ---------------------------------------------------------------------------------------------
# The two presets, side by side
# ---------------------------------------------------------------------------------------------

#: Fig. 16 headline: about 22 % contraction at 120 degC under 100 g. "About 22 %" is read as
#: 22 +- 1 % (one unit of the stated digit) for the uncertainty of the fitted value.
FIG16_POINT = (393.15, 0.1 * 9.80665, 0.22)
FIG16_SIGMA = 0.01


def uncalibrated_paper() -> Params:
    """UNCALIBRATED: the paper's 3x3 muscle with the documented defaults of
    ``presets.paper_3x3()`` (coil radius at the FEM spring index, 1.28 mm; bias 45 deg; coil
    angle 20 deg; thermal-torsion efficiency 1). Its Fig. 16 contraction is 15.6 %."""
    return presets.paper_3x3()


@lru_cache(maxsize=1)
def calibrated_fig16() -> tuple[Params, FitReport]:
    """CALIBRATED TO ONE HEADLINE NUMBER: ``paper_3x3`` with the coil radius (the one unstated
    geometric input, set by the mandrel in Sec. 2.3) fitted so that the contraction at 120 degC
    under 100 g is the paper's 22 %. Everything else as :func:`uncalibrated_paper`. One point,
    one parameter: the residual is zero and the uncertainty is the propagated 1 % reading
    uncertainty of "about 22 %". Not a validation: it matches the number it was fitted to."""
    T, F, c = FIG16_POINT
    data = make_data([T], [F], [c], source="Fig. 16 headline")
    rep = calibrate(data, presets.paper_3x3(), fit=("coil_radius",), sigma=FIG16_SIGMA,
                    label="paper_3x3 calibrated to Fig. 16 (22 % at 120 degC, 100 g): "
                          "coil_radius fitted")
    return rep.params, rep


def side_by_side() -> dict[str, Params]:
    """The two presets, labelled."""
    return {"paper_3x3 (uncalibrated, documented defaults)": uncalibrated_paper(),
            "paper_3x3_fig16 (coil_radius calibrated to 22 % at 120 degC, 100 g)":
                calibrated_fig16()[0]}
