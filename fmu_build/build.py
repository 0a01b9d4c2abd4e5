"""Build the Python-backed tcp-muscle FMU: FMI 3.0 or 2.0, Model Exchange and Co-Simulation.

``build_fmu(out, params=None, causality="isotonic", fmi_version=3)`` compiles the project's
FMI layer (``fmu_build/fmi/``) with the Python model core (``fmu_build/cores/python/``) and
bundles the physics layer in ``resources/``
(:func:`tcp_muscle.fmu_build.core_build.build_python_fmu`).

``--backend native`` builds the same FMI layer with the native core instead
(:func:`tcp_muscle.fmu_build.core_build.build_native_fmu`).
"""

from __future__ import annotations

from pathlib import Path

from tcp_muscle.model import Params

from .bundle import IDENTIFIERS, source_digest, validate_and_place
from .core_build import build_python_fmu
from .variables import check_drive

__all__ = ["IDENTIFIERS", "build_fmu", "source_digest", "validate_and_place"]


def build_fmu(out: Path, params: Params | None = None, causality: str = "isotonic",
              *, fmi_version: int = 3, validate: bool = True,
              drive: str = "power") -> Path:
    """Write the Python-backed FMU to ``out`` and return its path.

    ``params`` sets the parameter start values (default :func:`presets.paper_3x3`);
    ``causality`` is ``"isotonic"`` (input ``F_load``) or ``"isometric"`` (input
    ``length_set``, output ``force``); ``fmi_version`` 3 or 2; ``drive`` the heating
    input: ``"power"`` (``P_heat`` [W], the default), ``"voltage"`` (``V`` [V]) or
    ``"current"`` (``I`` [A]), the last two with the outputs ``R`` [Ohm], ``P_heat`` [W] and
    ``I`` or ``V``.
    """
    check_drive(drive)
    return build_python_fmu(out, params, causality, fmi_version, validate=validate,
                            drive=drive)
