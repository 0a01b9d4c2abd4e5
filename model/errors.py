"""Exceptions raised by the mechanics library.

Every failure of the coil solve is one of these; no NaN leaves the library.
"""

from __future__ import annotations


class TCPModelError(RuntimeError):
    """Base class of the physical failures of an equilibrium solve.

    Attributes
    ----------
    temperature : float
        Temperature of the failed solve [K].
    load : float
        Axial load [N] (isotonic) or prescribed length [m] (isometric, see ``mode``).
    residual : float
        Largest scaled residual reached (dimensionless), ``nan`` if not evaluated.
    """

    def __init__(self, message: str, temperature: float, load: float,
                 residual: float = float("nan"), mode: str = "isotonic"):
        super().__init__(message)
        self.temperature = float(temperature)
        self.load = float(load)
        self.residual = float(residual)
        self.mode = mode


class ConvergenceError(TCPModelError):
    """The Newton solve of the coil equilibrium did not reach its tolerance."""


class CoilContactError(TCPModelError):
    """Adjacent coil turns touch (pitch below the rope diameter): closure 17."""


class OverloadError(TCPModelError):
    """The load exceeds what the coiled rope can carry (strain limit or fully stretched coil)."""
