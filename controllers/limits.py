"""The muscle's strain (overload) limit as a temperature limit for the controllers.

Under a hanging load the rope's surface strain grows with temperature (the coil tightens and
the rope twists further; :func:`tcp_muscle.model.coil.surface_strain`, compared with
``Params.strain_limit``). Above a load of about 2 N (``paper_3x3``) it reaches the limit
below ``T_max``: the library then refuses the equilibrium (``OverloadError``) and an FMU plant
stops with an error. For a load F the limit is therefore a temperature,

    T_strain(F) = the highest T with surface_strain(coil_equilibrium(T, F)) <= strain_limit,

found by bisection on the library's own equilibrium (one source of truth; the bisection
assumes that the strain grows with T under a fixed load, as in a muscle that contracts when
heated: the ends of the range are checked, the brackets in between are not).
:class:`StrainLimit` tabulates it over the loads once and interpolates, so that the MPC can
use it at every sample.

A table costs a few thousand equilibria; a process keeps the last :data:`TABLE_CACHE_SIZE`
tables, keyed by everything a table is computed from (each parameter's value and type, a float
by its bits, and the range, top load, fraction and grid), so a campaign's worker builds the
table of its controllers' model once and a table is never reused for other inputs.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from typing import Any

import numpy as np

from tcp_muscle.model import Params, TCPModelError, coil_equilibrium
from tcp_muscle.model.coil import surface_strain


def strain_ok(p: Params, T: float, F: float, fraction: float = 1.0) -> bool:
    """True if the library has an equilibrium at ``T`` [K], ``F`` [N] whose rope surface
    strain is at most ``fraction`` x ``strain_limit``."""
    try:
        st = coil_equilibrium(p, T, F)
    except (TCPModelError, ValueError):
        return False
    return surface_strain(p, st) <= fraction * p.strain_limit


def strain_temperature(p: Params, F: float, T_low: float, T_high: float,
                       fraction: float = 1.0, tol: float = 1e-3) -> float:
    """Highest temperature in [``T_low``, ``T_high``] [K] at which the load ``F`` [N] keeps the
    surface strain within ``fraction`` x ``strain_limit``; ``T_high`` if the whole range is
    allowed, ``-inf`` if not even ``T_low`` is."""
    if strain_ok(p, T_high, F, fraction):
        return float(T_high)
    if not strain_ok(p, T_low, F, fraction):
        return -math.inf
    lo, hi = float(T_low), float(T_high)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if strain_ok(p, mid, F, fraction):
            lo = mid
        else:
            hi = mid
    return lo


def _table(params: Params, T_low: float, T_high: float, F_top: float, fraction: float,
           n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(loads [N], T_strain [K], the intervals' curvature drops [K]) of :class:`StrainLimit`."""
    loads = np.linspace(0.0, float(F_top), n)
    Ts = []
    for F in loads:
        T = strain_temperature(params, F, T_low, T_high, fraction, tol=0.02)
        Ts.append(T)
        if not math.isfinite(T):
            break
    Ts += [-math.inf] * (n - len(Ts))
    temperatures = np.asarray(Ts)
    # linear interpolation of a curved T_strain(F) can lie above it: measure the error at
    # each interval's midpoint (the largest for a quadratic) and subtract it there
    drop = np.zeros(n - 1)
    for i in range(n - 1):
        a, b = temperatures[i], temperatures[i + 1]
        if math.isfinite(b) and a < float(T_high) and b < a:
            Fm = 0.5 * (loads[i] + loads[i + 1])
            Tm = strain_temperature(params, Fm, T_low, T_high, fraction, tol=0.02)
            drop[i] = max(0.0, 0.5 * (a + b) - Tm) + 0.02
    return loads, temperatures, drop


#: strain-limit tables a process keeps (the least recently used go first)
TABLE_CACHE_SIZE = 64
_TABLES: OrderedDict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()
_TABLES_LOCK = threading.Lock()


def _exact(v: Any) -> Any:
    """``v`` as a key part equal only for values that compute alike: the type kept (3 and
    3.0 differ) and a float by its bits (0.0 and -0.0 differ, a NaN equals itself)."""
    if isinstance(v, (float, np.floating)):
        return type(v), float(v).hex()
    if isinstance(v, (tuple, list)):
        return type(v), tuple(_exact(x) for x in v)
    return type(v), v


