"""A rigid pulley joint driven by an antagonistic pair of muscles through series tendons.

Two muscles pull on a pulley of radius ``r`` [m] from opposite sides, each through a linear
tendon of stiffness ``k`` [N/m] that carries ``F_pre`` [N] when the joint angle is 0 and both
muscles are at their reference lengths ``L_ref``. A positive angle ``theta`` [rad] winds
muscle 1's tendon in (it slackens by ``r theta``) and lets muscle 2's out. Tendons only pull::

    F_1 = max(0, F_pre + k ((L_ref_1 - L_1) - r theta))
    F_2 = max(0, F_pre + k ((L_ref_2 - L_2) + r theta))
    J theta'' = r (F_1 - F_2) - b theta'

with the muscles' lengths ``L_i`` [m] (a muscle that shortens pulls harder), inertia ``J``
[kg m^2] and viscous damping ``b`` [N m s/rad]. At rest the torques balance (F_1 = F_2) and,
both tendons taut, ``theta = ((L_ref_1 - L_1) - (L_ref_2 - L_2)) / (2 r)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from .values import Value

#: the tolerances of :func:`step` (scipy's RK45): relative [1] and absolute [rad, rad/s]
RTOL, ATOL = 1e-10, 1e-13


@dataclass(frozen=True)
class Pulley:
    """The joint's parameters (module docstring): ``r`` [m], ``J`` [kg m^2], ``b``
    [N m s/rad], tendon stiffness ``k`` [N/m], pretension ``F_pre`` [N] and the muscles'
    reference lengths ``L_ref`` [m] (shape (2,))."""

    r: float
    J: float
    b: float
    k: float
    F_pre: float
    L_ref: tuple[float, float]

    def __post_init__(self) -> None:
        for name, lo in (("r", 0.0), ("J", 0.0), ("k", 0.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > lo):
                raise ValueError(f"pulley {name} = {v!r}: allowed: finite, > {lo:g}")
        for name in ("b", "F_pre"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"pulley {name} = {v!r}: allowed: finite, >= 0")
        if len(self.L_ref) != 2 or not all(math.isfinite(x) and x > 0 for x in self.L_ref):
            raise ValueError(f"pulley L_ref = {self.L_ref!r}: allowed: two finite lengths > 0 m")


def tendon_forces(j: Pulley, theta: Value, L: tuple[Value, Value], xp: ModuleType = math
                  ) -> tuple[Value, Value]:
    """The two tendons' forces [N] at the angle ``theta`` [rad] and muscle lengths ``L`` [m]
    (floats, or CasADi symbols with ``xp=casadi``: the joint FMU generates C from this)."""
    s1 = (j.L_ref[0] - L[0]) - j.r * theta
    s2 = (j.L_ref[1] - L[1]) + j.r * theta
    if xp is math:
        return max(0.0, j.F_pre + j.k * s1), max(0.0, j.F_pre + j.k * s2)
    return xp.fmax(0.0, j.F_pre + j.k * s1), xp.fmax(0.0, j.F_pre + j.k * s2)


def acceleration(j: Pulley, x: tuple[Value, Value], L: tuple[Value, Value],
                 xp: ModuleType = math) -> Value:
    """theta'' [rad/s^2] at the state ``x`` = (theta [rad], omega [rad/s])."""
    F1, F2 = tendon_forces(j, x[0], L, xp)
    return (j.r * (F1 - F2) - j.b * x[1]) / j.J


def derivative(j: Pulley, x: np.ndarray, L: tuple[float, float]) -> np.ndarray:
    """d(theta, omega)/dt [rad/s, rad/s^2] of the state ``x`` = (theta, omega), shape (2,)."""
    return np.array([x[1], acceleration(j, (float(x[0]), x[1]), L)])


def step(j: Pulley, x: np.ndarray, L: tuple[float, float], h: float) -> np.ndarray:
    """The state (theta [rad], omega [rad/s]) after ``h`` [s] with the muscle lengths ``L``
    held (scipy's adaptive RK45 over (0, h), :data:`RTOL`, :data:`ATOL`; the joint FMU's C
    integrator is the same algorithm)."""
    from scipy.integrate import solve_ivp

    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"pulley step h = {h!r} s: allowed: finite, > 0")
    sol = solve_ivp(lambda _t, y: derivative(j, y, L), (0.0, h), np.asarray(x, float),
                    rtol=RTOL, atol=ATOL)
    if not sol.success:
        raise RuntimeError(f"pulley step of {h} s failed: {sol.message}")
    return sol.y[:, -1]


def rest_angle(j: Pulley, L: tuple[float, float]) -> float:
    """The angle [rad] where the torques balance at the lengths ``L`` (both tendons taut)."""
    return ((j.L_ref[0] - L[0]) - (j.L_ref[1] - L[1])) / (2.0 * j.r)
