"""Calibration of the unstated parameters to a measured isotonic heating curve.

Data: a CSV file with columns ``temperature`` [K], ``load`` [N], ``actuation_strain`` [1] (one
row per measurement; several loads allowed). ``actuation_strain`` is the actuation strain of
:class:`~tcp_muscle.model.coil.CoilState` and the FMU's output of that name:
(L(T_ref, F) - L(T, F)) / L(T_ref, F), positive when the muscle is shorter than its loaded
length at the parameter set's reference temperature. It is not the FMU's ``contraction``
((L0 - L) / L0 from the fabricated length L0). The column's former name ``contraction`` is
still read, with a warning saying it is taken as the actuation strain. Values are fractions:
a value above 1 (a strain in percent) is refused, values above 0.5 are warned about.

Fitted parameters (bounded; the paper does not state them): ``coil_radius`` and
``thermal_torsion_efficiency`` by default, optionally ``bias_angle`` and ``coil_angle``, with
the bounds of :mod:`tcp_muscle.identification.parameters`.

The fit is the shared core (:func:`tcp_muscle.identification.core.fit`): bounded least squares
on the residuals ``model - data`` (divided by ``sigma`` when given), uncertainties
``cov = (J^T J)^-1 s^2`` with ``s^2 = RSS / (N - P)``, or ``s = 1`` on residuals divided by a
given measurement sigma (then N >= P suffices), correlations, and the warnings of a parameter
on its bound, a correlation above 0.99 or a relative uncertainty above 50 %, printed with the
result and written in its output. A data point at which the model fails (overload, coil
contact, no convergence, a parameter set that fails validation) contributes a residual of
:data:`PENALTY` for that trial step.

Bad data raise ``ValueError`` with a one-line message naming the problem (the CLI maps it to
exit code 2).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from tcp_muscle.model import presets
from tcp_muscle.model.coil import T_MAX, T_MIN, coil_equilibrium
from tcp_muscle.model.errors import TCPModelError
from tcp_muscle.model.parameters import Params

from . import core
from .parameters import DEG, MECHANICAL, advice, bounds_for

DEFAULT_FIT = ("coil_radius", "thermal_torsion_efficiency")
FITTABLE = MECHANICAL
COLUMNS = ("temperature", "load", "actuation_strain")
#: the former name of the ``actuation_strain`` column, still read (with a warning)
OLD_COLUMN = "contraction"
#: an actuation strain above this is warned about (a TCP muscle strokes tens of percent) [1]
PLAUSIBLE_STRAIN = 0.5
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
    actuation_strain: np.ndarray
    notes: tuple[str, ...] = ()      # warnings about the data (reported with the fit)

    def __len__(self) -> int:
        return int(self.temperature.size)


def make_data(temperature, load, actuation_strain, source: str = "data",
              first_line: int | None = None, notes: tuple[str, ...] = ()) -> HeatingData:
    """Validate arrays and build :class:`HeatingData` (``ValueError`` on bad values).

    Errors name the row (1-based), or the file line when ``first_line`` (the line of the
    first data row) is given."""

    def where(i: int) -> str:
        return f"row {i + 1}" if first_line is None else f"line {i + first_line}"

    cols = {}
    for name, v in zip(COLUMNS, (temperature, load, actuation_strain), strict=True):
        try:
            a = np.asarray(v, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"{source}: column '{name}' holds non-numeric values") from None
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{source}: {where(bad[0])}, column '{name}' = {a[bad[0]]} is "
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
    e = cols["actuation_strain"]
    big = np.flatnonzero(np.abs(e) > 1.0)
    if big.size:
        v = e[big[0]]
        raise ValueError(f"{source}: {where(big[0])}, actuation_strain = {v:g} is above 1 in "
                         f"magnitude: the column is a fraction [1], not percent ({v:g} % is "
                         f"{v / 100:g})")
    notes = tuple(notes)
    if e.size and np.max(np.abs(e)) > PLAUSIBLE_STRAIN:
        notes += (f"{source}: actuation strains up to {np.max(np.abs(e)):g} [1]: above "
                  f"{PLAUSIBLE_STRAIN:g} is implausible for a TCP muscle; check that the column "
                  "is a fraction, not percent",)
    return HeatingData(T, F, e, notes)


def read_csv(path: str) -> HeatingData:
    """Read a heating-curve CSV (header row with the columns of :data:`COLUMNS`)."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"data file {path}: no such file")
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        # column names are matched regardless of case
        header = [h.strip().lower() for h in (reader.fieldnames or [])]
        reader.fieldnames = header
        names = dict(zip(COLUMNS, COLUMNS, strict=True))
        notes: tuple[str, ...] = ()
        if "actuation_strain" not in header and OLD_COLUMN in header:
            names["actuation_strain"] = OLD_COLUMN
            notes = (f"data file {path}: column '{OLD_COLUMN}' is read as the actuation strain "
                     "(L(T_ref, F) - L) / L(T_ref, F), not the FMU's contraction "
                     "(L0 - L) / L0; rename it 'actuation_strain'",)
        missing = [c for c in COLUMNS if names[c] not in header]
        if missing:
            raise ValueError(f"data file {path}: missing column(s) {missing}; need "
                             f"{list(COLUMNS)}, found {header}")
        rows = []
        for k, raw in enumerate(reader, start=2):
            rec = {(key or "").strip(): val for key, val in raw.items()}
            vals = []
            for c in (names[c] for c in COLUMNS):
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
                     first_line=2, notes=notes)