def params_key(params: Params) -> tuple | None:
    """A parameter set as a cache key: equal only for sets whose every value is equal in type
    and bits (None when a value cannot be a key)."""
    try:
        key = (type(params), tuple((f.name, _exact(getattr(params, f.name)))
                                   for f in dataclasses.fields(params)))
        hash(key)
    except TypeError:              # not a dataclass, or an unhashable value
        return None
    return key


def table_key(params: Params, T_low: float, T_high: float, F_top: float, fraction: float,
              n: int) -> tuple | None:
    """What a :class:`StrainLimit` table is computed from, as a cache key (None when a value
    cannot be a key: the table is then computed, never cached)."""
    pk = params_key(params)
    if pk is None:
        return None
    key = (pk, *(_exact(v) for v in (T_low, T_high, F_top, fraction, n)))
    try:
        hash(key)
    except TypeError:
        return None
    return key


def _cached(key: tuple | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    if key is None:
        return None
    with _TABLES_LOCK:
        table = _TABLES.get(key)
        if table is not None:
            _TABLES.move_to_end(key)
        return table


def _store(key: tuple | None, table: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    if key is None:
        return
    kept = tuple(a.copy() for a in table)
    for a in kept:
        a.flags.writeable = False
    with _TABLES_LOCK:
        _TABLES[key] = kept
        _TABLES.move_to_end(key)
        while len(_TABLES) > TABLE_CACHE_SIZE:
            _TABLES.popitem(last=False)


def clear_table_cache() -> None:
    """Forget the tables this process keeps (the next :class:`StrainLimit` computes its own)."""
    with _TABLES_LOCK:
        _TABLES.clear()


class StrainLimit:
    """``T_strain(F)`` tabulated on a load grid (see the module docstring).

    Parameters
    ----------
    params : Params
        The controller's model.
    T_low, T_high : float
        Temperature range searched [K] (ambient ... the temperature limit).
    F_top : float
        Largest tabulated load [N]; above it the limit is that of ``F_top`` (conservative,
        the limit falls with the load).
    fraction : float
        Share of ``strain_limit`` the controllers may use (a margin against the model's
        error in strain).
    n : int
        Grid points.
    """

    def __init__(self, params: Params, T_low: float, T_high: float, F_top: float = 10.0,
                 fraction: float = 0.98, n: int = 60):
        if not 0 < fraction <= 1:
            raise ValueError(f"fraction = {fraction!r} is out of range; allowed: (0, 1]")
        self.T_low, self.T_high, self.fraction = float(T_low), float(T_high), float(fraction)
        key = table_key(params, T_low, T_high, F_top, fraction, n)
        table = _cached(key)
        if table is None:
            table = _table(params, T_low, T_high, F_top, fraction, n)
            _store(key, table)
        # each instance its own arrays: a change to one never reaches the cache
        self.loads, self.temperatures, self._drop = (a.copy() for a in table)

    def temperature(self, F: float) -> float:
        """Highest allowed temperature [K] under load ``F`` [N] (``-inf``: none allowed)."""
        F = float(F)
        if F <= self.loads[0]:
            return float(self.temperatures[0])
        if F >= self.loads[-1]:
            return float(self.temperatures[-1])
        i = int(np.searchsorted(self.loads, F)) - 1
        a, b = self.temperatures[i], self.temperatures[i + 1]
        if not math.isfinite(b):
            return -math.inf
        w = (F - self.loads[i]) / (self.loads[i + 1] - self.loads[i])
        # interpolate, less the interval's curvature error (T_strain falls with the load)
        return float(min(a + w * (b - a), a) - 4 * w * (1 - w) * self._drop[i])

    @property
    def curvature_drops(self) -> np.ndarray:
        """Per load interval [K]: what :meth:`temperature` subtracts at the interval's middle
        (the measured curvature error of the linear interpolation, plus 0.02 K)."""
        return self._drop.copy()

    @property
    def binding_load(self) -> float:
        """Smallest tabulated load [N] whose limit is below ``T_high``."""
        below = np.flatnonzero(self.temperatures < self.T_high - 1e-9)
        return float(self.loads[below[0]]) if below.size else math.inf
