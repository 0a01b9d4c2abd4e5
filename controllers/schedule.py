"""The hanging-load schedule of a run: an initial load and unannounced load changes."""

from __future__ import annotations

from collections.abc import Sequence


def load_at(t: float, load: float, load_steps: Sequence[tuple[float, float]]) -> float:
    """The load hanging at time ``t`` [s]: ``load`` [N] until the first of ``load_steps``
    ``(time [s], load [N])``, then the load of the last step at or before ``t``."""
    F = load
    for ts, Fs in sorted(load_steps):
        if t >= ts - 1e-9:
            F = Fs
    return F
