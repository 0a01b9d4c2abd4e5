"""Build the tcp-muscle FMU: FMI 3.0 or 2.0, Model Exchange and Co-Simulation, Python-backed.

``build_fmu(out, params=None, causality="isotonic", fmi_version=3, core=None)``:

* ``core="python"`` (the default) compiles the project's FMI layer
  (``fmu_build/fmi/``) with the Python model core (``fmu_build/cores/python/``) and bundles the
  physics layer in ``resources/`` (:func:`tcp_muscle.fmu_build.core_build.build_python_fmu`);
* ``core="pythonfmu3"`` (FMI 3.0 only; kept for comparisons until it is removed) builds with
  pythonfmu3's export layer and the patched binary
  (:func:`tcp_muscle.fmu_build.pythonfmu3_build.build_pythonfmu3_fmu`).

``--backend native`` builds the same FMI layer with the native core instead
(:func:`tcp_muscle.fmu_build.core_build.build_native_fmu`).
"""

from __future__ import annotations

from pathlib import Path

from tcp_muscle.model import Params

from .bundle import IDENTIFIERS, source_digest, validate_and_place
from .core_build import build_python_fmu
from .pythonfmu3_build import build_pythonfmu3_fmu
from .variables import check_drive

#: the model cores of the Python-backed FMU
CORES = ("python", "pythonfmu3")

__all__ = ["CORES", "IDENTIFIERS", "build_fmu", "source_digest", "validate_and_place"]


def build_fmu(out: Path, params: Params | None = None, causality: str = "isotonic",
              *, fmi_version: int = 3, core: str | None = None, validate: bool = True,
              drive: str = "power") -> Path:
    """Write the Python-backed FMU to ``out`` and return its path.

    ``params`` sets the parameter start values (default :func:`presets.paper_3x3`);
    ``causality`` is ``"isotonic"`` (input ``F_load``) or ``"isometric"`` (input
    ``length_set``, output ``force``); ``fmi_version`` 3 or 2; ``core`` one of
    :data:`CORES` (default ``"python"``); ``drive`` the heating input: ``"power"``
    (``P_heat`` [W], the default), ``"voltage"`` (``V`` [V]) or ``"current"`` (``I`` [A]),
    the last two with the outputs ``R`` [Ohm], ``P_heat`` [W] and ``I`` or ``V``.
    """
    check_drive(drive)
    core = core or "python"
    if core not in CORES:
        raise ValueError(f"core = {core!r} is unknown; allowed: {', '.join(CORES)}")
    if core == "pythonfmu3":
        if fmi_version != 3:
            raise ValueError("the pythonfmu3 core is FMI 3.0 only; use core='python' for "
                             "FMI 2.0")
        if drive != "power":
            raise ValueError(f"drive = {drive!r} is not provided by the pythonfmu3 core; "
                             "allowed there: 'power' (use core='python')")
        return build_pythonfmu3_fmu(out, params, causality, validate=validate)
    return build_python_fmu(out, params, causality, fmi_version, validate=validate,
                            drive=drive)
