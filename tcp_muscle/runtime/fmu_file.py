"""An FMU file as the runtime meets it: is it an FMU, and which muscle parameters was it built
with (its parameters' start values)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tcp_muscle.model import Params


def check_fmu_file(path: str | Path, what: str = "--fmu") -> Path:
    """``path`` as a Path if it is an FMU (a zip archive holding ``modelDescription.xml``);
    otherwise ``FileNotFoundError`` / ``ValueError`` naming ``what`` and the path."""
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r}: no such file")
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError):
        raise ValueError(f"{what} {str(path)!r}: not an FMU (not a zip archive)") from None
    if "modelDescription.xml" not in names:
        raise ValueError(f"{what} {str(path)!r}: not an FMU (no modelDescription.xml)")
    return path


def fmu_params(path: str | Path) -> Params | None:
    """The muscle parameters an FMU was built with (its parameters' start values), or None
    if the FMU does not carry a complete parameter set."""
    import dataclasses

    from fmpy import read_model_description

    md = read_model_description(str(path), validate=False)
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    values: dict[str, Any] = {}
    for f in dataclasses.fields(Params):
        if f.name not in starts or starts[f.name] is None:
            return None
        raw = str(starts[f.name])
        default = f.default
        try:
            if isinstance(default, bool):
                values[f.name] = raw.lower() == "true"
            elif isinstance(default, int):
                values[f.name] = int(float(raw))
            elif isinstance(default, float):
                values[f.name] = float(raw)
            else:
                values[f.name] = raw
        except ValueError:
            return None
    try:
        return Params.from_dict(values)
    except (TypeError, ValueError):
        return None


#: heating input variable -> drive name (``build-fmu --drive``)
_DRIVE_OF_INPUT = {"P_heat": "power", "V": "voltage", "I": "current"}


def fmu_kind(path: str | Path) -> dict[str, Any]:
    """What kind of muscle FMU ``path`` is, read from its model description.

    Returns
    -------
    dict
        ``causality`` (``"isotonic"``: input ``F_load``; ``"isometric"``: input
        ``length_set``; ``None``: neither), ``drive`` (``"power"``, ``"voltage"``,
        ``"current"`` or ``None``), ``thermal_nodes`` (2 with the state ``T_surface``, else 1),
        ``model_name`` and ``inputs`` (sorted names).
    """
    from fmpy import read_model_description

    md = read_model_description(str(path), validate=False)
    names = {v.name for v in md.modelVariables}
    inputs = sorted(v.name for v in md.modelVariables if v.causality == "input")
    causality = ("isotonic" if "F_load" in inputs else
                 "isometric" if "length_set" in inputs else None)
    drives = [d for n, d in _DRIVE_OF_INPUT.items() if n in inputs]
    return {"causality": causality, "drive": drives[0] if len(drives) == 1 else None,
            "thermal_nodes": 2 if "T_surface" in names else 1, "model_name": md.modelName,
            "inputs": inputs}


def check_fmu_kind(path: str | Path, command: str, what: str = "--fmu",
                   drive: str | None = None, thermal_nodes: int | None = None,
                   model: str = "model") -> dict[str, Any]:
    """``fmu_kind(path)`` if the FMU is isotonic (input ``F_load``), of ``drive`` when given and
    with ``thermal_nodes`` when given (those of ``model``, the parameter set ``command``
    compares the FMU with, named so in the message); otherwise ``ValueError`` naming the flag,
    the path, what the FMU is, what ``command`` needs and the fix."""
    kind = fmu_kind(path)
    where = f"{what} {str(path)!r}"
    if kind["causality"] != "isotonic":
        has = (f"an {kind['causality']} FMU ({kind['model_name']}, inputs "
               f"{', '.join(kind['inputs'])})" if kind["causality"] else
               f"not a tcp-muscle FMU (inputs {', '.join(kind['inputs']) or 'none'})")
        raise ValueError(f"{where}: {has}; {command} needs an isotonic FMU (input F_load, a "
                         "hanging load): build one with 'tcp-muscle build-fmu --causality "
                         "isotonic'")
    if drive is not None and kind["drive"] != drive:
        raise ValueError(f"{where}: an FMU driven by {kind['drive']} (inputs "
                         f"{', '.join(kind['inputs'])}); {command} with this drive needs one "
                         f"driven by {drive}: build it with 'tcp-muscle build-fmu --drive "
                         f"{drive}'")
    if thermal_nodes is not None and kind["thermal_nodes"] != thermal_nodes:
        nodes = {1: "one", 2: "two"}
        raise ValueError(f"{where}: a {nodes[kind['thermal_nodes']]}-node thermal FMU that "
                         f"carries no full parameter set, and {command} would compare it with "
                         f"the {model}, which has {nodes.get(thermal_nodes, thermal_nodes)} "
                         "node(s): give the parameter file the FMU was built from (--params "
                         "P.json), or build the FMU from the parameters compared with "
                         "('tcp-muscle build-fmu --params P.json')")
    return kind
