"""Sensors as they sit on a real rig, as wrappers around any plant (FMU, library or a user's).

A wrapper has the plant interface (``set_inputs``, ``step``, ``measure``, ``read``, ``close``)
and changes only what ``step``/``measure`` return: ``read`` still gives the inner plant's
noise-free values now, so metrics see the true muscle. Wrappers compose
(:func:`structural_plant` builds the usual stack):

* :class:`DelayedSensor`: a measurement delay (a laser sensor's filter, a camera, a bus) on
  chosen outputs (linear between the inner samples when the delay is not a whole number of
  them);
* :class:`LaggedThermometer`: a first-order lag on the measured temperature (a thermocouple
  bead of time constant ``tau``);
* :class:`SurfaceThermometer`: the thermometer on the surface node of a two-node thermal
  plant (it reads ``T_surface``, the core ``T`` carries the mechanics);
* :class:`OutlierSensor`: a fraction of the samples of an output off by a fixed size (a laser
  sensor's speckle, a bus glitch), at seeded random samples;
* :class:`QuantisedSensor`: an output rounded to a step (an encoder, an ADC);
* :class:`LaggedLength`: a first-order lag on the measured length (a filtered laser sensor);
* :class:`ActuationDelay`: the heating input reaches the plant whole samples late;
* :class:`SupplyLimit`: the heating input capped by the supply;
* :class:`ScaledLoad`: the hanging load is a factor times the one set (an untold load);
* :class:`DropoutSensor`: chosen samples (or a seeded random fraction) of an output arrive as
  NaN (a lost frame).

Every wrapper owns its inner plant: ``close`` closes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def _positive(value: float, name: str, unit: str, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (
        value >= 0 if allow_zero else value > 0)
    if not ok:
        rng = "[0, inf)" if allow_zero else "(0, inf)"
        raise ValueError(f"{name} = {value!r} {unit} is out of range; allowed: {rng} {unit}")
    return float(value)


class _Wrapper:
    """Forwards the plant interface to ``inner``."""

    def __init__(self, inner: Any):
        for m in ("set_inputs", "step", "measure", "read", "close"):
            if not callable(getattr(inner, m, None)):
                raise TypeError(f"plant {type(inner).__name__} has no method {m}(); a plant "
                                "needs set_inputs, step, measure, read and close")
        self.inner = inner

    def set_inputs(self, **values: float) -> None:
        self.inner.set_inputs(**values)

    def step(self, dt: float) -> dict[str, float]:
        return self._sense(self.inner.step(dt), dt)

    def measure(self) -> dict[str, float]:
        return self._sense(self.inner.measure(), 0.0)

    def read(self, *names: str) -> dict[str, float]:
        return self.inner.read(*names)

    def close(self) -> None:
        self.inner.close()

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        return meas


class DelayedSensor(_Wrapper):
    """The outputs ``names`` arrive ``delay`` [s] late.

    Each call of ``step``/``measure`` returns, for those outputs, the inner measurement taken
    ``delay`` earlier (at ``now - delay``, linear between the two inner samples around it
    when that instant lies between them; before the first sample, the measurement when the
    wrapper was made); the other outputs are current.
    ``measure`` after ``step`` at the same time replaces that time's entry (a re-read, not a
    new sample).

    Parameters
    ----------
    inner : Plant
        The plant.
    delay : float
        Measurement delay [s], >= 0.
    names : sequence of str
        Delayed outputs (default the length).
    """

    def __init__(self, inner: Any, delay: float, names: Sequence[str] = ("length",)):
        super().__init__(inner)
        self.delay = _positive(delay, "delay", "s", allow_zero=True)
        self.names = tuple(names)
        self._time = 0.0                   # since the wrapper was made [s]
        self._hist: list[tuple[float, dict[str, float]]] = [(0.0, dict(inner.measure()))]

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        self._time += dt
        if self._hist and abs(self._hist[-1][0] - self._time) < 1e-9:
            self._hist[-1] = (self._time, dict(meas))
        else:
            self._hist.append((self._time, dict(meas)))
        old = self._hist[0][1]
        cut = 0
        want = self._time - self.delay
        for i, (ti, mi) in enumerate(self._hist):
            if ti <= want + 1e-9:
                old, cut = mi, i
        del self._hist[:cut]              # older entries are never needed again
        out = dict(meas)
        t0 = self._hist[0][0]
        nxt = self._hist[1] if len(self._hist) > 1 else None
        for n in self.names:
            if n in old:
                out[n] = old[n]
                if nxt is not None and want > t0 + 1e-9 and n in nxt[1]:
                    # between two samples: the value at the instant, linear in between
                    w = (want - t0) / (nxt[0] - t0)
                    out[n] = (1.0 - w) * float(old[n]) + w * float(nxt[1][n])
        return out


class LaggedThermometer(_Wrapper):
    """The measured temperature ``T`` is a first-order lag of the plant's (a thermocouple
    bead): tau dT_s/dt = T_plant - T_s, with the plant temperature linear over each step (the
    exact solution for a ramp input), started at the plant's initial temperature. The inner
    plant's noise on ``T`` is added to the lagged value.

    Parameters
    ----------
    inner : Plant
        The plant.
    tau : float
        Time constant of the sensor [s], > 0.
    source : str
        The plant variable the sensor sits on (``"T"``, or ``"T_surface"`` of a two-node
        plant).
    """

    def __init__(self, inner: Any, tau: float, source: str = "T"):
        super().__init__(inner)
        self.tau = _positive(tau, "tau", "s")
        self.source = source
        self._T_prev = float(inner.read(source)[source])
        self._T_s = self._T_prev

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        T_now = float(self.inner.read(self.source)[self.source])
        if dt > 0:
            a = math.exp(-dt / self.tau)
            slope = (T_now - self._T_prev) / dt
            self._T_s = T_now + (self._T_s - self._T_prev) * a - slope * self.tau * (1.0 - a)
            self._T_prev = T_now
        out = dict(meas)
        if "T" in meas:
            noise = float(meas["T"]) - float(self.inner.read("T")["T"])
            out["T"] = self._T_s + noise
        return out


class SurfaceThermometer(_Wrapper):
    """The measured temperature ``T`` is the plant's surface node ``T_surface`` (a two-node
    thermal plant); the inner plant's noise on ``T`` is kept."""

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        out = dict(meas)
        if "T" in meas:
            v = self.inner.read("T", "T_surface")
            out["T"] = float(meas["T"]) - float(v["T"]) + float(v["T_surface"])
        return out


