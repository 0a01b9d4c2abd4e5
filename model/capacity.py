"""The muscle's load capacity: the largest hanging load with an isotonic equilibrium at a
temperature, the limit behind :class:`~tcp_muscle.model.errors.OverloadError`."""

from __future__ import annotations

import math

from .coil import coil_equilibrium
from .errors import OverloadError, TCPModelError
from .parameters import Params

__all__ = ["load_capacity"]


def load_capacity(p: Params, temperature: float, rtol: float = 1e-6) -> float:
    """The largest load [N] the coil carries at ``temperature`` [K] without an overload.

    Bisection on the load between 0 and the first doubling of 1 N that
    :func:`coil_equilibrium` refuses with :class:`OverloadError` (the rope surface strain
    above ``strain_limit``, or the coil pulled straight): every load up to the result has an
    equilibrium at ``temperature``, a load ``rtol`` above it has none.

    Parameters
    ----------
    p : Params
        The parameter set.
    temperature : float
        Temperature [K] in the model's range [233.15, 453.15].
    rtol : float
        Relative width of the final bracket [1].

    Returns
    -------
    float
        The capacity [N] (a lower bound within ``rtol``).

    Raises
    ------
    ValueError
        ``temperature`` outside the model's range or not finite (raised by the equilibrium
        at zero load).
    TCPModelError
        The unloaded coil has no equilibrium at ``temperature`` (coil contact, a thermal
        strain beyond the model).
    """
    if not math.isfinite(temperature):
        raise ValueError(f"temperature = {temperature!r} K must be finite")
    coil_equilibrium(p, temperature, 0.0)    # errors of the unloaded coil are not overloads

    def carries(load: float) -> bool:
        try:
            coil_equilibrium(p, temperature, load)
        except OverloadError:
            return False
        except TCPModelError:   # a failed solve far beyond the capacity counts as overload
            return False
        return True

    lo, hi = 0.0, 1.0
    while carries(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 1e12:
            raise ValueError("load_capacity: the coil carries 1e12 N; the parameters are "
                             "outside any physical range")
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if carries(mid):
            lo = mid
        else:
            hi = mid
    return lo
