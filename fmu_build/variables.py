"""The FMU's variable table: one source for the FMI layer's variable headers, the
modelDescription (:mod:`.fmi.description`) and ``docs/fmu.md``.

Each row is a dict with ``name``, ``causality`` (independent/input/local/output/parameter),
``variability`` (continuous/fixed/tunable), ``fmi_type`` (Float64/Int32/Boolean/String), ``unit``,
``display_unit``, ``description``, ``start``, ``min``, ``max``, ``nominal`` (None where not
meaningful) and ``range`` (the allowed values as text, used in error messages).
"""

from __future__ import annotations

import math
from typing import Any

from tcp_muscle.model import Params, coil_equilibrium, parameter_table, thermal
from tcp_muscle.model.coil import T_MAX, T_MIN
from tcp_muscle.model.parameters import range_text
from tcp_muscle.model.section import section_constants

#: Default hanging load: 100 g, the paper's load [N].
DEFAULT_LOAD = 0.981

#: Tunable-kind parameters that are nevertheless ``fixed`` in the FMU: they define the fabricated,
#: stress-free geometry (changing them mid-run would teleport the coil, not model physics).
FABRICATION = ("filament_radius", "filament_angle", "bundle_angle", "coil_radius", "coil_angle",
               "bias_angle", "coil_length", "T_ref")

#: Unit definitions: name -> (SI base-unit exponents, display units {name: (factor, offset)}),
#: display value = factor * value + offset (FMI 3.0 DisplayUnit).
UNITS: dict[str, tuple[dict[str, int], dict[str, tuple[float, float]]]] = {
    "1": ({}, {"%": (100.0, 0.0)}),
    "m": ({"m": 1}, {"mm": (1000.0, 0.0)}),
    "rad": ({"rad": 1}, {"deg": (180.0 / math.pi, 0.0)}),
    "rad/s": ({"rad": 1, "s": -1}, {"deg/s": (180.0 / math.pi, 0.0)}),
    "kg.m2": ({"kg": 1, "m": 2}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
    "K": ({"K": 1}, {"degC": (1.0, -273.15)}),
    "s": ({"s": 1}, {}),
    "K/s": ({"K": 1, "s": -1}, {}),
    "W": ({"kg": 1, "m": 2, "s": -3}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "N/m": ({"kg": 1, "s": -2}, {}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {"N.mm": (1000.0, 0.0)}),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, {"GPa": (1e-9, 0.0), "MPa": (1e-6, 0.0)}),
    "1/K": ({"K": -1}, {}),
    "1/K^2": ({"K": -2}, {}),
    "kg/m3": ({"kg": 1, "m": -3}, {}),
    "J/(kg.K)": ({"m": 2, "s": -2, "K": -1}, {}),
    "W/(m2.K)": ({"kg": 1, "s": -3, "K": -1}, {}),
    "W/K": ({"kg": 1, "m": 2, "s": -3, "K": -1}, {}),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, {}),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, {}),
    "A": ({"A": 1}, {}),
}

DISPLAY = {"rad": "deg", "K": "degC"}


def _row(name, causality, variability, unit, description, start=None, lo=None, hi=None,
         nominal=None, rng=None, fmi_type="Float64", **extra) -> dict[str, Any]:
    return dict(name=name, causality=causality, variability=variability, fmi_type=fmi_type,
                unit=unit, display_unit=DISPLAY.get(unit), description=description,
                start=start, min=lo, max=hi, nominal=nominal,
                range=rng if rng is not None else range_text(lo, hi, False, False, unit),
                **extra)


#: Model Exchange event indicators: the limits of the model's range (positive inside it),
#: appended after the other variables so that every other value reference stays
EVENT_INDICATORS = (
    ("T_min_margin", "K", "event indicator T - T_min: distance of T above the lower limit of "
     "the Table 1 CTE law's range (the simulation ends where it reaches 0)"),
    ("T_max_margin", "K", "event indicator T_max - T: distance of T below the upper limit of "
     "the Table 1 CTE law's range (the simulation ends where it reaches 0)"),
    ("equilibrium_indicator", "1", "event indicator: +1 where the coil equilibrium at T and "
     "the mechanical input exists within the model's range (rope surface strain below "
     "strain_limit, rope not pulled straight, coil turns apart, solve converged), -1 where it "
     "does not (the simulation ends where it changes sign)"),
)


