"""Piecewise-constant schedules of a run: the hanging load and the ambient temperature, each an
initial value and unannounced changes ``[(time [s], value), ...]``."""

from __future__ import annotations

from collections.abc import Sequence


def schedule_value(t: float, initial: float, steps: Sequence[tuple[float, float]]) -> float:
    """The value at time ``t`` [s]: ``initial`` until the first of ``steps``, then the value
    of the last step at or before ``t``."""
    v = float(initial)
    for ts, vs in sorted(steps):
        if t >= ts - 1e-9:
            v = float(vs)
    return v


def load_at(t: float, load: float, load_steps: Sequence[tuple[float, float]]) -> float:
    """The load hanging at time ``t`` [s]: ``load`` [N] until the first of ``load_steps``
    ``(time [s], load [N])``, then the load of the last step at or before ``t``."""
    return schedule_value(t, load, load_steps)