def write_csv(path: str, data: HeatingData) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for t, f, c in zip(data.temperature, data.load, data.actuation_strain, strict=True):
            w.writerow([repr(float(t)), repr(float(f)), repr(float(c))])


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


def model_actuation_strain(p: Params, data: HeatingData,
                           penalty: float | None = None) -> np.ndarray:
    """The model's actuation strain at every data point (warm-started along each load's
    curve).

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
                out[i], guess = data.actuation_strain[i] + penalty, None
    return out


# ---------------------------------------------------------------------------------------------
# Fit
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitReport:
    """Result of :func:`calibrate` (SI units, angles in radians).

    ``warnings`` holds the fit's identifiability warnings
    (:func:`tcp_muscle.identification.core.fit_warnings`, machine-readable), empty when the fit
    is well posed; ``notes`` what reading the data noticed (a renamed column, implausible
    strains).
    """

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
    warnings: tuple[core.FitWarning, ...] = ()
    notes: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        return dict(label=self.label, names=list(self.names), values=self.values.tolist(),
                    sigma=[float(x) if math.isfinite(x) else None for x in self.sigma],
                    correlation=[[float(x) if math.isfinite(x) else None for x in row]
                                 for row in self.correlation],
                    start=self.start.tolist(), rms=self.rms, n_points=self.n_points,
                    dof=self.dof, noise=self.noise, success=self.success,
                    message=self.message, nfev=self.nfev,
                    warnings=[w.as_dict() for w in self.warnings], notes=list(self.notes))

    def text(self) -> str:
        lines = []
        if self.label:
            lines.append(self.label)
        status = "converged" if self.success else "NOT converged"
        if self.warnings:
            status += f", with {len(self.warnings)} warning(s)"
        lines.append(f"fit of {len(self.names)} parameter(s) to {self.n_points} point(s): "
                     f"RMS residual {self.rms:.4g} (actuation strain, [1]); {self.noise}; "
                     f"{status} ({self.message}, {self.nfev} evaluations)")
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
        lines += [f"  NOTE: {n}" for n in self.notes]
        lines += [f"  {w.line()}" for w in self.warnings]
        return "\n".join(lines)


def _check_carry(p: Params, data: HeatingData) -> None:
    for F in np.unique(data.load):
        idx = np.flatnonzero(data.load == F)
        T = float(np.max(data.temperature[idx]))
        try:
            model_actuation_strain(p, HeatingData(data.temperature[idx], data.load[idx],
                                                  data.actuation_strain[idx]))
        except TCPModelError as e:
            raise ValueError(f"load = {F:g} N is outside the model's range for the starting "
                             f"parameters (up to {T:g} K): {type(e).__name__}: "
                             f"{str(e).split(';')[0]}") from None


def data_advice(names: tuple[str, ...], data: HeatingData) -> str:
    """The experiment that would determine ``names``, read against what ``data`` holds: the
    number (and span) of its loads and temperatures, so a curve that already has several loads
    is not told to add a second one."""
    text = advice(names)
    loads = np.unique(np.round(data.load, 9))
    temps = np.unique(np.round(data.temperature, 6))
    have = (f"the data hold {loads.size} load(s) ({loads[0]:g} to {loads[-1]:g} N) and "
            f"{temps.size} temperature(s) ({temps[0]:g} to {temps[-1]:g} K)")
    if "loads" in text and loads.size >= 2:
        return (f"{have}, and still do not separate them: loads further apart (a wider span, "
                "up to the capacity at the hottest temperature) or a stated value for one of "
                "them")
    if "temperatures" in text and temps.size >= 2 and "loads" not in text:
        return f"{have}; {text} (a wider temperature span)"
    return f"{have}; {text}" if text else ""


def calibrate(data: HeatingData, p: Params | None = None, fit=DEFAULT_FIT,
              sigma: float | None = None, label: str = "") -> FitReport:
    """Fit ``fit`` (names from :data:`FITTABLE`) of ``p`` (default ``presets.paper_3x3()``) to
    ``data`` with the shared fitting core; see the module docstring for the statistics and
    the warnings.

    ``sigma`` [1]: known standard deviation of the measured actuation strain; when omitted it
    is estimated from the residuals (needs more points than parameters).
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
        raise ValueError(f"sigma = {core.num(sigma)} is out of range; allowed: (0, inf)")
    if N < P or (sigma is None and N == P):
        raise ValueError(f"{N} data point(s) for {P} fitted parameter(s): need more points than "
                         "parameters" + ("" if sigma is not None else
                                         " (or give the measurement sigma)"))
    _check_carry(p, data)
    start = np.array([float(getattr(p, n)) for n in names])
    lo, hi = np.array([bounds_for(p, n) for n in names]).T
    weight = 1.0 if sigma is None else 1.0 / sigma

    def params_at(v) -> Params:
        return p.replace(**{n: float(x) for n, x in zip(names, v, strict=True)})

    def resid(v):
        try:
            q = params_at(v)
        except ValueError:
            return np.full(N, PENALTY * weight)
        return (model_actuation_strain(q, data, penalty=PENALTY) - data.actuation_strain) * weight

    res = core.fit(resid, names, start, lo, hi, sigma_known=sigma is not None,
                   advice=lambda n: data_advice(n, data), max_nfev=200 * P, tol=1e-12)
    r = res.residuals / weight
    noise = res.noise if sigma is None else f"s = given measurement sigma {sigma:.3g}"
    return FitReport(params_at(res.values), names, res.values, res.sigma, res.correlation,
                     start, float(math.sqrt(float(r @ r) / N)), N, res.dof, noise,
                     res.success, res.message, res.nfev, label,
                     res.warnings, tuple(data.notes))


def write_result(path: str | Path, rep: FitReport) -> Path:
    """Write the fitted parameter set, loadable by ``--params`` (``Params.from_json`` reads
    the ``params`` entry), with the fit's summary and warnings beside it."""
    path = Path(path)
    doc = dict(params=rep.params.to_dict(), calibration=rep.as_dict())
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def calibrate_file(path: str, p: Params | None = None, fit=DEFAULT_FIT,
                   sigma: float | None = None, out: str | None = None) -> FitReport:
    """Read ``path``, fit, and write the result to ``out`` (:func:`write_result`)."""
    rep = calibrate(read_csv(path), p, fit, sigma, label=f"calibration to {path}")
    if out:
        write_result(out, rep)
    return rep


# ---------------------------------------------------------------------------------------------
# The two presets, side by side
# ---------------------------------------------------------------------------------------------

#: Fig. 16 headline: about 22 % actuation strain at 120 degC under 100 g. "About 22 %" is read as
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
    geometric input, set by the mandrel in Sec. 2.3) fitted so that the actuation strain at
    120 degC under 100 g is the paper's 22 %. Everything else as :func:`uncalibrated_paper`.
    One point, one parameter: the residual is zero and the uncertainty is the propagated 1 % reading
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
