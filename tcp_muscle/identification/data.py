"""Measured time series of a muscle on a test bench: reading and validating one run.

A run is a CSV file with a header row and the columns

=============  ====  ========  =================================================================
column         unit  required  meaning
=============  ====  ========  =================================================================
time           s     yes       sample time, strictly increasing
P_heat         W     yes (*)   heating power, held from this sample to the next (zero-order hold)
voltage (V)    V     (*)       terminal voltage of the heater
current (I)    A     (*)       heater current
resistance (R) Ohm   no        measured heater resistance (a blank cell: not measured there)
length         m     yes       measured coil length at this sample
T              K     no        measured muscle temperature (thermocouple)
F_load         N     no        hanging load (or a constant ``load`` argument, ``--load``)
T_amb          K     no        ambient temperature (or a constant ``ambient``, ``--ambient``)
=============  ====  ========  =================================================================

(*) ``P_heat``, or two of ``voltage``, ``current`` and ``resistance``: without a ``P_heat``
column the heating power is computed (``voltage x current``, ``voltage^2 / resistance`` or
``current^2 x resistance``) and a note says so. The measured resistance, an output the fit can
use (``R_ref``, ``alpha_R``, ``R_contraction``), is the ``resistance`` column, else
``voltage / current`` (or ``voltage^2 / P_heat``, ``P_heat / current^2``) at the samples where
both factors exceed :data:`SENSE_NOISE_FACTOR` times their noise (no current, no resistance
reading), with a note. Column names are matched regardless of
case (``Length``, ``t_AMB``; ``V``, ``I`` and ``R`` are the short names of the electrical
columns). A header may carry its unit in brackets (``length [m]``); an
unambiguous other unit of the same quantity is converted to SI with a note (:data:`CONVERT`:
``length [mm]``, ``T [degC]``, ``time [ms]``, ``P_heat [mW]``, ``R [mOhm]`` ...); any other unit
is refused.
A unit may also be a suffix (``time_s``, ``P_heat_W``, ``length_m``, ``T_K``, ``R_Ohm``: the
names the project's own writers use). A missing sample (a blank cell, ``nan``) drops its row,
with a note counting them (the power before a gap holds over it). A file whose time goes back
to its first time stamp holds several runs (:func:`read_runs`).
Rows with the same time stamp are a step at that time: the last row's power holds from it,
the measurements of those rows are averaged (a note says how many). Errors are ``ValueError``
with one line naming the file, the line, the column with its unit and the allowed range; the
command line maps them to exit code 2.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tcp_muscle.model.coil import T_MAX, T_MIN

#: column -> unit
UNITS = {"time": "s", "P_heat": "W", "length": "m", "T": "K", "F_load": "N", "T_amb": "K",
         "voltage": "V", "current": "A", "resistance": "Ohm"}
REQUIRED = ("time", "P_heat", "length")
#: column -> {unit as written: (factor, offset)}: SI value = factor * value + offset
CONVERT = {
    "time": {"ms": (1e-3, 0.0), "min": (60.0, 0.0), "h": (3600.0, 0.0)},
    "P_heat": {"mW": (1e-3, 0.0), "kW": (1e3, 0.0)},
    "voltage": {"mV": (1e-3, 0.0)},
    "current": {"mA": (1e-3, 0.0)},
    "resistance": {"mOhm": (1e-3, 0.0), "kOhm": (1e3, 0.0), "ohm": (1.0, 0.0), "Ω": (1.0, 0.0),
                   "mΩ": (1e-3, 0.0), "kΩ": (1e3, 0.0)},
    "length": {"mm": (1e-3, 0.0), "cm": (1e-2, 0.0), "um": (1e-6, 0.0), "µm": (1e-6, 0.0)},
    "F_load": {"mN": (1e-3, 0.0)},
    "T": {"degC": (1.0, 273.15), "°C": (1.0, 273.15), "C": (1.0, 273.15)},
    "T_amb": {"degC": (1.0, 273.15), "°C": (1.0, 273.15), "C": (1.0, 273.15)},
}
#: short names of the electrical columns (matched regardless of case, like every name)
ALIASES = {"v": "voltage", "i": "current", "r": "resistance"}
_CANON = {c.lower(): c for c in UNITS} | ALIASES
#: a resistance is read from voltage and current only where both exceed this many times their
#: noise (relative error of the reading below about 7 %) [1]
SENSE_NOISE_FACTOR = 20.0
#: fewest samples a run may have
MIN_SAMPLES = 10


@dataclass(frozen=True)
class Run:
    """One measured run (arrays of equal length, SI units).

    ``P_heat[k]`` is held over ``[time[k], time[k+1])``; ``length[k]``, ``T[k]`` are measured
    at ``time[k]`` under the load ``F_load[k]`` and ambient ``T_amb[k]``. ``T`` is ``None``
    when the run has no temperature column. ``R`` [Ohm] is the measured heater resistance at
    the samples ``R_at`` (indices into ``time``; both ``None`` when the run carries no
    resistance reading).
    """

    name: str
    time: np.ndarray
    P_heat: np.ndarray
    length: np.ndarray
    F_load: np.ndarray
    T_amb: np.ndarray
    T: np.ndarray | None = None
    notes: tuple[str, ...] = ()
    R: np.ndarray | None = None
    R_at: np.ndarray | None = None
    time_unit_given: bool = True

    def __len__(self) -> int:
        return int(self.time.size)

    @property
    def power_changes(self) -> int:
        """Number of samples at which the heating power changes."""
        return int(np.count_nonzero(np.diff(self.P_heat) != 0.0))


def _header(raw: str, source: str) -> tuple[str, float, float, str]:
    """Column name (canonical case), the factor and offset to SI, and a note on a
    conversion ('' when none)."""
    m = re.fullmatch(r"\s*([A-Za-z_]+)\s*(?:\[\s*([^\]]*?)\s*\])?\s*", raw or "")
    if not m:
        return (raw or "").strip(), 1.0, 0.0, ""
    name, unit = _CANON.get(m.group(1).lower(), m.group(1)), m.group(2)
    if unit is None and name not in UNITS and "_" in name:
        # the unit as a suffix, as the project's own writers name columns (time_s, T_K)
        base, suffix = name.rsplit("_", 1)
        canon = _CANON.get(base.lower())
        if canon is not None and (suffix == UNITS[canon] or suffix in CONVERT.get(canon, {})):
            name, unit = canon, suffix
    if unit is None or name not in UNITS or unit == UNITS[name]:
        return name, 1.0, 0.0, ""
    conv = CONVERT.get(name, {})
    if unit not in conv:
        hint = ("; a load is a force: give it in N (mass x 9.80665 m/s2)"
                if name == "F_load" and unit in ("g", "kg") else "")
        allowed = [UNITS[name], *conv]
        raise ValueError(f"{source}: column {raw.strip()!r} is in {unit!r}; {name} must be in "
                         f"one of {allowed}{hint}")
    k, off = conv[unit]
    if k == 1.0 and off == 0.0:          # another spelling of the SI unit
        return name, 1.0, 0.0, ""
    how = f"x {k:g}" if off == 0 else f"+ {off:g}"
    return name, k, off, (f"{source}: column {raw.strip()!r} converted from {unit} to "
                          f"{UNITS[name]} ({how})")


def make_run(name: str, time, P_heat, length, F_load=None, T_amb=None, T=None, *,
             voltage=None, current=None, resistance=None,
             load: float | None = None, ambient: float | None = None,
             first_line: int | None = None, source: str | None = None,
             notes: tuple[str, ...] = ()) -> Run:
    """Validate arrays (and the constant ``load`` [N] / ``ambient`` [K] when a column is
    missing) and build a :class:`Run`; ``ValueError`` with one line on bad values.

    ``P_heat`` may be ``None`` when two of ``voltage`` [V], ``current`` [A] and ``resistance``
    [Ohm] give it; the resistance reading comes from them (module docstring; ``nan`` in
    ``resistance``: not measured at that sample). Errors start with ``source`` (default
    ``name``) and name the row (1-based), or the file line when ``first_line`` (the line of the
    first data row) is given. Rows sharing a time stamp are merged into a step (module
    docstring), with a note.
    """
    label, name = name, (source or name)

    rows_at = np.arange(0)          # file row of each kept sample (after dropping gaps)

    def where(i: int) -> str:
        j = int(rows_at[i]) if i < rows_at.size else i
        return f"row {j + 1}" if first_line is None else f"line {j + first_line}"

    cols: dict[str, np.ndarray] = {}
    given = dict(time=time, P_heat=P_heat, length=length, F_load=F_load, T_amb=T_amb, T=T,
                 voltage=voltage, current=current, resistance=resistance)
    for col, v in given.items():
        if v is None:
            continue
        try:
            a = np.asarray(v, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"{name}: column '{col}' [{UNITS[col]}] holds non-numeric "
                             "values") from None
        bad = np.flatnonzero(np.isinf(a))
        if bad.size:
            raise ValueError(f"{name}: {where(bad[0])}, column '{col}' = {a[bad[0]]} "
                             f"{UNITS[col]} is not a finite number")
        cols[col] = a
    n = {k: v.size for k, v in cols.items()}
    if len(set(n.values())) != 1:
        raise ValueError(f"{name}: columns have different lengths {n}")
    rows_at = np.arange(cols["time"].size)
    # a missing sample (nan, a blank cell) is skipped: the row is dropped, so the power before
    # it holds over the gap (a blank resistance cell only means: not measured there)
    gap = {c: np.isnan(v) for c, v in cols.items() if c != "resistance"}
    drop = np.any(list(gap.values()), axis=0)
    if np.any(drop):
        keep = ~drop
        what = ", ".join(f"{int(g.sum())} in {c}" for c, g in gap.items() if g.any())
        notes = tuple(notes) + (f"{name}: {int(drop.sum())} row(s) with a missing value "
                                f"(nan or blank: {what}) skipped, first at "
                                f"{where(int(np.flatnonzero(drop)[0]))}; the power before a "
                                "gap holds over it",)
        cols = {c: v[keep] for c, v in cols.items()}
        rows_at = rows_at[keep]
    N = cols["time"].size
    if N < MIN_SAMPLES:
        raise ValueError(f"{name}: {N} sample(s); a run needs at least {MIN_SAMPLES}")
    notes = tuple(notes)
    notes += _electrical(cols, name, where)
    for col, const, flag, unit in (("F_load", load, "--load", "N"),
                                   ("T_amb", ambient, "--ambient", "K")):
        if col in cols and const is not None:
            raise ValueError(f"{name}: has a column '{col}' and {flag} {_show(const)} {unit} was "
                             "given; use one of them")
        if col not in cols:
            if const is None:
                raise ValueError(f"{name}: no column '{col}' [{unit}]; add it or give a "
                                 f"constant {flag} [{unit}]")
            if not (isinstance(const, (int, float)) and math.isfinite(const)):
                raise ValueError(f"{flag} {_show(const)} {unit} is not a finite number")
            cols[col] = np.full(N, float(const))
    t = cols["time"]
    dec = np.flatnonzero(np.diff(t) < 0.0)
    if dec.size:
        i = int(dec[0]) + 1
        raise ValueError(f"{name}: {where(i)}, time = {t[i]:.10g} s is before the previous "
                         f"sample's {t[i - 1]:.10g} s; time must be increasing (repeat a time "
                         "stamp for a step)")
    same = np.flatnonzero(np.diff(t) == 0.0)
    if same.size:
        cols, merged = _merge_repeated(cols)
        t = cols["time"]
        notes += (f"{name}: {same.size} repeated time stamp(s) read as power steps at those "
                  f"times ({merged} rows merged; the last row's power holds from there, the "
                  "measurements are averaged)",)
        if t.size < MIN_SAMPLES:
            raise ValueError(f"{name}: {t.size} distinct time(s); a run needs at least "
                             f"{MIN_SAMPLES}")
        N = t.size

    def check(col: str, ok: np.ndarray, allowed: str, hint: str = "") -> None:
        bad = np.flatnonzero(~ok)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name}: {where(i)}, {col} = {cols[col][i]:g} {UNITS[col]} is out "
                             f"of range; allowed: {allowed}{hint}")

    check("P_heat", cols["P_heat"] >= 0.0, "[0, inf) W (heating power)")
    check("length", cols["length"] > 0.0, "(0, inf) m")
    check("F_load", cols["F_load"] >= 0.0, "[0, inf) N (a hanging load pulls)")
    for col in ("T", "T_amb"):
        if col in cols:
            check(col, (cols[col] >= T_MIN) & (cols[col] <= T_MAX),
                  f"[{T_MIN}, {T_MAX}] K", " (temperatures are in kelvin)")
    R, R_at = None, None
    if "resistance" in cols:
        R_at = np.flatnonzero(np.isfinite(cols["resistance"]))
        R = cols["resistance"][R_at]
    return Run(label, t, cols["P_heat"], cols["length"], cols["F_load"], cols["T_amb"],
               cols.get("T"), notes, R, R_at)


def _electrical(cols: dict[str, np.ndarray], name: str, where) -> tuple[str, ...]:
    """Complete ``cols`` in place with ``P_heat`` (when absent) and the ``resistance`` reading
    from the electrical columns (module docstring); return the notes saying what was
    computed."""
    V, Cur, R = cols.pop("voltage", None), cols.pop("current", None), cols.get("resistance")
    notes: list[str] = []
    if R is not None:
        bad = np.flatnonzero(np.isfinite(R) & ~(R > 0.0))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name}: {where(i)}, resistance = {R[i]:g} Ohm is out of range; "
                             "allowed: (0, inf) Ohm (a blank cell: not measured)")
    if "P_heat" not in cols:
        if V is not None and Cur is not None:
            cols["P_heat"], how = V * Cur, "voltage x current"
        elif R is not None and (V is not None or Cur is not None):
            gap = np.flatnonzero(~np.isfinite(R))
            if gap.size:
                raise ValueError(f"{name}: {where(int(gap[0]))}, resistance is blank; without "
                                 "P_heat the heating power from the resistance needs it at "
                                 "every sample")
            if V is not None:
                cols["P_heat"], how = V * V / R, "voltage^2 / resistance"
            else:
                assert Cur is not None
                cols["P_heat"], how = Cur * Cur * R, "current^2 x resistance"
        else:
            have = [c for c, x in (("voltage", V), ("current", Cur), ("resistance", R))
                    if x is not None]
            raise ValueError(f"{name}: no column 'P_heat' [W]; give it, or two of voltage "
                             f"[V], current [A] and resistance [Ohm] (found {have or 'none'})")
        # under a held voltage (or current) the power changes with the resistance during a
        # sample interval: its mean over the interval is the trapezoid of the two readings,
        # except where the drive switches (both the voltage and the current step by more than
        # SENSE_NOISE_FACTOR times their noise): the power before the switch holds to it
        P = cols["P_heat"]
        held = [np.abs(np.diff(x)) <= _jump(x) for x in (V, Cur) if x is not None]
        smooth = np.any(held, axis=0)       # the voltage or the current held: no switch
        cols["P_heat"] = np.r_[np.where(smooth, 0.5 * (P[:-1] + P[1:]), P[:-1]), P[-1]]
        notes.append(f"{name}: no P_heat column: the heating power is computed as {how}, "
                     "averaged over each sample interval where the drive does not switch "
                     f"(trapezoid; {int((~smooth).sum())} switch(es) held from the sample "
                     "before)")
        neg = cols["P_heat"] < 0.0
        if np.any(neg):        # opposite signs of V and I: the noise of a reading at zero
            notes.append(f"{name}: {int(neg.sum())} sample(s) with a computed power below 0 "
                         f"(down to {float(cols['P_heat'].min()):.3g} W: opposite signs of "
                         "voltage and current) read as 0 W")
            cols["P_heat"] = np.where(neg, 0.0, cols["P_heat"])
    if R is None:
        P = cols["P_heat"]
        pairs = [(V, Cur, V / np.where(Cur != 0.0, Cur, 1.0) if V is not None and Cur is not None
                  else None, "voltage / current"),
                 (V, P, None if V is None else V * V / np.where(P > 0.0, P, 1.0),
                  "voltage^2 / P_heat"),
                 (P, Cur, None if Cur is None else P / np.where(Cur != 0.0, Cur * Cur, 1.0),
                  "P_heat / current^2")]
        for a, b, ratio, how in pairs:
            if a is None or b is None or ratio is None:
                continue
            ok = (_sensed(a) & _sensed(b)) & (ratio > 0.0)
            cols["resistance"] = np.where(ok, ratio, np.nan)
            notes.append(f"{name}: the resistance is read as {how} at {int(ok.sum())} of "
                         f"{ok.size} samples (where both exceed {SENSE_NOISE_FACTOR:g}x their "
                         "noise)")
            break
    return tuple(notes)


#: how the heating power behaves between two samples (:func:`intersample`)
INTERSAMPLE = ("zoh", "foh", "switch-unknown")


def intersample(run: Run, mode: str) -> Run:
    """``run`` with the power of each sample interval as declared by ``mode``.

    * ``"zoh"``: the logged power holds from its sample to the next (as logged; unchanged).
    * ``"switch-unknown"``: the power switched at an unknown instant within the interval
      whose two samples differ (a relay or PWM not synchronised with the logger): the
      interval gets the mean of its two samples, the expected power for a switch instant
      uniform over the interval; the model's response to it is that to the switch at the
      interval's middle, exact to first order in ``h / tau``. Intervals without a change
      are unchanged.
    * ``"foh"``: the power varies linearly between samples (a held voltage heating a
      resistance that changes with temperature): each interval gets the mean of its two
      samples (trapezoid), except where the power switches (a step above
      :data:`SENSE_NOISE_FACTOR` times its noise, or times the median change between
      samples), where the power before the switch holds.

    A note says how many intervals changed.
    """
    if mode not in INTERSAMPLE:
        raise ValueError(f"intersample = {mode!r} is unknown; allowed: {list(INTERSAMPLE)}")
    P = run.P_heat
    if mode == "zoh" or P.size < 2:
        return run
    step = np.abs(np.diff(P))
    mean = 0.5 * (P[:-1] + P[1:])
    if mode == "switch-unknown":
        change = step > 0.0
        how = "switched at an unknown instant within the interval: its two samples' mean"
    else:
        # a switch: a step above SENSE_NOISE_FACTOR times the noise, or times the typical
        # (median) change between samples of a smooth, noise-free log
        typical = float(np.median(step[step > 0])) if np.any(step > 0) else 0.0
        change = (step <= max(_jump(P), SENSE_NOISE_FACTOR * typical)) & (step > 0.0)
        how = ("varying linearly between samples: the trapezoid, the power before a switch "
               "held")
    new = np.r_[np.where(change, mean, P[:-1]), P[-1]]
    note = (f"{run.name}: intersample {mode}: {int(change.sum())} of {P.size - 1} sample "
            f"interval(s) get the power {how}")
    return replace(run, P_heat=new, notes=run.notes + (note,))


def _jump(x: np.ndarray) -> float:
    """The step of ``x`` between samples above which it counts as a switch of the drive:
    :data:`SENSE_NOISE_FACTOR` times its noise."""
    return max(SENSE_NOISE_FACTOR * noise_estimate(x), 1e-9 * float(np.max(np.abs(x),
                                                                            initial=0.0)))


def _sensed(x: np.ndarray) -> np.ndarray:
    """Where ``|x|`` exceeds :data:`SENSE_NOISE_FACTOR` times its noise (and is not zero)."""
    a = np.abs(x)
    floor = max(SENSE_NOISE_FACTOR * noise_estimate(x), 1e-9 * float(np.max(a, initial=0.0)))
    return (a > floor) & (a > 0.0)


def _show(x: object) -> str:
    """A plain number (``4``, not ``np.float64(4.0)``), or the repr of anything else."""
    return f"{float(x):g}" if isinstance(x, (int, float, np.number)) else repr(x)


def _merge_repeated(cols: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """One sample per distinct time: the last row's power, the mean of the other columns."""
    t = cols["time"]
    first = np.r_[True, np.diff(t) != 0.0]
    group = np.cumsum(first) - 1
    count = np.bincount(group)
    out = {}
    for c, v in cols.items():
        if c == "P_heat":
            last = np.r_[np.flatnonzero(first)[1:] - 1, t.size - 1]
            out[c] = v[last]
        elif c == "resistance":             # blank (nan): not measured in that row
            ok = np.isfinite(v)
            k = np.bincount(group, weights=ok.astype(float), minlength=count.size)
            total = np.bincount(group, weights=np.where(ok, v, 0.0), minlength=count.size)
            out[c] = np.where(k > 0, total / np.where(k > 0, k, 1.0), np.nan)
        else:
            out[c] = np.bincount(group, weights=v) / count
    return out, int(t.size - count.size)


