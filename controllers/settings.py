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
