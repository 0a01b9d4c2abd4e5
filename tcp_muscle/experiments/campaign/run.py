"""One campaign run: resolved settings -> a closed-loop experiment -> one result row.

:func:`execute` is what a worker runs. It is a plain function of the run's settings and the
FMU's bytes, so it runs the same on any machine and in any order; the measurement noise comes
from the run's own seed. A plant error (the plant refusing a state) is a result
(``status = "plant_error"``); any other exception leaves the function, so the scheduler can
retry the run and finally record it as failed.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tcp_muscle.model import Params

#: the MPC's solver when a controller of the spec leaves it out (then absent from the run's
#: settings and id): the C core, whose rows equal the Python solve's ("gn") within 1e-6
#: relative (tests/test_campaign.py)
DEFAULT_SOLVER = "c"

#: the result columns measured by wall clock: they differ between repeats of the same run
TIMING_COLUMNS = ("solve_p50_ms", "solve_p95_ms", "solve_max_ms", "wall_s")

#: the metric columns of a result row, in table order
METRICS = ("status", "error", "plant_error_limit", "rmse", "rmse_bound", "rmse_over_bound",
           "max_abs_error_settled", "max_hold_offset", "max_temperature", "T_max", "P_max",
           "temperature_margin", "limit_violations", "energy_J", *TIMING_COLUMNS)


def settings_to_tracking(settings: dict, fmu_path: Path | None = None):
    """The :class:`~tcp_muscle.experiments.loop.TrackingSettings` of a run's settings
    (``fmu_path``: the plant's FMU file when the plant is an FMU)."""
    from tcp_muscle.experiments.loop import TrackingSettings
    from tcp_muscle.experiments.scenarios import reference_from_points

    c, s, pl = settings["controller"], settings["scenario"], settings["plant"]
    ref = None
    if s["reference"] is not None:
        ref = reference_from_points(s["reference"]["time"], s["reference"]["contraction"])
    model = Params.from_dict(settings["model"])
    plant_p = None if pl["params"] is None else Params.from_dict(pl["params"])
    return TrackingSettings(
        controller=c["type"], scenario=s["builtin"], reference=ref, duration=s["duration"],
        load=s["load"], load_steps=[tuple(x) for x in s["load_steps"]], T_amb=s["T_amb"],
        ambient_steps=[tuple(x) for x in s["ambient_steps"]], tell_ambient=s["tell_ambient"],
        params=model, plant=pl["kind"], plant_params=plant_p,
        fmu_path=fmu_path if pl["kind"] == "fmu" else None, dt=settings["dt"],
        T_max=settings["T_max"], P_max=settings["P_max"], T0_guess=c["T0_guess"],
        noise_length=settings["noise_length"], seed=settings["seed"],
        use_temperature=c["use_temperature"], solver=c.get("solver", DEFAULT_SOLVER),
        bound=settings["bound"],
        strain_limit=c["strain_limit"], k_sigma=c["k_sigma"], mpc=dict(c["mpc"]),
        estimator=dict(c["estimator"]), sensor_delay=c["sensor_delay"],
        T_sensor_lag=c["T_sensor_lag"], T_sensor_at=c["T_sensor_at"],
        length_sensor_lag=c.get("length_sensor_lag", 0.0))


def with_structure(st, settings: dict):
    """``st`` with its plant made and wrapped in the sensors of the run's
    ``[plant.structure]`` (:func:`tcp_muscle.runtime.sensors.structural_plant`); returns
    ``(settings, plant)``, ``plant`` None (and ``st`` unchanged) when the plant has no sensor
    structure. The caller closes the plant."""
    sensors = {k: v for k, v in settings["plant"]["structure"].items()
               if k in ("length_delay", "T_lag", "T_sensor")}
    if not sensors:
        return st, None
    import dataclasses

    from tcp_muscle.experiments.loop import make_plant
    from tcp_muscle.model import presets
    from tcp_muscle.runtime.sensors import structural_plant

    sc = st.make_scenario()
    model = st.params or presets.paper_3x3()
    inner = make_plant(st.plant, model, sc.T_amb if st.T0 is None else st.T0, sc.T_amb,
                       sc.load, st.noise_length, st.seed, st.fmu_path, st.plant_params)
    plant = structural_plant(inner, sensors.get("length_delay", 0.0),
                             sensors.get("T_lag", 0.0), sensors.get("T_sensor", "core"))
    return dataclasses.replace(st, plant=plant, fmu_path=None), plant


def _fmu_dir() -> Path:
    return Path(tempfile.gettempdir()) / "tcp-muscle-campaign"


def fmu_file(fmu: bytes | str | Path | None) -> Path | None:
    """A local FMU file for ``fmu``.

    Bytes are written once to a file named by their hash in this machine's temporary folder
    (so every machine of a cluster has its own copy); ``"sha256:<digest>"`` names such a file
    already written; any other string or path is a file name, as it is.
    """
    if fmu is None:
        return None
    if isinstance(fmu, str) and fmu.startswith("sha256:"):
        target = _fmu_dir() / f"{fmu[7:]}.fmu"
        if not target.is_file():
            raise FileNotFoundError(f"the campaign's FMU {fmu} is not on this worker "
                                    f"({target})")
        return target
    if isinstance(fmu, (str, Path)):
        return Path(fmu)
    digest = hashlib.sha256(fmu).hexdigest()[:20]
    d = _fmu_dir()
    target = d / f"{digest}.fmu"
    if not target.is_file():
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".part")
        with os.fdopen(fd, "wb") as fh:
            fh.write(fmu)
        os.replace(tmp, target)     # atomic: concurrent workers leave one complete file
    return target