class OutlierSensor(_Wrapper):
    """A fraction ``rate`` of the samples of output ``name`` is off by ``size`` (sign drawn at
    random), at samples drawn from a seeded generator; every other sample is the inner one.

    Parameters
    ----------
    inner : Plant
        The plant.
    rate : float
        Fraction of the samples that are outliers, in [0, 1].
    size : float
        Size of an outlier, in the output's unit (the length: m), > 0.
    name : str
        The output (default the length).
    seed : int
        Seed of the sample and sign draws.
    """

    def __init__(self, inner: Any, rate: float, size: float, name: str = "length",
                 seed: int = 0):
        import numpy as np

        super().__init__(inner)
        if not (isinstance(rate, (int, float)) and 0.0 <= rate <= 1.0):
            raise ValueError(f"rate = {rate!r} is out of range; allowed: [0, 1]")
        self.rate = float(rate)
        self.size = _positive(size, "size", "(the output's unit)")
        self.name = name
        self.count = 0                     # outliers produced so far
        self._rng = np.random.default_rng(seed)

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        out = dict(meas)
        if dt > 0 and self.name in out:
            hit, sign = self._rng.random(), self._rng.random()
            if hit < self.rate:
                out[self.name] = float(out[self.name]) + (self.size if sign < 0.5
                                                          else -self.size)
                self.count += 1
        return out


class DropoutSensor(_Wrapper):
    """Samples of output ``name`` arrive as NaN: the samples ``at`` (1-based counts of
    ``step`` calls) and, with ``rate`` > 0, a seeded random fraction of the others.

    Parameters
    ----------
    inner : Plant
        The plant.
    at : sequence of int
        Samples (1-based) that are lost.
    rate : float
        Fraction of the other samples that are lost, in [0, 1].
    name : str
        The output (default the length).
    seed : int
        Seed of the draws.
    """

    def __init__(self, inner: Any, at: Sequence[int] = (), rate: float = 0.0,
                 name: str = "length", seed: int = 0):
        import numpy as np

        super().__init__(inner)
        if not (isinstance(rate, (int, float)) and 0.0 <= rate <= 1.0):
            raise ValueError(f"rate = {rate!r} is out of range; allowed: [0, 1]")
        self.at = {int(k) for k in at}
        self.rate = float(rate)
        self.name = name
        self._k = 0
        self._rng = np.random.default_rng(seed)

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        out = dict(meas)
        if dt > 0:
            self._k += 1
            lost = self._k in self.at or (self.rate > 0 and self._rng.random() < self.rate)
            if lost and self.name in out:
                out[self.name] = math.nan
        return out


class QuantisedSensor(_Wrapper):
    """Output ``name`` rounded to a multiple of ``quantum`` (in its unit; the length: m).

    Parameters
    ----------
    inner : Plant
        The plant.
    quantum : float
        Resolution, > 0.
    name : str
        The output (default the length).
    """

    def __init__(self, inner: Any, quantum: float, name: str = "length"):
        super().__init__(inner)
        self.quantum = _positive(quantum, "quantum", "(the output's unit)")
        self.name = name

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        out = dict(meas)
        v = out.get(self.name)
        if v is not None and math.isfinite(v):
            out[self.name] = round(float(v) / self.quantum) * self.quantum
        return out


