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