def read_run(path: str | Path, load: float | None = None, ambient: float | None = None,
             coil_length: float | None = None) -> Run:
    """Read one run from a CSV file (columns in the module table); a file holding several
    runs (:func:`read_runs`) is refused."""
    runs = read_runs(path, load, ambient, coil_length)
    if len(runs) > 1:
        raise ValueError(f"data file {path}: holds {len(runs)} runs (the time starts again); "
                         "read it with read_runs")
    return runs[0]


#: names of a column of the contraction measured from the fabricated length (``track.csv``)
CONTRACTION = ("contraction_measured",)


def read_runs(path: str | Path, load: float | None = None, ambient: float | None = None,
              coil_length: float | None = None) -> list[Run]:
    """Read the runs of a CSV file (columns in the module table).

    A file in which the time goes back to (or before) its first time stamp holds several runs
    one after the other (``step_response.csv``: one per step level); each is a run named
    ``path[k]``, with a note. Without a ``length`` column, a ``contraction_measured`` [1]
    column (``track.csv``) gives the length ``coil_length (1 - contraction)`` [m] at the
    fabricated ``coil_length`` [m] of the parameter set, with a note. A column given twice
    that the fit does not need (``voltage`` or ``current`` when ``P_heat`` and
    ``resistance`` are given) is ignored, with a note.
    """
    path = Path(path)
    source = f"data file {path}"
    if not path.is_file():
        raise FileNotFoundError(f"--data {str(path)!r}: no such file")
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            head = next(reader)
        except StopIteration:
            raise ValueError(f"{source}: empty file (need a header row with "
                             f"{list(REQUIRED)})") from None
        parsed = [_header(h, source) for h in head]
        header = [h[0] for h in parsed]
        notes = tuple(h[3] for h in parsed if h[3])
        dup = sorted({h for h in header if header.count(h) > 1 and h in UNITS})
        unneeded = [c for c in dup if c in ("voltage", "current")
                    and "P_heat" in header and "resistance" in header]
        if unneeded:
            notes += (f"{source}: column(s) {unneeded} appear more than once and are not "
                      "needed (P_heat and resistance are given): ignored",)
            header = ["" if h in unneeded else h for h in header]
            dup = [c for c in dup if c not in unneeded]
        if dup:
            raise ValueError(f"{source}: column(s) {dup} appear more than once (names are "
                             "read regardless of case)")
        contraction = None
        if "length" not in header:
            lower = [h.strip().lower() for h in head]
            contraction = next((lower.index(c) for c in CONTRACTION if c in lower), None)
            if contraction is not None and coil_length is None:
                raise ValueError(f"{source}: no column 'length' [m]; its column "
                                 f"{head[contraction]!r} gives the length only with the "
                                 "fabricated coil_length of the parameter set")
            if contraction is not None:
                header[contraction] = "length"
                notes += (f"{source}: no length column: the length is "
                          f"coil_length x (1 - {head[contraction].strip()}) with the "
                          f"parameter set's coil_length = {coil_length:g} m",)
        electric = "P_heat" not in header and len({"voltage", "current", "resistance"}
                                                   & set(header)) >= 2
        missing = [c for c in REQUIRED if c not in header and not (c == "P_heat" and electric)]
        if missing:
            raise ValueError(f"{source}: missing column(s) {missing}; need "
                             + ", ".join(f"{c} [{UNITS[c]}]" for c in REQUIRED)
                             + " (or two of voltage [V], current [A] and resistance [Ohm] for "
                             f"P_heat), found {header}")
        use = {c: header.index(c) for c in UNITS if c in header}
        rows, lines = [], []
        for k, raw in enumerate(reader, start=2):
            if not raw or all(not x.strip() for x in raw):
                continue
            vals = []
            for c, j in use.items():
                text = raw[j].strip() if j < len(raw) else ""
                if not text:
                    vals.append(math.nan)          # a missing sample (a blank cell)
                    continue
                try:
                    vals.append(float(text))
                except ValueError:
                    raise ValueError(f"{source}: line {k}, column '{c}' [{UNITS[c]}] = "
                                     f"{text!r} is not a number") from None
                if math.isinf(vals[-1]):
                    raise ValueError(f"{source}: line {k}, column '{c}' [{UNITS[c]}] = "
                                     f"{text!r} is not a finite number")
            rows.append(vals)
            lines.append(k)
    if not rows:
        raise ValueError(f"{source}: no data rows")
    a = np.array(rows, dtype=float)
    data = {c: parsed[use[c]][1] * a[:, i] + parsed[use[c]][2] for i, c in enumerate(use)}
    if contraction is not None:
        assert coil_length is not None
        data["length"] = coil_length * (1.0 - a[:, list(use).index("length")])
    unit_given = head[use["time"]].strip().lower() != "time"     # "time [s]", "time_s"
    # the time going back to (or before) the first time stamp starts another run
    t = data["time"]
    ok_t = np.isfinite(t)
    starts = [0]
    t_first = t[0]
    for i in range(1, t.size):
        if ok_t[i] and math.isfinite(t_first) and t[i] <= t_first and np.nanmax(
                t[starts[-1]:i], initial=-math.inf) > t_first:
            starts.append(i)
        if i == starts[-1]:
            t_first = t[i]
    bounds = starts + [t.size]
    out = []
    for k in range(len(starts)):
        sl = slice(bounds[k], bounds[k + 1])
        label = str(path) if len(starts) == 1 else f"{path}[{k + 1}]"
        more = notes if len(starts) == 1 else notes + (
            f"{source}: holds {len(starts)} runs (the time starts again); {label} is run "
            f"{k + 1}, from line {lines[bounds[k]]}",)
        run = make_run(label, data["time"][sl], _part(data.get("P_heat"), sl),
                       data["length"][sl], _part(data.get("F_load"), sl),
                       _part(data.get("T_amb"), sl), _part(data.get("T"), sl),
                       voltage=_part(data.get("voltage"), sl),
                       current=_part(data.get("current"), sl),
                       resistance=_part(data.get("resistance"), sl), load=load,
                       ambient=ambient, first_line=lines[bounds[k]],
                       source=source if len(starts) == 1 else f"{source} (run {k + 1})",
                       notes=more)
        out.append(replace(run, time_unit_given=unit_given))
    return out


