"""The immutable parameter set of a TCP muscle, in SI units.

One frozen dataclass holds material (Table 1), hierarchy, coil, thermal and closure options.
Each field carries its unit, description and allowed range as metadata; the same table drives
validation here, the FMU's variable list and the documentation, so a range is written once.

Angles are in radians. Helix angles (filament, bundle, coil) are measured from the
cross-sectional plane, so a straight fibre has 90 deg (paper Eqs. 10, 21, 25, 44, 49).
The bias angle is measured from the rope axis (Appendix C).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from operator import attrgetter
from typing import Any

import numpy as np

from .geometry import (  # noqa: F401  (re-exported: the radii are part of this module's API)
    bundle_reference_radius,
    rope_envelope_radius,
    rope_reference_radius,
)

# ---------------------------------------------------------------------------------------------
# Field metadata helpers
# ---------------------------------------------------------------------------------------------


def _p(default: Any, unit: str, description: str, lo: float | None = None,
       hi: float | None = None, lo_open: bool = True, hi_open: bool = True,
       choices: tuple | None = None, kind: str = "tunable", group: str = "") -> Any:
    """A dataclass field with physics metadata.

    ``kind`` is ``"structural"`` (fixed after FMU initialisation: integers, signs, options) or
    ``"tunable"``.
    """
    return field(default=default, metadata=dict(unit=unit, description=description, lo=lo, hi=hi,
                                                lo_open=lo_open, hi_open=hi_open, choices=choices,
                                                kind=kind, group=group))


_DEG = math.pi / 180.0

#: Valid temperature range of the material law (Table 1's CTE fit) [K]; ``coil.T_MIN``,
#: ``coil.T_MAX``
MATERIAL_T_RANGE = (233.15, 453.15)


@dataclass(frozen=True)
class Params:
    """Parameters of a (hierarchical) twisted-and-coiled polymer muscle, SI units.

    Build one with :mod:`tcp_muscle.model.presets` or directly; every out-of-range value
    raises ``ValueError`` naming the parameter, its value and the allowed range. Use
    :meth:`replace` to derive a variant (validated again).
    """

    # --- structure ---
    structure: str = _p("hierarchical", "", "rope structure: 'hierarchical' (n bundles of m "
                        "filaments) or 'monofilament' (one solid fibre)",
                        choices=("hierarchical", "monofilament"), kind="structural",
                        group="hierarchy")
    n_bundles: int = _p(3, "", "number n of bundles in the rope (1 for a monofilament)",
                        kind="structural", group="hierarchy")
    m_filaments: int = _p(3, "", "number m of filaments in a bundle (1 for a monofilament)",
                          kind="structural", group="hierarchy")
    filament_radius: float = _p(0.15e-3, "m", "filament radius r_f0 (the fibre radius for a "
                                "monofilament)", lo=0.0, hi=0.05, group="hierarchy")
    filament_angle: float = _p(75 * _DEG, "rad", "filament helix angle theta_f0 in the bundle, "
                               "from the cross-sectional plane", lo=0.0, hi=math.pi / 2,
                               group="hierarchy")
    bundle_angle: float = _p(75 * _DEG, "rad", "bundle helix angle theta_b0 in the rope, from "
                             "the cross-sectional plane", lo=0.0, hi=math.pi / 2,
                             group="hierarchy")
    eta_f: int = _p(1, "", "handedness eta_f of the filament-in-bundle helix relative to the "
                    "coil (+1 same sense, -1 opposite)", choices=(1, -1), kind="structural",
                    group="hierarchy")
    eta_b: int = _p(1, "", "handedness eta_b of the bundle-in-rope helix relative to the coil "
                    "(+1 same sense, -1 opposite)", choices=(1, -1), kind="structural",
                    group="hierarchy")

    # --- coil ---
    coil_radius: float = _p(1.28e-3, "m", "coil (centreline) radius R_c0 at fabrication",
                            lo=0.0, hi=1.0, group="coil")
    coil_angle: float = _p(20 * _DEG, "rad", "coil helix (pitch) angle theta_c0 at fabrication, "
                           "from the cross-sectional plane", lo=0.0, hi=math.pi / 2,
                           group="coil")
    bias_angle: float = _p(45 * _DEG, "rad", "bias angle phi of the fibrils at the rope surface, "
                           "from the rope axis (Appendix C)", lo=0.0, hi=math.pi / 2,
                           group="coil")
    coil_length: float = _p(0.1, "m", "fabricated (unloaded, reference-temperature) coil "
                            "length L_c0", lo=0.0, hi=100.0, group="coil")
    coil_chirality: int = _p(1, "", "+1 homochiral (coil and fibril twist of the same hand: "
                             "contracts on heating), -1 heterochiral (extends)",
                             choices=(1, -1), kind="structural", group="coil")
    end_condition: str = _p("rotation_fixed", "", "coil ends: 'rotation_fixed' (end torque is a "
                            "reaction, coil turns conserved) or 'torque_free'",
                            choices=("rotation_fixed", "torque_free"), kind="structural",
                            group="coil")

    # --- material (Table 1) ---
    E1: float = _p(2.351e9, "Pa", "axial Young's modulus E_1 of nylon", lo=0.0, hi=1e12,
                   group="material")
    E2: float = _p(1.893e9, "Pa", "transverse Young's modulus E_2 = E_3", lo=0.0, hi=1e12,
                   group="material")
    G12: float = _p(0.653e9, "Pa", "in-plane shear modulus G_12 = G_13", lo=0.0, hi=1e12,
                    group="material")
    G23: float = _p(0.760e9, "Pa", "out-of-plane shear modulus G_23 (Table 1 as printed)",
                    lo=0.0, hi=1e12, group="material")
    nu12: float = _p(0.374, "1", "axial Poisson's ratio nu_12 = nu_13", lo=-1.0, hi=0.5,
                     group="material")
    nu23: float = _p(0.45, "1", "transverse Poisson's ratio nu_23", lo=-1.0, hi=1.0,
                     group="material")
    alpha1_0: float = _p(-101e-6, "1/K", "axial CTE alpha_1 at 0 degC (Table 1: "
                         "alpha_1 = (-5.4 T[degC] - 101) 1e-6 /K)", lo=-1e-2, hi=1e-2,
                         lo_open=False, hi_open=False, group="material")
    alpha1_slope: float = _p(-5.4e-6, "1/K^2", "slope d(alpha_1)/dT of the axial CTE",
                             lo=-1e-3, hi=1e-3, lo_open=False, hi_open=False, group="material")
    alpha2: float = _p(2.08e-4, "1/K", "radial (transverse) CTE alpha_2", lo=-1e-2, hi=1e-2,
                       lo_open=False, hi_open=False, group="material")

    # --- thermal (lumped capacitance; not in the paper) ---
    density: float = _p(1140.0, "kg/m3", "nylon density", lo=0.0, hi=1e5, group="thermal")
    specific_heat: float = _p(1700.0, "J/(kg.K)", "nylon specific heat", lo=0.0, hi=1e5,
                              group="thermal")
    h_conv: float = _p(25.0, "W/(m2.K)", "convection coefficient to ambient", lo=0.0, hi=1e5,
                       group="thermal")
    surface_factor: float = _p(1.0, "1", "wetted surface / rope envelope surface", lo=0.0,
                               hi=100.0, group="thermal")
    T_ref: float = _p(298.15, "K", "reference temperature: fabricated geometry stress free",
                      lo=200.0, hi=400.0, lo_open=False, hi_open=False, group="thermal")
    heat_loss_model: str = _p("linear", "", "heat loss from the surface: 'linear' (h_conv A_s "
                              "(T - T_amb)) or 'natural' (natural-convection correlation for a "
                              "cylinder in air times convection_factor, plus radiation)",
                              choices=("linear", "natural"), kind="structural", group="thermal")
    orientation: str = _p("vertical", "", "muscle axis for the natural-convection correlation: "
                          "'vertical' (hanging) or 'horizontal'",
                          choices=("vertical", "horizontal"), kind="structural", group="thermal")
    emissivity: float = _p(0.9, "1", "surface emissivity for radiation (heat_loss_model "
                           "'natural')", lo=0.0, hi=1.0, lo_open=False, hi_open=False,
                           group="thermal")
    convection_factor: float = _p(1.0, "1", "scale on the natural-convection coefficient of the "
                                  "correlation (heat_loss_model 'natural')", lo=0.0, hi=100.0,
                                  hi_open=False, group="thermal")
    thermal_nodes: str = _p("one", "", "thermal nodes: 'one' lumped capacitance, or 'two' (a "
                            "heated core that carries the mechanics and a surface that loses "
                            "heat)", choices=("one", "two"), kind="structural", group="thermal")
    core_fraction: float = _p(0.5, "1", "share of the heat capacity in the core node "
                              "(thermal_nodes 'two')", lo=0.0, hi=1.0, group="thermal")
    internal_conductance: float = _p(1.8, "W/K", "core-surface thermal conductance (thermal_nodes "
                                     "'two'); default 8 pi k L for nylon k = 0.25 W/(m.K) over "
                                     "the 0.29 m rope of paper_3x3", lo=0.0, hi=1e12,
                                     group="thermal")

    # --- electrical (Joule heating; not in the paper; docs/model.md "Electrical drive") ---
    R_ref: float = _p(4.0, "Ohm", "electrical resistance of the muscle's heater at T_ref, "
                      "uncontracted; default: a 0.08 mm nickel wire along the 0.29 m rope of "
                      "paper_3x3", lo=0.0, hi=1e6, group="electrical")
    alpha_R: float = _p(6.0e-3, "1/K", "temperature coefficient of the resistance, "
                        "R = R_ref (1 + alpha_R (T - T_ref)) (1 + R_contraction c); default: "
                        "nickel", lo=-2e-3, hi=1e-2, lo_open=False, hi_open=False,
                        group="electrical")
    R_contraction: float = _p(0.0, "1", "relative resistance change per unit contraction c "
                              "(touching coil turns short the coating: negative); default off",
                              lo=-1.0, hi=1.0, group="electrical")

    # --- closures (docs/model.md) ---
    bending: str = _p("solid", "", "rope bending stiffness: 'solid' (Eq. 55 literal, envelope "
                      "section with E_r_eff) or 'wire_rope' (Eq. 38 one level up)",
                      choices=("solid", "wire_rope"), kind="structural", group="closure")
    symmetrize_rope: bool = _p(False, "", "use the symmetric part of the rope tangent stiffness "
                               "(closure 7)", choices=(False, True), kind="structural",
                               group="closure")
    rope_coupling: bool = _p(False, "", "keep the rope's extension-twist coupling in the coil "
                             "section resultants (Eq. 55 has none)", choices=(False, True),
                             kind="structural", group="closure")
    thermal_torsion_efficiency: float = _p(1.0, "1", "scale on the thermal shear strain that "
                                           "drives untwisting (closure 9)", lo=0.0, hi=10.0,
                                           lo_open=False, group="closure")
    strain_limit: float = _p(0.1, "1", "largest rope surface strain before the load counts as "
                             "one the muscle cannot carry", lo=0.0, hi=1.0, group="closure")

    # --- thermal options of a coil (appended: the value references of the fields above stay) ---
    convection_geometry: str = _p("blended", "", "body whose natural convection the "
                                  "'natural' heat loss computes: 'rope' (the rope as a "
                                  "straight cylinder of diameter 2a along its length), 'coil' "
                                  "(the coil's envelope cylinder of outer diameter "
                                  "2 (R_c0 + a) and length L_c0) or 'blended' (between them by "
                                  "the ratio of the rope's conduction film to the gap between "
                                  "turns)", choices=("blended", "coil", "rope"),
                                  kind="structural", group="thermal")
    radiation_view: str = _p("helix", "", "what the radiating rope surface sees ('natural' "
                             "heat loss): 'helix' (the coiled rope sees itself: the self view "
                             "factor of the fabricated helix lowers the effective emissivity) "
                             "or 'none' (only the surroundings)", choices=("helix", "none"),
                             kind="structural", group="thermal")
    heater_node: str = _p("core", "", "node the heating power enters (thermal_nodes 'two'): "
                          "'core' (an embedded wire) or 'surface' (a plated or coated "
                          "surface)", choices=("core", "surface"), kind="structural",
                          group="thermal")

    def __post_init__(self) -> None:
        validate(self)

    # convenience -------------------------------------------------------------------------
    def replace(self, **changes: Any) -> Params:
        """Return a validated copy with ``changes`` applied."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        # every field is a plain scalar (str, int, float, bool): a flat copy equals asdict's
        # deep one, at a fraction of its cost (a campaign converts 1e4 plants)
        return {n: getattr(self, n) for n in _FIELD_NAMES}

    def to_json(self, path: str | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2, sort_keys=True)
        if path is not None:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
        return text

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Params:
        unknown = sorted(set(data) - _FIELD_SET)
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; known: {sorted(_FIELD_SET)}")
        return cls(**data)

    @classmethod
    def from_json(cls, path: str) -> Params:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        if isinstance(data, dict) and "params" in data and isinstance(data["params"], dict):
            data = data["params"]
        return cls.from_dict(data)