def execute(settings: dict, fmu: bytes | str | Path | None = None,
            trace: bool = False) -> dict[str, Any]:
    """Run one campaign run and return ``{"metrics": {...}, "trace": {...} or None}``.

    Parameters
    ----------
    settings : dict
        The run's resolved settings (:attr:`~tcp_muscle.experiments.campaign.spec.Run.settings`).
    fmu : bytes or path, optional
        The plant's FMU (its bytes or a local path); unused for the library plant.
    trace : bool
        Also return the sample-by-sample trace (the arrays of
        :class:`~tcp_muscle.experiments.loop.Trace`, SI units).
    """
    return _execute(settings, fmu, None, trace)


def execute_to(settings: dict, fmu: bytes | str | Path | None, out: Path) -> dict[str, Any]:
    """:func:`execute` writing ``track.csv``, ``track.png`` and ``summary.json`` to ``out``
    (one simulation); ``summary.json`` is strict JSON (``null`` for an undefined number)."""
    import json

    res = _execute(settings, fmu, out, False)
    f = Path(out) / "summary.json"
    if f.is_file():
        data = json.loads(f.read_text())       # Python's reader takes the NaN it wrote
        f.write_text(json.dumps(_finite(data), indent=2, allow_nan=False))
    return res


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def _execute(settings: dict, fmu: bytes | str | Path | None, out: Path | None,
             trace: bool) -> dict[str, Any]:
    from tcp_muscle.experiments.loop import run_experiment

    t0 = time.perf_counter()
    st, plant = with_structure(settings_to_tracking(settings, fmu_file(fmu)), settings)
    try:
        s = run_experiment(st, out, png=out is not None, return_trace=True)
    finally:
        if plant is not None:
            plant.close()
    tr = s.pop("_trace")
    metrics = {
        "status": s["status"], "error": s.get("error", ""),
        "plant_error_limit": s.get("plant_error", {}).get("limit", ""),
        "rmse_bound": s.get("rmse_bound"), "rmse_over_bound": s.get("rmse_over_bound"),
        "temperature_margin": _num(s["max_temperature"]) - st.T_max,
        "wall_s": time.perf_counter() - t0,
        **{k: s[k] for k in ("rmse", "max_abs_error_settled", "max_hold_offset",
                             "max_temperature", "T_max", "P_max", "limit_violations",
                             "energy_J",
                             "solve_p50_ms", "solve_p95_ms", "solve_max_ms")},
    }
    for k, v in metrics.items():
        if isinstance(v, (np.floating, np.integer)):
            metrics[k] = v.item()
    return {"metrics": metrics, "trace": tr.as_dict() if trace else None}


def _num(x: Any) -> float:
    return float(x) if x is not None and math.isfinite(float(x)) else math.nan