def _part(a: np.ndarray | None, sl: slice) -> np.ndarray | None:
    return None if a is None else a[sl]


def write_run(path: str | Path, run: Run) -> None:
    """Write ``run`` as a CSV file :func:`read_run` reads (headers with units)."""
    cols = ["time", "P_heat", "length", "F_load", "T_amb"] + (["T"] if run.T is not None else [])
    arrays = [getattr(run, c) for c in cols]
    if run.R is not None and run.R_at is not None:
        cols.append("resistance")            # blank where not measured
        R = np.full(len(run), np.nan)
        R[run.R_at] = run.R
        arrays.append(R)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([f"{c} [{UNITS[c]}]" for c in cols])
        for row in zip(*arrays, strict=True):
            w.writerow([repr(float(x)) if math.isfinite(x) else "" for x in row])


def noise_estimate(y: np.ndarray) -> float:
    """Standard deviation of white measurement noise on a smooth signal [unit of ``y``].

    From second differences ``d_k = y_{k+1} - 2 y_k + y_{k-1}`` (variance ``6 s^2`` for white
    noise; a smooth signal sampled fast adds almost nothing), with the median absolute
    deviation so that the few kinks at input steps do not count.
    """
    y = np.asarray(y, dtype=float)
    if y.size < 5:
        return 0.0
    d = y[2:] - 2.0 * y[1:-1] + y[:-2]
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.482602218505602 * mad / math.sqrt(6.0)