_FIELDS = fields(Params)
_FIELD_NAMES = tuple(f.name for f in _FIELDS)
_FIELD_SET = frozenset(_FIELD_NAMES)

#: Fields that the cross-field checks of :func:`validate` (elastic constants, geometry of the
#: coil, the rope section, the view-factor table) never read: a value of one of them is
#: checked against its own range only. ``tests/test_parameters.py`` records the attributes
#: those checks read and checks that none is listed here.
FIELD_ONLY_CHECKS = frozenset({
    "density", "specific_heat", "h_conv", "surface_factor", "emissivity", "convection_factor",
    "core_fraction", "internal_conductance", "R_ref", "alpha_R", "R_contraction",
    "orientation", "thermal_nodes", "heater_node", "convection_geometry"})
_FIELD_ONLY_FIELDS = tuple(f for f in _FIELDS if f.name in FIELD_ONLY_CHECKS)
_CROSS_VALUES = attrgetter(*(n for n in _FIELD_NAMES if n not in FIELD_ONLY_CHECKS))

#: Parameter sets that passed every check, by the values (and types) of the fields outside
#: FIELD_ONLY_CHECKS -> their section constants (shared by every set with the same values:
#: they read no other field). Bounded; only passes are kept, so every failure is computed and
#: reported afresh.
_CROSS_PASSED: dict[tuple, Any] = {}
_CROSS_PASSED_MAX = 64


