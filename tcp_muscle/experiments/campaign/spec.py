"""A campaign spec: a TOML file naming plants x controllers x scenarios x seeds.

:func:`load_spec` reads and checks the whole file before anything runs and expands it into
:class:`Run` objects, each with its fully resolved settings (plain JSON values: numbers,
strings, lists, tables) and a stable id, the hash of those settings. Every error is a
:class:`SpecError`: one line naming the file, the key, its value and what is allowed.

Tables (all optional except ``[[controller]]`` and ``[[scenario]]``)::

    [campaign]        name, seeds = [0], bound = false, worst = 3
    [model]           preset = "paper_3x3" | params = "model.json"   (the controllers' model)
    [limits]          t_max [K], p_max [W], dt [s], noise [m]
    [plant]           kind = "fmu" | "library", fmu = "muscle.fmu", nominal = true
    [plant.structure] length_delay [s], T_lag [s], T_sensor = "core" | "surface",
                      two_node = {conductance_ratio, core_fraction}   (``STRUCTURES``)
    [[plant.case]]    name, scale = {param = factor}, set = {param = value}
    [plant.grid]      param = [factor, ...]            (every combination)
    [plant.monte_carlo] samples, seed, param = {dist = "normal", mean, std} |
                      {dist = "lognormal", sigma} | {dist = "uniform", low, high}
    [[controller]]    name, type = "mpc" | "pid", use_temperature, solver, k_sigma,
                      strain_limit, t0_guess, mpc = {...}, estimator = {...}, and what the
                      estimator is told: sensor_delay [s], T_sensor_lag [s], T_sensor_at,
                      length_sensor_lag [s] (in a run's settings only when given, so the
                      ids of the runs without it stay); the MPC's solver (default "c",
                      ``run.DEFAULT_SOLVER``) likewise
    [[scenario]]      name, builtin (default: name) | reference = "ref.csv", duration,
                      load, load_steps = [[t, N]], t_amb, ambient_steps = [[t, K]],
                      tell_ambient

Scale factors multiply the model's value of a parameter; ``set`` gives it outright. Paths are
relative to the spec file. Labels (case, controller and scenario names) are not part of a
run's settings, so renaming one does not change any id.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tcp_muscle.model import Params, presets

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: bumped when the meaning of the resolved settings changes (part of every id)
SETTINGS_VERSION = 1

#: Structural plant options of ``[plant.structure]``: name -> meaning (the sensors of
#: :func:`tcp_muscle.runtime.sensors.structural_plant` and the two-node variant of
#: :func:`tcp_muscle.runtime.sensors.two_node_params`).
STRUCTURES: dict[str, str] = {
    "length_delay": "delay of the length measurement [s], >= 0 (whole samples)",
    "T_lag": "time constant of the thermometer [s], >= 0",
    "T_sensor": "where the thermometer sits: core or surface (surface: a two-node plant)",
    "two_node": "the plant as a two-node thermal variant with the same steady state and slow "
                "time constant: { conductance_ratio = 10 (> 1), core_fraction = 0.5 (0-1) } "
                "(library plant)",
}

DISTRIBUTIONS = {"normal": ("mean", "std"), "lognormal": ("sigma",), "uniform": ("low", "high")}


class SpecError(ValueError):
    """A campaign spec that cannot run: one line naming the file, the key and the problem."""


@dataclass(frozen=True)
class Run:
    """One closed-loop run of a campaign.

    Attributes
    ----------
    run_id : str
        16 hex digits of the SHA-256 of ``settings`` (canonical JSON).
    plant, controller, scenario : str
        The labels of the spec's plant case, controller and scenario.
    seed : int
        The measurement-noise seed.
    settings : dict
        The fully resolved settings (JSON values), all a worker needs to run it.
    """

    run_id: str
    plant: str
    controller: str
    scenario: str
    seed: int
    settings: dict


@dataclass(frozen=True)
class CampaignSpec:
    """A checked campaign: its runs (distinct ids, spec order) and what the report keeps."""

    path: Path
    name: str
    runs: tuple[Run, ...]
    worst: int
    fmu: Path | None            # a user's FMU file, or None (the FMU built from the model)
    model: Params
    duplicates: int             # runs of the spec whose settings repeat an earlier run's
    perturbed: tuple[str, ...]  # parameter names the plant section changes
    data: dict = dataclasses.field(default_factory=dict, compare=False)  # the parsed TOML

    def by_id(self) -> dict[str, Run]:
        """The runs by id."""
        return {r.run_id: r for r in self.runs}


def canonical(settings: Mapping[str, Any]) -> str:
    """Canonical JSON of ``settings`` (sorted keys, exact float repr)."""
    return json.dumps(settings, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(settings: Mapping[str, Any]) -> str:
    """The stable id of a run: 16 hex digits of the SHA-256 of its canonical settings."""
    return hashlib.sha256(canonical(settings).encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------ key checks
class _Ctx:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, msg: str) -> SpecError:
        return SpecError(f"{self.path.name}: {key}: {msg}")

    def table(self, data: Any, key: str, allowed: set[str] | None) -> dict:
        if not isinstance(data, dict):
            raise self.fail(key, f"expected a table, got {data!r}")
        if allowed is not None:
            for k in data:
                if k not in allowed:
                    raise self.fail(f"{key}.{k}" if key else k,
                                    f"unknown key; allowed in {key or 'the top level'}: "
                                    f"{', '.join(sorted(allowed))}")
        return data

    def number(self, data: dict, key: str, full: str, default: Any = None, *,
               lo: float | None = None, lo_open: bool = False, hi: float | None = None,
               unit: str = "") -> Any:
        if key not in data:
            return default
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(full, f"{v!r} must be a finite number{_u(unit)}")
        bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
        if bad_lo or (hi is not None and v > hi):
            rng = (f"{'>' if lo_open else '>='} {lo:g}" if lo is not None else "") + (
                f"{' and ' if lo is not None else ''}<= {hi:g}" if hi is not None else "")
            raise self.fail(full, f"{v!r}{_u(unit)} is out of range; allowed: {rng}{_u(unit)}")
        return float(v)

    def typed(self, data: dict, key: str, full: str, kind: type, default: Any = None) -> Any:
        if key not in data:
            return default
        v = data[key]
        if kind is int and (isinstance(v, bool) or not isinstance(v, int)):
            raise self.fail(full, f"{v!r} must be an integer")
        if kind is not int and not isinstance(v, kind):
            raise self.fail(full, f"{v!r} must be a {kind.__name__}")
        return v

    def file(self, value: Any, full: str) -> Path:
        if not isinstance(value, str) or not value:
            raise self.fail(full, f"{value!r} must be a file name")
        p = Path(value)
        p = p if p.is_absolute() else self.path.parent / p
        if not p.is_file():
            raise self.fail(full, f"{value!r}: no such file ({p})")
        return p


def _u(unit: str) -> str:
    return f" {unit}" if unit else ""


def _steps(ctx: _Ctx, value: Any, full: str, unit: str) -> list[list[float]]:
    ok = isinstance(value, list) and all(
        isinstance(s, list) and len(s) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in s) for s in value)
    if not ok:
        raise ctx.fail(full, f"{value!r} must be a list of [time s, value {unit}] pairs")
    return [[float(a), float(b)] for a, b in value]


# ------------------------------------------------------------------------------ sections
_TOP = {"campaign", "model", "limits", "plant", "controller", "scenario"}
_CAMPAIGN = {"name", "seeds", "bound", "worst"}
_LIMITS = {"t_max", "p_max", "dt", "noise"}
_PLANT = {"kind", "fmu", "nominal", "structure", "case", "grid", "monte_carlo"}
_CONTROLLER = {"name", "type", "use_temperature", "solver", "k_sigma", "strain_limit",
               "t0_guess", "mpc", "estimator", "sensor_delay", "T_sensor_lag", "T_sensor_at",
               "length_sensor_lag"}
_SCENARIO = {"name", "builtin", "reference", "duration", "load", "load_steps", "t_amb",
             "ambient_steps", "tell_ambient"}


def _model(ctx: _Ctx, data: dict) -> Params:
    m = ctx.table(data.get("model", {}), "model", {"preset", "params"})
    if "params" in m:
        if "preset" in m:
            raise ctx.fail("model", "give preset or params, not both")
        f = ctx.file(m["params"], "model.params")
        try:
            return Params.from_json(str(f))
        except (ValueError, TypeError, KeyError) as e:
            raise ctx.fail("model.params", f"{m['params']!r}: {_line(e)}") from None
    name = ctx.typed(m, "preset", "model.preset", str, "paper_3x3")
    if name not in presets.PRESETS:
        raise ctx.fail("model.preset", f"{name!r} is unknown; allowed: "
                       f"{', '.join(presets.PRESETS)}")
    return presets.get(name)


def _param_names() -> dict[str, Any]:
    return {f.name: f.default for f in dataclasses.fields(Params)}


def _factor_table(ctx: _Ctx, data: Any, full: str, numeric: bool = True) -> dict[str, Any]:
    names = _param_names()
    t = ctx.table(data, full, set(names))
    out = {}
    for k, v in t.items():
        if numeric:
            out[k] = ctx.number(t, k, f"{full}.{k}", lo=0.0, lo_open=True)
        else:
            out[k] = v
    return out


def _plant_params(ctx: _Ctx, base: Params, scale: dict[str, float], set_: dict[str, Any],
                  key: str, base_d: dict[str, Any] | None = None) -> Params:
    values = dict(base_d) if base_d is not None else base.to_dict()
    for k, f in scale.items():
        if isinstance(values[k], bool) or not isinstance(values[k], (int, float)):
            raise ctx.fail(f"{key}.scale.{k}", f"{k} is not a number ({values[k]!r}): use set")
        values[k] = values[k] * f
    values.update(set_)
    try:
        return Params.from_dict(values)
    except (ValueError, TypeError) as e:
        raise ctx.fail(key, _line(e)) from None


def _plants(ctx: _Ctx, data: dict, base: Params) -> tuple[list[tuple[str, Params]], dict,
                                                          Path | None, str, set[str]]:
    pl = ctx.table(data.get("plant", {}), "plant", _PLANT)
    kind = ctx.typed(pl, "kind", "plant.kind", str, "fmu")
    if kind not in ("fmu", "library"):
        raise ctx.fail("plant.kind", f"{kind!r} is unknown; allowed: fmu, library")
    fmu = None
    if "fmu" in pl:
        if kind != "fmu":
            raise ctx.fail("plant.fmu", "an FMU file with kind = 'library': choose one")
        fmu = ctx.file(pl["fmu"], "plant.fmu")
        from tcp_muscle.runtime.fmu_file import check_fmu_file

        try:
            check_fmu_file(fmu, "plant.fmu")
        except (ValueError, FileNotFoundError) as e:
            raise ctx.fail("plant.fmu", _line(e)) from None
        from tcp_muscle.runtime.fmu_file import fmu_params

        own = fmu_params(fmu)        # a user's FMU: perturbations scale its own values
        if own is None and any(k in pl for k in ("case", "grid", "monte_carlo")):
            raise ctx.fail("plant.fmu", f"{fmu.name!r} does not carry a complete parameter "
                           "set, so its parameters cannot be perturbed")
        base = own if own is not None else base
    structure = _structure(ctx, pl.get("structure", {}), kind)
    changed: set[str] = set()
    plants: list[tuple[str, Params]] = []
    if ctx.typed(pl, "nominal", "plant.nominal", bool, True):
        plants.append(("nominal", base))
    cases = pl.get("case", [])
    if not isinstance(cases, list):
        raise ctx.fail("plant.case", "must be an array of tables ([[plant.case]])")
    seen = set()
    for i, c in enumerate(cases):
        key = f"plant.case[{i}]"
        c = ctx.table(c, key, {"name", "scale", "set"})
        name = ctx.typed(c, "name", f"{key}.name", str)
        if not name:
            raise ctx.fail(f"{key}.name", "missing: every case needs a name")
        if name in seen or (name == "nominal" and plants and plants[0][0] == "nominal"):
            raise ctx.fail(f"{key}.name", f"{name!r} is used twice")
        seen.add(name)
        scale = _factor_table(ctx, c.get("scale", {}), f"{key}.scale")
        set_ = _factor_table(ctx, c.get("set", {}), f"{key}.set", numeric=False)
        changed |= set(scale) | set(set_)
        plants.append((name, _plant_params(ctx, base, scale, set_, key)))
    base_d = base.to_dict()
    if "grid" in pl:
        grid = ctx.table(pl["grid"], "plant.grid", set(_param_names()))
        if not grid:
            raise ctx.fail("plant.grid", "empty: give at least one parameter = [factor, ...] "
                           "(or remove the table)")
        axes = []
        for k, v in grid.items():
            if not (isinstance(v, list) and v and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool)
                    and math.isfinite(x) and x > 0 for x in v)):
                raise ctx.fail(f"plant.grid.{k}", f"{v!r} must be a non-empty list of "
                               "factors > 0")
            axes.append([(k, float(x)) for x in v])
        changed |= set(grid)
        for combo in itertools.product(*axes):
            name = " ".join(f"{k} x{f:g}" for k, f in combo)
            plants.append((name, _plant_params(ctx, base, dict(combo), {}, "plant.grid",
                                               base_d)))
    if "monte_carlo" in pl:
        plants += _monte_carlo(ctx, pl["monte_carlo"], base)
        changed |= set(pl["monte_carlo"]) - {"samples", "seed"}
    if not plants:
        raise ctx.fail("plant", "no plant: nominal = false and no case, grid or monte_carlo")
    if "two_node" in structure:
        from tcp_muscle.runtime.sensors import two_node_params

        tn = structure["two_node"]
        try:
            plants = [(n, two_node_params(pp, tn["conductance_ratio"], tn["core_fraction"]))
                      for n, pp in plants]
        except ValueError as e:
            raise ctx.fail("plant.structure.two_node", _line(e)) from None
    for n, pp in plants:
        if kind == "fmu" and (pp.thermal_nodes != "one" or pp.heat_loss_model != "linear"):
            raise ctx.fail("plant.kind", f"plant {n!r} has thermal_nodes = "
                           f"{pp.thermal_nodes!r}, heat_loss_model = {pp.heat_loss_model!r}: "
                           "the FMU carries one node with linear heat loss; use kind = "
                           "'library'")
        if structure.get("T_sensor") == "surface" and pp.thermal_nodes != "two":
            raise ctx.fail("plant.structure.T_sensor", f"'surface' needs a two-node plant; "
                           f"plant {n!r} has thermal_nodes = {pp.thermal_nodes!r} (add "
                           "two_node, or set thermal_nodes = 'two' in its case)")
    return plants, structure, fmu, kind, changed


def _structure(ctx: _Ctx, data: Any, kind: str) -> dict[str, Any]:
    key = "plant.structure"
    st = ctx.table(data, key, set(STRUCTURES))
    out: dict[str, Any] = {}
    for k in ("length_delay", "T_lag"):
        if k in st:
            out[k] = ctx.number(st, k, f"{key}.{k}", lo=0.0, unit="s")
    if "T_sensor" in st:
        v = st["T_sensor"]
        if v not in ("core", "surface"):
            raise ctx.fail(f"{key}.T_sensor", f"{v!r} is unknown; allowed: core, surface")
        out["T_sensor"] = v
    if "two_node" in st:
        tk = f"{key}.two_node"
        tn = ctx.table(st["two_node"], tk, {"conductance_ratio", "core_fraction"})
        if kind != "library":
            raise ctx.fail(tk, "a two-node plant needs kind = 'library' (the FMU carries one "
                           "thermal node)")
        ratio = ctx.number(tn, "conductance_ratio", f"{tk}.conductance_ratio", 10.0, lo=1.0,
                           lo_open=True)
        frac = ctx.number(tn, "core_fraction", f"{tk}.core_fraction", 0.5, lo=0.0,
                          lo_open=True, hi=1.0)
        if frac >= 1.0:
            raise ctx.fail(f"{tk}.core_fraction", f"{frac!r} is out of range; allowed: (0, 1)")
        out["two_node"] = {"conductance_ratio": ratio, "core_fraction": frac}
    return out


def _monte_carlo(ctx: _Ctx, data: Any, base: Params) -> list[tuple[str, Params]]:
    key = "plant.monte_carlo"
    mc = ctx.table(data, key, set(_param_names()) | {"samples", "seed"})
    n = ctx.typed(mc, "samples", f"{key}.samples", int)
    if n is None or n < 1:
        raise ctx.fail(f"{key}.samples", f"{n!r}: give a number of samples >= 1")
    seed = ctx.typed(mc, "seed", f"{key}.seed", int, 0)
    if seed < 0:
        raise ctx.fail(f"{key}.seed", f"{seed!r} must be >= 0")
    dists: dict[str, tuple[str, dict[str, float]]] = {}
    for k in sorted(set(mc) - {"samples", "seed"}):
        d = ctx.table(mc[k], f"{key}.{k}", {"dist", *itertools.chain(*DISTRIBUTIONS.values())})
        kind = d.get("dist")
        if kind not in DISTRIBUTIONS:
            raise ctx.fail(f"{key}.{k}.dist", f"{kind!r} is unknown; allowed: "
                           f"{', '.join(DISTRIBUTIONS)}")
        extra = set(d) - {"dist", *DISTRIBUTIONS[kind]}
        if extra:
            raise ctx.fail(f"{key}.{k}.{sorted(extra)[0]}", f"not a setting of dist = {kind!r}; "
                           f"allowed: {', '.join(DISTRIBUTIONS[kind])}")
        args: dict[str, float] = {}
        for arg in DISTRIBUTIONS[kind]:
            if arg not in d:
                raise ctx.fail(f"{key}.{k}.{arg}", f"missing (dist = {kind!r} needs "
                               f"{', '.join(DISTRIBUTIONS[kind])})")
            args[arg] = ctx.number(d, arg, f"{key}.{k}.{arg}", lo=0.0, lo_open=True)
        if kind == "uniform" and not args["low"] < args["high"]:
            raise ctx.fail(f"{key}.{k}", f"low = {args['low']!r} must be below "
                           f"high = {args['high']!r}")
        dists[k] = (kind, args)
    if not dists:
        raise ctx.fail(key, "no parameter to perturb")
    rng = np.random.default_rng(seed)
    base_d = base.to_dict()
    out = []
    for i in range(n):
        scale = {}
        for k, (kind, a) in dists.items():          # sorted names: a fixed draw order
            if kind == "normal":
                f = rng.normal(a["mean"], a["std"])
            elif kind == "lognormal":
                f = math.exp(rng.normal(0.0, a["sigma"]))
            else:
                f = rng.uniform(a["low"], a["high"])
            if not f > 0:
                raise ctx.fail(f"{key}.{k}", f"sample {i} drew the factor {f!r} <= 0; narrow "
                               "the distribution")
            scale[k] = float(f)
        out.append((f"mc{i:04d}", _plant_params(ctx, base, scale, {}, f"{key} sample {i}",
                                                base_d)))
    return out


def _controllers(ctx: _Ctx, data: dict) -> list[tuple[str, dict]]:
    from tcp_muscle.controllers.estimator import EKFSettings
    from tcp_muscle.controllers.mpc import MPCSettings

    from .run import DEFAULT_SOLVER

    items = data.get("controller")
    if not isinstance(items, list) or not items:
        raise ctx.fail("controller", "missing: give at least one [[controller]] table")
    out, seen = [], set()
    mpc_keys = {f.name for f in dataclasses.fields(MPCSettings)} - {
        "dt", "T_max", "P_max", "T_amb", "solver"}
    ekf_keys = {f.name for f in dataclasses.fields(EKFSettings)} - {
        "dt", "T_amb", "use_temperature", "sigma_length"}
    for i, c in enumerate(items):
        key = f"controller[{i}]"
        c = ctx.table(c, key, _CONTROLLER)
        kind = ctx.typed(c, "type", f"{key}.type", str)
        if kind not in ("mpc", "pid"):
            raise ctx.fail(f"{key}.type", f"{kind!r} is unknown; allowed: mpc, pid")
        name = ctx.typed(c, "name", f"{key}.name", str, kind)
        if name in seen:
            raise ctx.fail(f"{key}.name", f"{name!r} is used twice")
        seen.add(name)
        if kind == "pid":
            for k in ("solver", "k_sigma", "t0_guess", "mpc", "estimator"):
                if k in c:
                    raise ctx.fail(f"{key}.{k}", "an MPC setting; this controller is a PID")
        solver = ctx.typed(c, "solver", f"{key}.solver", str,
                           DEFAULT_SOLVER if kind == "mpc" else "gn")
        if solver not in ("gn", "c", "sqpmethod", "ipopt"):
            raise ctx.fail(f"{key}.solver", f"{solver!r} is unknown; allowed: gn, c, "
                           "sqpmethod, ipopt")
        mpc = ctx.table(c.get("mpc", {}), f"{key}.mpc", mpc_keys)
        est = ctx.table(c.get("estimator", {}), f"{key}.estimator", ekf_keys)
        for sect, cls, values in (("mpc", MPCSettings, mpc), ("estimator", EKFSettings, est)):
            try:                    # the controllers' own checks (type, range, shape)
                cls(**values)
            except (ValueError, TypeError) as e:
                name = str(e).split(" ", 1)[0]
                raise ctx.fail(f"{key}.{sect}.{name}" if name in values else f"{key}.{sect}",
                               _line(e)) from None
        out.append((name, {
            "type": kind,
            "use_temperature": ctx.typed(c, "use_temperature", f"{key}.use_temperature",
                                         bool, False),
            # the solver is in the settings (and the id) when the spec names it; an MPC that
            # leaves it to the default has none (DEFAULT_SOLVER); a PID keeps the "gn" it
            # always had (it has no solver): their ids stay as they were
            **({"solver": solver} if "solver" in c or kind == "pid" else {}),
            "k_sigma": ctx.number(c, "k_sigma", f"{key}.k_sigma", 2.0, lo=0.0),
            "strain_limit": ctx.typed(c, "strain_limit", f"{key}.strain_limit", bool, True),
            "T0_guess": ctx.number(c, "t0_guess", f"{key}.t0_guess", None, lo=0.0,
                                   lo_open=True, unit="K"),
            "mpc": dict(sorted(mpc.items())), "estimator": dict(sorted(est.items())),
            "sensor_delay": ctx.number(c, "sensor_delay", f"{key}.sensor_delay", 0.0, lo=0.0,
                                       unit="s"),
            "T_sensor_lag": ctx.number(c, "T_sensor_lag", f"{key}.T_sensor_lag", 0.0, lo=0.0,
                                       unit="s"),
            "T_sensor_at": _choice(ctx, c, "T_sensor_at", f"{key}.T_sensor_at",
                                   ("core", "surface"), "core"),
        } | ({"length_sensor_lag": ctx.number(c, "length_sensor_lag",
                                              f"{key}.length_sensor_lag", 0.0, lo=0.0,
                                              unit="s")} if "length_sensor_lag" in c else {})))
    return out


def _choice(ctx: _Ctx, data: dict, key: str, full: str, allowed: tuple[str, ...],
            default: str) -> str:
    v = data.get(key, default)
    if v not in allowed:
        raise ctx.fail(full, f"{v!r} is unknown; allowed: {', '.join(allowed)}")
    return v


def _scenarios(ctx: _Ctx, data: dict, model: Params) -> list[tuple[str, dict]]:
    from tcp_muscle.experiments.loop import TrackingSettings
    from tcp_muscle.experiments.scenarios import SCENARIOS, read_reference_csv

    items = data.get("scenario")
    if not isinstance(items, list) or not items:
        raise ctx.fail("scenario", "missing: give at least one [[scenario]] table")
    out, seen = [], set()
    for i, s in enumerate(items):
        key = f"scenario[{i}]"
        s = ctx.table(s, key, _SCENARIO)
        name = ctx.typed(s, "name", f"{key}.name", str)
        if not name:
            raise ctx.fail(f"{key}.name", "missing: every scenario needs a name")
        if name in seen:
            raise ctx.fail(f"{key}.name", f"{name!r} is used twice")
        seen.add(name)
        duration = ctx.number(s, "duration", f"{key}.duration", None, lo=0.0, lo_open=True,
                              unit="s")
        res: dict[str, Any] = {"builtin": None, "reference": None}
        if "reference" in s:
            if "builtin" in s:
                raise ctx.fail(f"{key}.reference", "give builtin or reference, not both")
            f = ctx.file(s["reference"], f"{key}.reference")
            try:
                t, y = read_reference_csv(f)
            except (ValueError, FileNotFoundError) as e:
                raise ctx.fail(f"{key}.reference", _line(e)) from None
            res["reference"] = {"time": [float(x) for x in t],
                                "contraction": [float(x) for x in y]}
            if duration is None:
                duration = float(t[-1]) if t[-1] > 0 else 60.0
            base_load, base_steps, base_amb, base_amb_steps = 0.981, [], 298.15, []
        else:
            b = ctx.typed(s, "builtin", f"{key}.builtin", str, name)
            if b not in SCENARIOS:
                raise ctx.fail(f"{key}.builtin" if "builtin" in s else f"{key}.name",
                               f"{b!r} is not a built-in scenario; allowed: "
                               f"{', '.join(sorted(SCENARIOS))} (or give reference = FILE.csv)")
            res["builtin"] = b
            try:       # the scenario as a run builds it (the standard one for the model)
                sc = TrackingSettings(scenario=b, duration=duration, params=model,
                                      T_amb=ctx.number(s, "t_amb", f"{key}.t_amb", 298.15,
                                                       lo=0.0, lo_open=True, unit="K"),
                                      load=ctx.number(s, "load", f"{key}.load", None,
                                                      lo=0.0, unit="N")).make_scenario()
            except ValueError as e:
                raise ctx.fail(key, _line(e)) from None
            duration = sc.duration
            base_load, base_steps = sc.load, [list(map(float, x)) for x in sc.load_steps]
            base_amb, base_amb_steps = sc.T_amb, [list(map(float, x)) for x in sc.ambient_steps]
        res["duration"] = float(duration)
        res["load"] = ctx.number(s, "load", f"{key}.load", base_load, lo=0.0, unit="N")
        res["load_steps"] = (_steps(ctx, s["load_steps"], f"{key}.load_steps", "N")
                             if "load_steps" in s else base_steps)
        for t_s, F in res["load_steps"]:
            if t_s < 0 or F < 0:
                raise ctx.fail(f"{key}.load_steps", f"[{t_s}, {F}]: time must be >= 0 s and "
                               "load >= 0 N")
        res["T_amb"] = ctx.number(s, "t_amb", f"{key}.t_amb", base_amb, lo=0.0, lo_open=True,
                                  unit="K")
        res["ambient_steps"] = (_steps(ctx, s["ambient_steps"], f"{key}.ambient_steps", "K")
                                if "ambient_steps" in s else base_amb_steps)
        res["tell_ambient"] = ctx.typed(s, "tell_ambient", f"{key}.tell_ambient", bool, False)
        out.append((name, res))
    return out


def _line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


# ------------------------------------------------------------------------------ entry point
def load_spec(path: str | Path,
              edit: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> CampaignSpec:
    """Read, check and expand the campaign spec at ``path`` (TOML).

    Every run's settings are also checked the way a run checks them
    (:meth:`~tcp_muscle.experiments.loop.TrackingSettings.check`), so a spec that loads runs.
    ``edit``, if given, changes the parsed TOML (a dict) before it is checked (a shortened
    variant of a shipped spec).

    Raises
    ------
    SpecError
        One line naming the file and the key: unknown keys, wrong types, values out of
        range, missing files, parameters outside their range.
    """
    from .run import settings_to_tracking

    path = Path(path)
    ctx = _Ctx(path)
    if not path.is_file():
        raise SpecError(f"{path}: no such spec file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"{path.name}: not valid TOML: {_line(e)}") from None
    if edit is not None:
        data = edit(data)
    ctx.table(data, "", _TOP)
    camp = ctx.table(data.get("campaign", {}), "campaign", _CAMPAIGN)
    name = ctx.typed(camp, "name", "campaign.name", str, path.stem)
    seeds = camp.get("seeds", [0])
    if not (isinstance(seeds, list) and seeds and all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise ctx.fail("campaign.seeds", f"{seeds!r} must be a non-empty list of integers >= 0")
    bound = ctx.typed(camp, "bound", "campaign.bound", bool, False)
    worst = ctx.typed(camp, "worst", "campaign.worst", int, 3)
    if worst < 0:
        raise ctx.fail("campaign.worst", f"{worst!r} must be >= 0")
    model = _model(ctx, data)
    lim = ctx.table(data.get("limits", {}), "limits", _LIMITS)
    limits = {
        "T_max": ctx.number(lim, "t_max", "limits.t_max", 393.15, unit="K"),
        "P_max": ctx.number(lim, "p_max", "limits.p_max", None, lo=0.0, lo_open=True,
                            unit="W"),
        "dt": ctx.number(lim, "dt", "limits.dt", 0.2, lo=0.0, lo_open=True, unit="s"),
        "noise_length": ctx.number(lim, "noise", "limits.noise", 1e-5, lo=0.0, unit="m"),
    }
    plants, structure, fmu, kind, changed = _plants(ctx, data, model)
    if fmu is not None and changed:
        _check_fmu_parameters(ctx, fmu, changed)
    fmu_ref: Any = "built"
    if fmu is not None:
        fmu_ref = {"sha256": hashlib.sha256(fmu.read_bytes()).hexdigest(), "file": fmu.name}
    controllers = _controllers(ctx, data)
    scenarios = _scenarios(ctx, data, model)
    model_d = model.to_dict()
    if fmu is not None:
        from tcp_muscle.runtime.fmu_file import fmu_params

        own_params = fmu_params(fmu) is not None     # else the FMU runs its own values
    else:
        own_params = True
    # each plant's parameters as JSON values once (shared by its runs)
    plant_d = {id(pp): pp.to_dict() if own_params else None for _, pp in plants}
    runs: dict[str, Run] = {}
    total = 0
    for (pname, pp), (cname, c), (sname, s), seed in itertools.product(
            plants, controllers, scenarios, seeds):
        total += 1
        settings = {
            "version": SETTINGS_VERSION, "model": model_d,
            "plant": {"kind": kind, "fmu": fmu_ref, "params": plant_d[id(pp)],
                      "structure": dict(sorted(structure.items()))},
            "controller": c, "scenario": s, "seed": int(seed), "bound": bound, **limits,
        }
        rid = run_id(settings)
        if rid not in runs:
            runs[rid] = Run(rid, pname, cname, sname, int(seed), settings)
    checked = set()
    for r in runs.values():        # the run's own checks, mapped to the spec's keys
        key = canonical({k: v for k, v in r.settings.items() if k not in ("plant", "model")})
        if key in checked:         # the checks do not look at the parameters
            continue
        checked.add(key)
        try:
            settings_to_tracking(r.settings, fmu).check()
        except ValueError as e:
            raise ctx.fail(_key_of(str(e), r), _line(e)) from None
    return CampaignSpec(path.resolve(), name, tuple(runs.values()), worst, fmu, model,
                        total - len(runs), tuple(sorted(changed)), data)


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a parsed TOML document (``a.b``, ``a[0].b``) and their values."""
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out |= _flat(v, f"{prefix}.{k}" if prefix else str(k))
        return out or {prefix: {}}
    if isinstance(data, list) and data and all(isinstance(x, dict) for x in data):
        out = {}
        for i, v in enumerate(data):
            out |= _flat(v, f"{prefix}[{i}]")
        return out
    return {prefix: data}


