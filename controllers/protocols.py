"""The interfaces where plant, controller and estimator meet (structural, ``typing.Protocol``).

* :class:`Plant`: the FMU plant (:class:`~tcp_muscle.runtime.plant.FMUPlant`), the
  library stand-in (``LibraryPlant``) and the sensor wrappers of
  :mod:`tcp_muscle.runtime.sensors` implement it; so may a user's hardware driver or
  simulator (``TrackingSettings(plant=obj)``).
* :class:`Controller`: the MPC with its estimator (:class:`~.mpc.MPCController`) and the PID
  (:class:`~.pid.PIDController`).
* :class:`Estimator`: the extended Kalman filter (:class:`~.estimator.EKF`).

A controller sees only the measurement dict a plant returns (``time`` [s], ``length`` [m],
``T`` [K] when it may use it); load and ambient changes are applied to the plant.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """A muscle driven by sample-and-hold inputs (``P_heat`` [W], ``F_load`` [N],
    ``T_amb`` [K]), returning measurements."""

    def set_inputs(self, **values: float) -> None:
        """Hold inputs from now on."""

    def step(self, dt: float) -> dict[str, float]:
        """Advance ``dt`` [s]; return the measurement at the new time."""

    def measure(self) -> dict[str, float]:
        """The (noisy) measurement now."""

    def read(self, *names: str) -> dict[str, float]:
        """Noise-free values of variables (for metrics, never for a controller)."""

    def close(self) -> None:
        """Release the plant."""


@runtime_checkable
class Estimator(Protocol):
    """A state estimator: correct with a measurement, then propagate with the applied power."""

    def update(self, meas: dict[str, float]) -> dict[str, Any]:
        """Correct; returns at least ``T`` [K], ``F`` [N] and ``std_T`` [K]."""

    def predict(self, power: float, T_amb: float | None = None) -> None:
        """Propagate one sample with ``power`` [W] at ambient ``T_amb`` [K]."""


@runtime_checkable
class Controller(Protocol):
    """A loop controller: one heating input per sample from the measurement (the power
    ``P_heat`` [W], or the voltage ``V`` [V] when its ``drive_input`` attribute says so)."""

    name: str
    solve_times: list[float]       # [s] per sample
    log: list[dict[str, Any]]      # per sample: T_est, F_est, d_est, status

    def control(self, t: float, meas: dict[str, float],
                reference: Callable[[np.ndarray], np.ndarray],
                T_amb: float | None = None) -> float:
        """The heating input to hold over the next sample (the power [W], or the voltage [V]
        of a voltage drive), ``T_amb`` [K] the ambient temperature the controller believes."""

    def reset(self) -> None:
        """Forget the run so far."""
