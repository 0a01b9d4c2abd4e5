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
        Axial force [N]: the hanging load (``mode`` "isotonic") or the force the solve reached
        (``mode`` "isometric"; ``nan`` when no force was computed).
    residual : float
        Largest scaled residual reached (dimensionless), ``nan`` if not evaluated.
    mode : str
        "isotonic" (load prescribed) or "isometric" (length prescribed).
    length : float
        Coil length [m]: the prescribed length (isometric) or the length the solve reached
        (isotonic); ``nan`` when none was computed.
    """

    def __init__(self, message: str, temperature: float, load: float,
                 residual: float = float("nan"), mode: str = "isotonic",
                 length: float = float("nan")):
        super().__init__(message)
        self.temperature = float(temperature)
        self.load = float(load)
        self.residual = float(residual)
        self.mode = mode
        self.length = float(length)


class ConvergenceError(TCPModelError):
    """The Newton solve of the coil equilibrium did not reach its tolerance."""


class CoilContactError(TCPModelError):
    """Adjacent coil turns touch (pitch below the rope diameter): closure 17."""


class OverloadError(TCPModelError):
    """The load exceeds what the coiled rope can carry: the strain limit is exceeded, or the coil
    is pulled straight (its length reaches the rope length, or its radius falls to the rope's
    own radius, where the rope would cross the coil axis)."""