def differing_keys(a: dict, b: dict) -> list[str]:
    """The dotted keys whose values differ between two parsed specs (or exist in one)."""
    fa, fb = _flat(json.loads(json.dumps(a, default=str))), _flat(
        json.loads(json.dumps(b, default=str)))
    return sorted(k for k in set(fa) | set(fb) if fa.get(k, _MISSING) != fb.get(k, _MISSING))


_MISSING = object()


def _key_of(message: str, r: Run) -> str:
    keys = {"T_max": "limits.t_max", "P_max": "limits.p_max", "dt": "limits.dt",
            "noise_length": "limits.noise", "T_amb": f"scenario {r.scenario!r}: t_amb",
            "load": f"scenario {r.scenario!r}: load",
            "ambient step": f"scenario {r.scenario!r}: ambient_steps"}
    for k, v in keys.items():
        if message.startswith(k):
            return v
    return f"run {r.plant!r} x {r.controller!r} x {r.scenario!r}"


def _check_fmu_parameters(ctx: _Ctx, fmu: Path, names: set[str]) -> None:
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    params = {v.name for v in md.modelVariables if v.causality == "parameter"}
    missing = sorted(names - params)
    if missing:
        raise ctx.fail("plant.fmu", f"{fmu.name!r} has no parameter {missing[0]!r} to perturb")
