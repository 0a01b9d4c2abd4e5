"""The parameter set of a run: a named preset or a JSON file written by ``Params.to_json``."""

from __future__ import annotations

from pathlib import Path

from tcp_muscle.model import Params, presets


def load_params(preset: str = "paper_3x3", params_file: str | Path | None = None) -> Params:
    """The parameters in ``params_file`` if given, else the preset named ``preset``.

    Parameters
    ----------
    preset : str
        a name of :data:`tcp_muscle.model.presets.PRESETS` (used when ``params_file`` is None).
    params_file : str or Path, optional
        a JSON parameter file (SI units, as written by :meth:`Params.to_json`).

    Raises
    ------
    FileNotFoundError
        ``params_file`` names no file.
    ValueError
        an unknown preset, or a file holding an invalid parameter set.
    """
    if params_file:
        if not Path(params_file).is_file():
            raise FileNotFoundError(f"params_file = {str(params_file)!r}: no such file")
        return Params.from_json(str(params_file))
    return presets.get(preset)