def event_indicator_rows() -> list[dict[str, Any]]:
    """Variable-table rows of :data:`EVENT_INDICATORS` (local, continuous, no start); each
    carries ``event_index``, its position among the event indicators."""
    return [_row(n, "local", "continuous", u, d, rng="", event_index=i,
                 depends_on_input=n == "equilibrium_indicator")
            for i, (n, u, d) in enumerate(EVENT_INDICATORS)]


def length_set_range(p: Params) -> tuple[float, float]:
    """Geometric bounds of ``length_set`` [m]: the length at which adjacent turns touch with
    the fabricated coil radius (pitch 2 pi R_c0 tan(theta_c) = 2 a) and the largest length
    below the straight rope length l = L_c0 / sin(theta_c0), which the model refuses."""
    c = section_constants(p)
    lo = c.length_rope * math.sin(math.atan(c.a / (math.pi * p.coil_radius)))
    return lo, math.nextafter(c.length_rope, 0.0)


def default_experiment(p: Params) -> dict[str, float]:
    """Default experiment: five thermal time constants (T within 1 % of its steady state after
    a step of ``P_heat``), output step tau/20 rounded down to a power of ten [s]."""
    tau = thermal.time_constant(p)
    step = 10.0 ** math.floor(math.log10(tau / 20.0))
    return dict(start_time=0.0, stop_time=float(math.ceil(5.0 * tau)), step_size=step,
                tolerance=1e-6)


def _accepted(lo, hi, lo_open, hi_open):
    """Closed bounds the library accepts (FMI min/max are inclusive): the next double inside
    an open end."""
    if lo is not None and lo_open:
        lo = math.nextafter(lo, math.inf)
    if hi is not None and hi_open:
        hi = math.nextafter(hi, -math.inf)
    return lo, hi


#: drive of the FMU -> (heating input, its unit, its description, the electrical outputs);
#: the power drive has no electrical outputs (its variables are those of the library's plant
#: :mod:`tcp_muscle.runtime.library_plant`)
DRIVES: dict[str, tuple[str, str, str, tuple[str, ...]]] = {
    "power": ("P_heat", "W", "Joule heating power (>= 0)", ()),
    "voltage": ("V", "V", "terminal voltage across the heater (>= 0); the heating power is "
                "V^2 / R(T, contraction)", ("I", "R", "P_heat")),
    "current": ("I", "A", "current through the heater (>= 0); the heating power is "
                "I^2 R(T, contraction)", ("V", "R", "P_heat")),
}

#: the electrical outputs of the voltage and current drives: unit and description
ELECTRICAL_OUTPUTS = {
    "P_heat": ("W", "Joule heating power P_heat = V I = V^2 / R = I^2 R"),
    "R": ("Ohm", "heater resistance R = R_ref (1 + alpha_R (T - T_ref)) (1 + R_contraction "
          "contraction) at the core temperature T"),
    "V": ("V", "terminal voltage V = I R"),
    "I": ("A", "current I = V / R"),
}


def check_drive(drive: str) -> str:
    """``drive`` if it is one of :data:`DRIVES`, else a ValueError naming it."""
    if drive not in DRIVES:
        raise ValueError(f"drive = {drive!r} is unknown; allowed: "
                         f"{', '.join(repr(d) for d in DRIVES)}")
    return drive


def heating_input(drive: str) -> str:
    """Name of the heating input of ``drive``: ``P_heat``, ``V`` or ``I``."""
    return DRIVES[check_drive(drive)][0]


def start_values(p: Params, causality: str = "isotonic",
                 drive: str = "power") -> dict[str, float]:
    """Start values of the inputs and the state: T = T_amb = T_ref (every node), the heating
    input 0, 100 g load, ``length_set`` = the isotonic length at 100 g and T_ref."""
    s = coil_equilibrium(p, p.T_ref, DEFAULT_LOAD)
    st = dict(T=p.T_ref, T_amb=p.T_ref, F_load=DEFAULT_LOAD, length_set=s.length)
    st[heating_input(drive)] = 0.0
    if thermal.n_states(p) == 2:
        st["T_surface"] = p.T_ref
    return st