def rig_plant(inner: Any, length_delay: float = 0.0, T_lag: float = 0.0,
              T_sensor: str = "core", outlier_rate: float = 0.0, outlier_size: float = 1e-3,
              dropout_rate: float = 0.0, length_quantum: float = 0.0, length_lag: float = 0.0,
              actuation_delay: int = 0, supply_limit: float = 0.0, seed: int = 0) -> Any:
    """``inner`` behind the sensors and actuator of a rig, none of it told to a controller:
    the heating input ``actuation_delay`` set-points late (0: none) and capped at
    ``supply_limit`` [W, or V with a voltage drive] (0: none); a length lag of time constant
    ``length_lag`` [s] (0: none); :func:`structural_plant` (``length_delay`` [s], ``T_lag``
    [s], ``T_sensor``); then length outliers (a fraction ``outlier_rate`` off by
    ``outlier_size`` [m]), lost length samples (a fraction ``dropout_rate``, NaN) and a
    length resolution ``length_quantum`` [m] (0: none). Seeded by ``seed``. Returns ``inner``
    itself when nothing is added."""
    plant = inner
    if _positive(supply_limit, "supply_limit", "W or V", allow_zero=True) > 0:
        plant = SupplyLimit(plant, supply_limit)
    if actuation_delay:
        plant = ActuationDelay(plant, actuation_delay)
    if _positive(length_lag, "length_lag", "s", allow_zero=True) > 0:
        plant = LaggedLength(plant, length_lag)
    plant = structural_plant(plant, length_delay, T_lag, T_sensor)
    if _positive(length_quantum, "length_quantum", "m", allow_zero=True) > 0:
        plant = QuantisedSensor(plant, length_quantum)
    if outlier_rate:
        plant = OutlierSensor(plant, outlier_rate, outlier_size, seed=seed + 1)
    if dropout_rate:
        plant = DropoutSensor(plant, rate=dropout_rate, seed=seed + 2)
    return plant


class LaggedLength(_Wrapper):
    """The measured length is a first-order lag of the plant's (a filtered laser sensor):
    tau dL_s/dt = L_plant - L_s (time constant ``tau`` [s], > 0), with the plant's length
    linear over each step (the exact solution for a ramp input, as
    :class:`LaggedThermometer`), started at the plant's length; a change read without a step
    (``measure`` after a new load) is a jump at that instant, which the lag then follows as
    a held input. The inner plant's noise on the length is added to the lagged value; a lost
    sample (NaN) stays lost while the lag runs on."""

    def __init__(self, inner: Any, tau: float):
        super().__init__(inner)
        self.tau = _positive(tau, "tau", "s")
        self._L_prev = float(inner.read("length")["length"])
        self._L_s = self._L_prev

    def _sense(self, meas: dict[str, float], dt: float) -> dict[str, float]:
        L_now = float(self.inner.read("length")["length"])
        if dt > 0:
            a = math.exp(-dt / self.tau)
            slope = (L_now - self._L_prev) / dt
            self._L_s = L_now + (self._L_s - self._L_prev) * a - slope * self.tau * (1.0 - a)
        self._L_prev = L_now
        out = dict(meas)
        y = out.get("length")
        if y is not None and math.isfinite(y):
            out["length"] = self._L_s + (float(y) - L_now)
        return out


class ActuationDelay(_Wrapper):
    """The heating input (``P_heat`` or ``V``) reaches the plant ``samples`` set-points late
    (a PWM stage, a bus); until then the plant gets 0.

    Parameters
    ----------
    inner : Plant
        The plant.
    samples : int
        Delay in set-points (the loop sets the heating input once per sample), >= 1.
    """

    def __init__(self, inner: Any, samples: int):
        from collections import deque

        super().__init__(inner)
        if not (isinstance(samples, int) and samples >= 1):
            raise ValueError(f"samples = {samples!r} is out of range; allowed: integers >= 1")
        self.samples = samples
        self._queue: dict[str, Any] = {}
        self._deque = deque

    def set_inputs(self, **values: float) -> None:
        for name in ("P_heat", "V"):
            if name in values:
                q = self._queue.setdefault(name, self._deque([0.0] * self.samples))
                q.append(float(values[name]))
                values[name] = q.popleft()
        self.inner.set_inputs(**values)


