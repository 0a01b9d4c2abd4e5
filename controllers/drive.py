"""The electrical drive seen from the controllers: they plan a heating power, the plant takes a
voltage.

A voltage-driven muscle heats with P = V^2 / R(T, c) (:mod:`tcp_muscle.model.electrical`), its
resistance R rising with the temperature T and changing with the contraction c. The
controllers keep planning in power (the thermal model is linear in P) and convert with the
resistance of their own model at their own estimate,

    V = min((P R_hat)^(1/2), V_max),   R_hat = R(T_hat, c_hat),

never with the plant's. The voltage limit is a power limit that falls as the muscle warms,
P <= V_max^2 / R(T, c): :meth:`VoltageDrive.power_cap` gives it for the temperatures the
controller predicts, so that the plan respects it, and the conversion clips to ``V_max`` so
that every sample does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tcp_muscle.model import Params, electrical, thermal


def check_voltage_limit(V_max: float) -> float:
    """``V_max`` [V] as a float, or ``ValueError`` naming it, its value and the range."""
    if not (isinstance(V_max, (int, float)) and math.isfinite(V_max) and V_max > 0):
        raise ValueError(f"V_max = {V_max!r} V is out of range; allowed: (0, inf) V")
    return float(V_max)


def default_voltage_limit(params: Params, P_max: float, T_max: float) -> float:
    """The default voltage limit [V]: the voltage that heats with ``P_max`` [W] at ``T_max``
    [K], uncontracted, (P_max R(T_max, 0))^(1/2). Below T_max the resistance is lower
    (alpha_R > 0), so this limit allows at least ``P_max`` there: it does not bind before the
    power limit does."""
    return float(math.sqrt(P_max * float(electrical.resistance(params, T_max, 0.0))))


@dataclass
class VoltageDrive:
    """Power-to-voltage conversion with the controller's model (module docstring).

    Parameters
    ----------
    params : Params
        The controller's model (its ``R_ref``, ``alpha_R``, ``R_contraction``).
    V_max : float
        Voltage limit [V], > 0.
    """

    params: Params
    V_max: float
    #: the plant input the conversion sets
    input_name: str = "V"

    def __post_init__(self):
        self.V_max = check_voltage_limit(self.V_max)

    def resistance(self, T, contraction) -> np.ndarray | float:
        """R_hat [Ohm] at the temperature(s) ``T`` [K] and contraction ``contraction`` [1]."""
        return electrical.resistance(self.params, np.asarray(T, dtype=float)
                                     if np.ndim(T) else float(T), float(contraction))

    def power_cap(self, T, contraction) -> np.ndarray | float:
        """The most power [W] ``V_max`` delivers at ``T`` [K] (scalar or array), ``c``."""
        return self.V_max**2 / self.resistance(T, contraction)

    def voltage(self, power: float, T: float, contraction: float) -> tuple[float, float]:
        """(V [V], the power it heats with in the model [W]) for a planned ``power`` [W] at
        ``T`` [K], ``contraction`` [1]: V = (P R_hat)^(1/2) clipped to [0, V_max]."""
        R = float(self.resistance(T, contraction))
        V = min(math.sqrt(max(float(power), 0.0) * R), self.V_max)
        return V, V * V / R


def voltage_limited_temperature(params: Params, V_max: float, load: float, T_amb: float,
                                T_cap: float) -> float:
    """The highest steady core temperature [K] the voltage limit ``V_max`` [V] can hold under
    ``load`` [N] at ambient ``T_amb`` [K], at most ``T_cap`` [K]: the root in T of
    V_max^2 / R(T, c(T, F)) = P_hold(T), P_hold the steady power of
    :func:`tcp_muscle.model.thermal.power_for_temperature` (it rises with T, the cap falls:
    one root), or ``T_cap`` when the cap still exceeds the power holding it."""
    from scipy.optimize import brentq

    from .prediction import prediction

    pr = prediction(params)
    V2 = check_voltage_limit(V_max) ** 2

    def surplus(T: float) -> float:
        c = float(pr.contraction(T, load))
        return V2 / float(electrical.resistance(params, T, c)) - \
            float(thermal.power_for_temperature(params, T, T_amb))

    if T_cap <= T_amb or surplus(T_cap) >= 0.0:
        return float(T_cap)
    return float(brentq(surplus, T_amb, T_cap, xtol=1e-9))