def variable_table(p: Params, causality: str = "isotonic",
                   drive: str = "power") -> list[dict[str, Any]]:
    """All FMU variables, in value-reference order (time, inputs, state, derivative, outputs,
    parameters).

    ``drive`` (:data:`DRIVES`) selects the heating input (``P_heat``, ``V`` or ``I``) and the
    electrical outputs; the power drive's table is the one of every earlier release.
    """
    heat, heat_unit, heat_desc, electrical_outputs = DRIVES[check_drive(drive)]
    if causality not in ("isotonic", "isometric"):
        raise ValueError(f"causality = {causality!r} is unknown; allowed: 'isotonic', "
                         "'isometric'")
    st = start_values(p, causality, drive)
    L0 = p.coil_length
    lo: float | None                  # min and max of the row being written
    hi: float | None
    rows = [_row("time", "independent", "continuous", "s", "simulation time", rng="")]
    rows += [_row(heat, "input", "continuous", heat_unit, heat_desc, st[heat], 0.0, None, 1.0,
                  rng=f"[0, inf) {heat_unit}")]
    if causality == "isometric":
        lo, hi = length_set_range(p)
        rows.append(_row("length_set", "input", "continuous", "m",
                         "prescribed coil length (isometric variant); min: adjacent turns touch "
                         "at the fabricated coil radius, max: just below the straight rope "
                         "length; inside, the load may still exceed the strain limit",
                         st["length_set"], lo, hi, L0))
    else:
        rows.append(_row("F_load", "input", "continuous", "N",
                         "hanging axial load (isotonic variant; >= 0)", st["F_load"], 0.0, None,
                         1.0, rng="[0, inf) N"))
    rows += [
        _row("T_amb", "input", "continuous", "K", "ambient temperature", st["T_amb"], T_MIN,
             T_MAX, 300.0),
        _row("T", "output", "continuous", "K",
             "muscle temperature (the continuous state, an output to monitor against the "
             f"limit); outputs need it in [{T_MIN:g}, {T_MAX:g}] K, the validity of the "
             "material law",
             st["T"], T_MIN, T_MAX, 300.0, initial="exact"),
        _row("der(T)", "local", "continuous", "K/s",
             "der(T) = (P_heat - heat_loss) / heat capacity", rng=""),
    ]
    if thermal.n_states(p) == 2:
        rows[-2]["description"] = (
            "core temperature (the continuous state that carries the mechanics, an output to "
            f"monitor against the limit); outputs need it in [{T_MIN:g}, {T_MAX:g}] K, the "
            "validity of the material law")
        surface_heated = p.heater_node == "surface"
        rows[-1]["description"] = (
            "der(T) = -internal_conductance (T - T_surface) / (core_fraction heat capacity) "
            "(heater_node 'surface')" if surface_heated else
            "der(T) = (P_heat - internal_conductance (T - T_surface)) / (core_fraction heat "
            "capacity)")
        rows += [
            _row("T_surface", "output", "continuous", "K",
                 "surface temperature (the second continuous state, thermal_nodes 'two'): the "
                 "node that loses heat to ambient", st["T_surface"], T_MIN, T_MAX, 300.0,
                 initial="exact"),
            _row("der(T_surface)", "local", "continuous", "K/s",
                 ("der(T_surface) = (P_heat + internal_conductance (T - T_surface) - heat_loss) "
                  "/ ((1 - core_fraction) heat capacity) (heater_node 'surface')"
                  if surface_heated else
                  "der(T_surface) = (internal_conductance (T - T_surface) - heat_loss) / "
                  "((1 - core_fraction) heat capacity)"), rng=""),
        ]
    out: list[tuple[str, str, str, float | None, float | None, float | None]] = [
        ("length", "m", "coil length L", 0.0, None, L0),
        ("contraction", "1", "(fabricated length - length) / fabricated length, positive when "
         "shorter", None, None, None),
        ("actuation_strain", "1", "(L(T_ref, load) - L(T, load)) / L(T_ref, load): strain "
         "relative to the length at the reference temperature under the present load",
         None, None, None),
        ("stiffness", "N/m", "tangent axial stiffness dF/dL of the coil", None, None, None),
        ("recovery_torque", "N.m", "rope recovery (twisting) torque M_T (Eq. 55c)", None, None,
         None),
        ("bending_moment", "N.m", "rope bending moment M_B (Eq. 55b)", None, None, None),
        ("end_torque", "N.m", "end torque M_c: reaction of rotation-fixed ends, 0 if torque-free",
         None, None, None),
    ]
    if causality == "isometric":
        out.append(("force", "N", "axial force holding the coil at length_set (negative: "
                    "pushed)", None, None, 1.0))
    surface = "T_surface" if thermal.n_states(p) == 2 else "T"
    out.append(("heat_loss", "W", f"heat loss to ambient: h A_s ({surface} - T_amb) "
                "(heat_loss_model 'linear'), natural convection plus radiation ('natural')",
                None, None, None))
    for name in electrical_outputs:
        unit, desc = ELECTRICAL_OUTPUTS[name]
        out.append((name, unit, desc, None, None, None))
    for name, unit, desc, lo, hi, nom in out:
        rows.append(_row(name, "output", "continuous", unit, desc, None, lo, hi, nom, rng=""))

    for md in parameter_table():
        name = md["name"]
        value = getattr(p, name)
        fixed = md["kind"] == "structural" or name in FABRICATION
        desc = md["description"]
        if md["choices"] is not None:
            rng = "one of " + ", ".join(repr(c) for c in md["choices"])
        elif name in ("n_bundles", "m_filaments"):
            rng = "an integer in [2, 64] (hierarchical) or 1 (monofilament)"
        else:
            rng = range_text(md["lo"], md["hi"], md["lo_open"], md["hi_open"], md["unit"])
        lo = hi = None
        if isinstance(value, bool):
            t = "Boolean"
        elif isinstance(value, int):
            t = "Int32"
            lo, hi = (1, 64) if md["choices"] is None else (min(md["choices"]),
                                                            max(md["choices"]))
        elif isinstance(value, str):
            t = "String"
        else:
            t = "Float64"
            lo, hi = _accepted(md["lo"], md["hi"], md["lo_open"], md["hi_open"])
        full = f"{desc}; allowed: {rng}"
        if fixed and md["kind"] != "structural":
            full += " (fixed: fabricated geometry / stress-free reference)"
        rows.append(_row(name, "parameter", "fixed" if fixed else "tunable",
                         md["unit"] if t == "Float64" else "", full, value, lo, hi, None,
                         rng=rng, fmi_type=t, initial="exact", group=md["group"]))
    return rows