class SupplyLimit(_Wrapper):
    """The heating power ``P_heat`` [W] (or voltage ``V`` [V]) the plant gets is capped at
    ``limit`` (> 0): a supply weaker than the controller's limit."""

    def __init__(self, inner: Any, limit: float):
        super().__init__(inner)
        self.limit = _positive(limit, "limit", "(W or V)")

    def set_inputs(self, **values: float) -> None:
        for name in ("P_heat", "V"):
            if name in values:
                values[name] = min(float(values[name]), self.limit)
        self.inner.set_inputs(**values)


def reported_supply_limit(plant: Any) -> float | None:
    """The supply limit [W, or V with a voltage drive] a plant reports: the smallest
    ``limit`` of the :class:`SupplyLimit` wrappers along its ``inner`` chain, or the
    ``supply_limit`` attribute of any plant in it (how a user's plant reports its own);
    None when none reports one."""
    limits = []
    seen = 0
    while plant is not None and seen < 100:
        if isinstance(plant, SupplyLimit):
            limits.append(plant.limit)
        own = getattr(plant, "supply_limit", None)
        if isinstance(own, (int, float)) and math.isfinite(own) and own > 0:
            limits.append(float(own))
        plant = getattr(plant, "inner", None)
        seen += 1
    return min(limits) if limits else None


class ScaledLoad(_Wrapper):
    """The plant's hanging load is ``factor`` times the ``F_load`` set (the loop tells the
    controller the set one: an untold load).

    Parameters
    ----------
    inner : Plant
        The plant.
    factor : float
        Load factor [1], > 0.
    """

    def __init__(self, inner: Any, factor: float):
        super().__init__(inner)
        self.factor = _positive(factor, "factor", "")

    def set_inputs(self, **values: float) -> None:
        if "F_load" in values:
            values["F_load"] = float(values["F_load"]) * self.factor
        self.inner.set_inputs(**values)


def structural_plant(inner: Any, length_delay: float = 0.0, T_lag: float = 0.0,
                     T_sensor: str = "core") -> Any:
    """``inner`` with the sensors of a real rig.

    Parameters
    ----------
    inner : Plant
        The plant (its ``T`` the core temperature).
    length_delay : float
        Delay of the length measurement [s] (0: none).
    T_lag : float
        Time constant of the thermometer [s] (0: none).
    T_sensor : {"core", "surface"}
        Where the thermometer sits (``"surface"`` needs a two-node plant reading
        ``T_surface``).

    Returns
    -------
    Plant
        ``inner`` itself when nothing is added, else the wrapped plant.
    """
    if T_sensor not in ("core", "surface"):
        raise ValueError(f"T_sensor = {T_sensor!r} is unknown; allowed: core, surface")
    plant = inner
    source = "T_surface" if T_sensor == "surface" else "T"
    if _positive(T_lag, "T_lag", "s", allow_zero=True) > 0:
        plant = LaggedThermometer(plant, T_lag, source)
    elif T_sensor == "surface":
        plant = SurfaceThermometer(plant)
    if _positive(length_delay, "length_delay", "s", allow_zero=True) > 0:
        plant = DelayedSensor(plant, length_delay, ("length",))
    return plant


def two_node_params(p: Any, conductance_ratio: float = 10.0, core_fraction: float = 0.5) -> Any:
    """A two-node thermal variant of the one-node (linear heat loss) parameter set ``p`` with
    the same steady state and the same slow time constant, so that only the structure
    differs: the core-surface conductance is ``conductance_ratio`` times ``p``'s heat-loss
    conductance G, ``h_conv`` is raised so that the series conductance equals G, and the
    specific heat is scaled so that :func:`thermal.time_constant` (the slow one) equals
    ``p``'s.

    Returns
    -------
    Params
        ``thermal_nodes = "two"``; at ``T_max`` the core is P / G_i above the surface.
    """
    import dataclasses

    from scipy.optimize import brentq

    from tcp_muscle.model import thermal

    if thermal.n_states(p) != 1 or p.heat_loss_model != "linear":
        raise ValueError("two_node_params needs a one-node parameter set with linear heat loss")
    if not (isinstance(conductance_ratio, (int, float)) and conductance_ratio > 1.0):
        raise ValueError(f"conductance_ratio = {conductance_ratio!r} is out of range; allowed: "
                         "(1, inf)")
    G, tau = thermal.conductance(p), thermal.time_constant(p)
    G_i = conductance_ratio * G
    h = p.h_conv * G_i / (G_i - G)              # series(h A_s, G_i) = G
    q = dataclasses.replace(p, thermal_nodes="two", core_fraction=core_fraction,
                            internal_conductance=G_i, h_conv=h)

    def mismatch(k: float) -> float:
        return float(thermal.time_constant(dataclasses.replace(
            q, specific_heat=p.specific_heat * k))) - tau

    k = brentq(mismatch, 0.05, 2.0, xtol=1e-12)
    return dataclasses.replace(q, specific_heat=p.specific_heat * k)
