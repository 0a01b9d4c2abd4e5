"""Settings shared by the controllers: keyword overrides applied to a copy of a settings
dataclass, the sample-time range and the default heating-power limit."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, TypeVar

from tcp_muscle.model import Params, thermal

if TYPE_CHECKING:
    from _typeshed import DataclassInstance  # the protocol every dataclass satisfies

S = TypeVar("S", bound="DataclassInstance")

#: the controllers' longest sample time [s] (the blocked MPC grid and the EKF assume it)
DT_MAX = 0.2
#: default heating-power limit: this multiple of the power that holds T_max in steady state
P_MAX_FACTOR = 1.5


def check_sample_time(dt: float) -> float:
    """``dt`` [s] as a float, or ``ValueError`` naming it and the allowed range (0, DT_MAX]."""
    if not (isinstance(dt, (int, float)) and 0 < dt <= DT_MAX + 1e-12):
        raise ValueError(f"dt = {dt!r} s is out of range; allowed: (0, {DT_MAX:g}] s")
    return float(dt)


def default_power_limit(params: Params, T_max: float, T_amb: float) -> float:
    """The default heating-power limit [W]: ``P_MAX_FACTOR`` times the power holding ``T_max``
    [K] in steady state at ambient ``T_amb`` [K] (headroom to heat up fast, bounded)."""
    return P_MAX_FACTOR * float(thermal.power_for_temperature(params, T_max, T_amb))


def with_overrides(settings: S, overrides: dict[str, Any], what: str) -> S:
    """A copy of the ``settings`` dataclass with ``overrides`` applied; an unknown key raises
    ``ValueError`` naming it and the allowed ones (``what`` names the settings, e.g. "MPC")."""
    names = {f.name for f in dataclasses.fields(settings)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {what} setting {unknown[0]!r}; allowed: {sorted(names)}")
    return dataclasses.replace(settings, **overrides)


@dataclasses.dataclass(frozen=True)
class Range:
    """What a settings field allows: ``kind`` "number" (finite; ``lo``/``hi`` bounds,
    ``lo_open`` for > lo), "int" (>= ``lo``), "bool", "choice" (one of ``choices``) or
    "intervals" (a non-empty sequence of finite numbers > 0); ``optional``: None allowed."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    unit: str = ""
    optional: bool = False
    choices: tuple[str, ...] = ()

    def allowed(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        if self.kind == "bool":
            return "true or false"
        if self.kind == "choice":
            return ", ".join(self.choices)
        if self.kind == "intervals":
            return f"a non-empty list of intervals > 0{u}"
        if self.kind == "int":
            return f"an integer >= {self.lo:g}"
        lo = "(-inf" if self.lo is None else f"{'(' if self.lo_open else '['}{self.lo:g}"
        hi = "inf)" if self.hi is None else f"{self.hi:g}]"
        return f"{lo}, {hi}{u}" + (" or None" if self.optional else "")


def _finite_number(v: Any) -> bool:
    import math
    import numbers

    return (isinstance(v, numbers.Real) and not isinstance(v, bool)
            and type(v).__name__ != "bool_" and math.isfinite(float(v)))


def check_fields(settings: Any, ranges: dict[str, Range]) -> None:
    """``ValueError`` naming the first field of ``settings`` outside its :class:`Range`:
    ``"name = value unit is out of range; allowed: ..."`` (type, range, shape)."""
    import numpy as np

    for name, r in ranges.items():
        v = getattr(settings, name)
        if v is None and r.optional:
            continue
        if r.kind == "bool":
            ok = isinstance(v, (bool, np.bool_))
        elif r.kind == "choice":
            ok = isinstance(v, str) and v in r.choices
        elif r.kind == "int":
            ok = bool(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
                      and (r.lo is None or v >= r.lo))
        elif r.kind == "intervals":
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                a = np.zeros(0)
            ok = (not isinstance(v, (str, bytes)) and a.ndim == 1 and a.size > 0
                  and bool(np.all(np.isfinite(a) & (a > 0))))
        else:
            ok = _finite_number(v) and not (
                (r.lo is not None and (v <= r.lo if r.lo_open else v < r.lo))
                or (r.hi is not None and v > r.hi))
        if not ok:
            u = f" {r.unit}" if r.unit and _finite_number(v) else ""
            raise ValueError(f"{name} = {v!r}{u} is out of range; allowed: {r.allowed()}")


#: the fields of :class:`~tcp_muscle.controllers.mpc.MPCSettings` and what each allows
#: (``dt`` is checked by :func:`check_sample_time`)
MPC_RANGES: dict[str, Range] = {
    "grid": Range("intervals", unit="s", optional=True),
    "T_max": Range("number", lo=0.0, lo_open=True, unit="K"),
    "T_margin": Range("number", lo=0.0, unit="K"),
    "P_max": Range("number", lo=0.0, lo_open=True, unit="W", optional=True),
    "slew": Range("number", lo=0.0, lo_open=True, unit="W/s", optional=True),
    "y_scale": Range("number", lo=0.0, lo_open=True),
    "w_du": Range("number", lo=0.0),
    "rho": Range("number", lo=0.0),
    "solver": Range("choice", choices=("gn", "c", "sqpmethod", "ipopt")),
    "max_iter": Range("int", lo=1),
    "qp": Range("choice", choices=("qpoases", "daqp")),
    "tol": Range("number", lo=0.0, lo_open=True),
    "T_amb": Range("number", lo=0.0, lo_open=True, unit="K"),
}

_POS = Range("number", lo=0.0, lo_open=True)
_NONNEG = Range("number", lo=0.0)
_BOOL = Range("bool")

#: the fields of :class:`~tcp_muscle.controllers.estimator.EKFSettings` and what each allows
#: (``dt`` by :func:`check_sample_time`, ``consistency_alpha`` by the monitor)
EKF_RANGES: dict[str, Range] = {
    "sigma_length": Range("number", lo=0.0, lo_open=True, unit="m"),
    "sigma_T_meas": Range("number", lo=0.0, lo_open=True, unit="K"),
    "q_T": Range("number", lo=0.0, unit="K"), "q_F": Range("number", lo=0.0, unit="N"),
    "q_d": Range("number", lo=0.0, unit="W"), "q_T_rel": _NONNEG,
    "P0_T": Range("number", lo=0.0, lo_open=True, unit="K"),
    "P0_F": Range("number", lo=0.0, lo_open=True, unit="N"),
    "P0_d": Range("number", lo=0.0, lo_open=True, unit="W"),
    "use_temperature": _BOOL, "use_resistance": _BOOL,
    "sigma_R_meas": Range("number", lo=0.0, lo_open=True, unit="Ohm"),
    "calibrate_R_ref": _BOOL,
    "gate_sigma": _NONNEG, "huber_k": _POS, "gate_persist": Range("int", lo=1),
    "load_prior_sigma": Range("number", lo=0.0, unit="N"),
    "heat_disturbance": _BOOL, "jump_sigma": _POS, "jump_F": Range("number", lo=0.0, unit="N"),
    "iterations": Range("int", lo=1),
    "T_amb": Range("number", lo=0.0, lo_open=True, unit="K"),
    "sensor_delay": Range("number", lo=0.0, unit="s"),
    "T_sensor_lag": Range("number", lo=0.0, unit="s"),
    "T_sensor_at": Range("choice", choices=("core", "surface")),
    "length_sensor_lag": Range("number", lo=0.0, unit="s"),
    "consistency_window": Range("number", lo=0.0, lo_open=True, unit="s"),
    "monitor": _BOOL, "adapt_noise": _BOOL,
    "noise_scale_max": Range("number", lo=1.0), "cross_check": _BOOL,
    "F_min": Range("number", lo=0.0, unit="N"), "F_max": Range("number", lo=0.0, lo_open=True,
                                                             unit="N"),
    "T_min": Range("number", lo=0.0, lo_open=True, unit="K"),
    "T_max": Range("number", lo=0.0, lo_open=True, unit="K"),
    "d_max": Range("number", lo=0.0, lo_open=True, unit="W"),
}