def _cell(x) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x).replace("|", "\\|")


def markdown_table(p: Params | None = None, causality: str = "isotonic") -> str:
    """The variable table of ``docs/fmu.md`` (generated from :func:`variable_table`)."""
    from tcp_muscle.model import presets

    rows = variable_table(p if p is not None else presets.paper_3x3(), causality)
    head = "| name | causality | variability | type | unit | start | min | max | description |"
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append("| " + " | ".join([
            f"`{r['name']}`", r["causality"], r["variability"], r["fmi_type"],
            _cell(r["unit"]), _cell(r["start"]), _cell(r["min"]), _cell(r["max"]),
            _cell(r["description"])]) + " |")
    return "\n".join(lines) + "\n"


#: the FMU variants beyond the default (power drive, one thermal node) and what builds them
VARIANTS: tuple[tuple[str, dict[str, str], dict[str, str]], ...] = (
    ("drive voltage", dict(drive="voltage"), {}),
    ("drive current", dict(drive="current"), {}),
    ("thermal_nodes two", {}, dict(thermal_nodes="two")))


def markdown_variant_table(p: Params | None = None) -> str:
    """The variables of ``docs/fmu.md`` that the variants add or change (generated from
    :func:`variable_table`): per variant of :data:`VARIANTS`, the rows whose name or causality
    the default table does not have."""
    from tcp_muscle.model import presets

    base = p if p is not None else presets.paper_3x3()
    default = {(r["name"], r["causality"]) for r in variable_table(base)}
    head = "| variant | name | causality | unit | description |"
    lines = [head, "|" + "---|" * 5]
    for label, kw, changes in VARIANTS:
        q = base.replace(**changes) if changes else base
        for r in variable_table(q, **kw):
            if (r["name"], r["causality"]) not in default:
                lines.append("| " + " | ".join([
                    label, f"`{r['name']}`", r["causality"], _cell(r["unit"]),
                    _cell(r["description"])]) + " |")
    return "\n".join(lines) + "\n"