def parameter_table() -> list[dict[str, Any]]:
    """Metadata of every parameter: name, default, unit, description, range, kind, group."""
    rows = []
    for f in fields(Params):
        md = dict(f.metadata)
        rows.append(dict(name=f.name, default=f.default if f.default is not MISSING else None,
                         **md))
    return rows


def range_text(lo: float | None, hi: float | None, lo_open: bool = True, hi_open: bool = True,
               unit: str = "") -> str:
    """An interval as the error messages and the FMU descriptions write it, e.g.
    ``"(0, 90) deg"``; ``None`` is an open end at -inf or inf."""
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{left}{lo_s}, {hi_s}{right} {unit}".rstrip()


def _range_text(md: Mapping[str, Any]) -> str:
    if md["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in md["choices"])
    return range_text(md["lo"], md["hi"], md["lo_open"], md["hi_open"], md["unit"])


def _fail(name: str, value: Any, allowed: str) -> None:
    raise ValueError(f"parameter '{name}' = {value!r} is out of range; allowed: {allowed}")


def validate(p: Params) -> None:
    """Check every field; raise ``ValueError`` naming parameter, value and allowed range.

    The cross-field checks read only the fields outside :data:`FIELD_ONLY_CHECKS`; a set
    whose values of those equal the ones of a set that passed them before (a Monte-Carlo
    sample perturbing a thermal parameter) reuses that result and its section constants.
    """
    values = _CROSS_VALUES(p)
    key = (values, tuple(map(type, values)))
    hashable = True
    try:
        c = _CROSS_PASSED.get(key)
    except TypeError:                   # an unhashable value: refused by its own check below
        hashable, c = False, None
    if c is not None:
        # these values passed every check before: only the other fields remain (in field
        # order, so the first bad one is the one the full check names)
        for f in _FIELD_ONLY_FIELDS:
            _check_field(f.name, getattr(p, f.name), f.metadata)
    else:
        for f in _FIELDS:
            if f.name not in ("n_bundles", "m_filaments"):
                _check_field(f.name, getattr(p, f.name), f.metadata)
        for name in ("n_bundles", "m_filaments"):
            v = getattr(p, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                _fail(name, v, "an integer >= 2 (hierarchical) or 1 (monofilament)")
            if p.structure == "hierarchical" and not 2 <= int(v) <= 64:
                _fail(name, v, "an integer in [2, 64] for a hierarchical rope")
            if p.structure == "monofilament" and int(v) != 1:
                _fail(name, v, "1 for a monofilament")
        c = cross_field_checks(p)
        if hashable:
            if len(_CROSS_PASSED) >= _CROSS_PASSED_MAX:
                _CROSS_PASSED.pop(next(iter(_CROSS_PASSED)))
            _CROSS_PASSED[key] = c
    if "_section_constants" not in p.__dict__:
        object.__setattr__(p, "_section_constants", c)


def _check_field(name: str, v: Any, md: Mapping[str, Any]) -> None:
    """One field against its own choices or range."""
    if md["choices"] is not None:
        ok = any(v is c or (type(v) is type(c) and v == c) for c in md["choices"])
        if not ok and isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            ok = int(v) in [c for c in md["choices"] if not isinstance(c, bool)
                            and isinstance(c, int)]
        if not ok:
            _fail(name, v, _range_text(md))
        return
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        _fail(name, v, "a real number in " + _range_text(md))
    x = float(v)
    if not math.isfinite(x):
        _fail(name, v, _range_text(md))
    lo, hi = md["lo"], md["hi"]
    if lo is not None and (x < lo or (md["lo_open"] and x == lo)):
        _fail(name, v, _range_text(md))
    if hi is not None and (x > hi or (md["hi_open"] and x == hi)):
        _fail(name, v, _range_text(md))


def cross_field_checks(p: Params) -> Any:
    """The checks of ``p`` that combine fields; return its section constants."""
    # elastic constants: the transversely isotropic compliance must be positive definite
    # (checked on the compliance, which has no division; a nearly singular one is rejected too)
    from .anisotropy import compliance_local  # local import: anisotropy imports nothing here

    S = compliance_local(p.E1, p.E2, p.G12, p.G23, p.nu12, p.nu23)
    eig = np.linalg.eigvalsh(S)
    if not np.all(np.isfinite(eig)) or eig.min() <= 1e-9 * eig.max():
        raise ValueError(
            "parameters 'E1', 'E2', 'G12', 'G23', 'nu12', 'nu23' = "
            f"({p.E1:g}, {p.E2:g}, {p.G12:g}, {p.G23:g}, {p.nu12:g}, {p.nu23:g}) do not give a "
            "positive definite stiffness; allowed: nu23 in (-1, 1) and "
            "1 - nu23 - 2 nu12^2 E2/E1 > 0 (with margin: compliance condition number < 1e9)")

    # geometry: the coil turns must not intersect at fabrication
    a = rope_envelope_radius(p)
    if p.coil_radius <= a:
        _fail("coil_radius", p.coil_radius,
              f"> rope envelope radius {a:.6g} m (the rope would cross the coil axis)")
    tmin = a / (math.pi * p.coil_radius)
    if math.tan(p.coil_angle) < tmin:
        _fail("coil_angle", p.coil_angle,
              f">= atan(a/(pi R_c0)) = {math.atan(tmin):.6g} rad "
              f"({math.degrees(math.atan(tmin)):.4g} deg): adjacent turns would intersect")

    # the homogenised rope must be a usable spring: finite, positive section stiffnesses
    from .section import section_constants  # local import: section imports this module

    names = ("filament_angle", "bundle_angle", "E1", "G12") if p.structure == "hierarchical" \
        else ("bias_angle", "E1", "E2", "G12", "G23")
    vals = ", ".join(f"{n} = {getattr(p, n)!r}" for n in names)
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
            c = section_constants(p)
    except (ArithmeticError, FloatingPointError, np.linalg.LinAlgError) as e:
        raise ValueError(f"parameters ({vals}) give a degenerate rope section ({e}); allowed: "
                         "helix angles away from 0 and 90 deg and elastic constants of a "
                         "solid") from None
    for what, v in (("axial stiffness K11", c.K11), ("torsional stiffness K22", c.K22),
                    ("bending stiffness B", c.B)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"parameters ({vals}) give a rope {what} = {v:.6g}; allowed: "
                             "> 0 (for example G12 much larger than E1 makes the helical "
                             "rope's axial stiffness negative)")
    if p.rope_coupling and c.K11 * c.K22 - 0.25 * (c.K12 + c.K21) ** 2 <= 0.0:
        raise ValueError(f"parameters ({vals}) with rope_coupling = True give an indefinite "
                         "rope stiffness; allowed: K11 K22 > ((K12 + K21)/2)^2")
    # the self view factor of the helix is tabulated: its geometry must lie in the table
    if p.heat_loss_model == "natural" and p.radiation_view == "helix":
        from .helix import VIEW_TABLE_PITCH_RATIO, VIEW_TABLE_SPRING_INDEX

        C = p.coil_radius / a
        P = 2.0 * math.pi * p.coil_radius * math.tan(p.coil_angle) / a
        cs, ps = VIEW_TABLE_SPRING_INDEX, VIEW_TABLE_PITCH_RATIO
        if not (cs[0] <= C <= cs[-1] and ps[0] * (1.0 - 1e-9) <= P):
            raise ValueError(
                f"parameters 'coil_radius', 'coil_angle' = ({p.coil_radius!r}, "
                f"{p.coil_angle!r}) give a spring index R_c0/a = {C:.4g} and pitch/a = "
                f"{P:.4g} outside the self view factor table of radiation_view = 'helix'; "
                f"allowed: spring index in [{cs[0]:g}, {cs[-1]:g}], pitch/a >= {ps[0]:g}, or "
                "radiation_view = 'none'")
    return c
