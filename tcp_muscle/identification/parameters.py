"""The parameters ``calibrate`` and ``identify`` may fit: their bounds around a start, and the
experiment that would determine them when a fit cannot.

==============================  ===========================================  =================
name                            meaning                                      bounds
==============================  ===========================================  =================
``coil_radius``                 coil radius R_c0 [m] (mandrel, Sec. 2.3)     [1.05 a, 3 R_start]
``thermal_torsion_efficiency``  scale on the untwisting thermal shear [1]    [0.05, 5]
``bias_angle``                  surface bias angle [rad]                     [5, 85] deg
``coil_angle``                  coil pitch angle theta_c0 [rad]              [contact + 0.5, 60] deg
``h_conv``                      convection coefficient [W/(m2.K)]            [start/20, 20 start]
``specific_heat``               nylon specific heat [J/(kg.K)]               [start/20, 20 start]
``surface_factor``              wetted / envelope surface [1]                [start/20, 20 start]
``convection_factor``           scale on the natural-convection h [1]        [start/20, 20 start]
``emissivity``                  surface emissivity [1]                       [0.01, 1]
``core_fraction``               core share of the heat capacity [1]          [0.02, 0.98]
``internal_conductance``        core-surface conductance [W/K]               [start/20, 20 start]
``R_ref``                       heater resistance at T_ref [Ohm]             [start/20, 20 start]
``alpha_R``                     resistance temperature coefficient [1/K]     [-2e-3, 1e-2]
``R_contraction``               resistance change per unit contraction [1]   [-1, 1]
==============================  ===========================================  =================

``convection_factor`` to ``internal_conductance`` belong to the thermal options
(``heat_loss_model = "natural"``, ``thermal_nodes = "two"``); they have no effect otherwise.
The electrical ones (:data:`ELECTRICAL`) enter only the resistance output
R(T, c) = R_ref (1 + alpha_R (T - T_ref)) (1 + R_contraction c)
(:func:`tcp_muscle.model.electrical.resistance`), fitted where a run carries a resistance
reading (a ``resistance`` column, or voltage and current). ``R_contraction`` is compared with
0.1 (:data:`PARAMETER_SCALE`) for the excitation warning, since its value may be zero.

Nuisance parameters of ``identify`` (properties of the bench, not of the muscle; start 0):

==============================  ===========================================  =================
``length_offset``               zero error of the length sensor [m]          +-5 % coil_length
``T_offset``                    zero error of the thermocouple [K]           +-20 K
``switch_delay``                power switch after the sample showing it [s] +-2 sample steps
``ambient_drift``               each run's linear ambient drift [K/s]        +-50 K / duration
==============================  ===========================================  =================

Measured = model + offset; ``ambient_drift`` and ``T0`` are per run (``name[k]``).

``a`` is the rope envelope radius. The heat capacity is ``density * specific_heat * volume``
and the heat-loss conductance ``h_conv * surface_factor * envelope surface``: only the product
``h_conv * surface_factor`` can be identified (fit one of the two), and ``density`` is held
(fitting ``specific_heat`` fits the heat capacity).
"""

from __future__ import annotations

import math

from tcp_muscle.model import Params
from tcp_muscle.model.parameters import rope_envelope_radius

DEG = math.pi / 180.0
MECHANICAL = ("coil_radius", "thermal_torsion_efficiency", "bias_angle", "coil_angle")
THERMAL = ("h_conv", "specific_heat", "surface_factor")
#: parameters of the thermal options (natural convection and radiation, two nodes)
THERMAL_OPTIONS = ("convection_factor", "emissivity", "core_fraction", "internal_conductance")
#: parameters of the heater's resistance (the resistance output only)
ELECTRICAL = ("R_ref", "alpha_R", "R_contraction")
FITTABLE = MECHANICAL + THERMAL + THERMAL_OPTIONS + ELECTRICAL
#: the scale a model parameter's standard error is compared with when its value may be zero
PARAMETER_SCALE = dict(R_contraction=0.1)
#: bench parameters shared by the runs, and those with one value per run
NUISANCE = ("length_offset", "T_offset", "switch_delay")
PER_RUN = ("T0", "ambient_drift")
#: the scale an offset's standard error is compared with for the excitation warning:
#: 0.1 % of coil_length [m], 1 K, one sample step [s], 1 K over the run [K/s]
NUISANCE_SCALE = dict(length_offset=1e-3, T_offset=1.0, switch_delay=1.0, ambient_drift=1.0)


def bounds_for(p: Params, name: str) -> tuple[float, float]:
    """Bounds of a fitted parameter around the start ``p`` (see the module table)."""
    if name == "coil_radius":
        return 1.05 * rope_envelope_radius(p), 3.0 * p.coil_radius
    if name == "thermal_torsion_efficiency":
        return 0.05, 5.0
    if name == "bias_angle":
        return 5 * DEG, 85 * DEG
    if name == "coil_angle":
        contact = math.atan(rope_envelope_radius(p) / (math.pi * p.coil_radius))
        return contact + 0.5 * DEG, 60 * DEG
    if name == "emissivity":
        return 0.01, 1.0
    if name == "core_fraction":
        return 0.02, 0.98
    if name == "alpha_R":
        return -2e-3, 1e-2
    if name == "R_contraction":
        return -1.0, 1.0
    if name in THERMAL or name in THERMAL_OPTIONS or name == "R_ref":
        v = float(getattr(p, name))
        cap = {"surface_factor": 99.0, "convection_factor": 100.0}.get(name, math.inf)
        return v / 20.0, min(20.0 * v, cap)
    raise ValueError(f"fit parameter {name!r} is unknown; allowed: {list(FITTABLE)}")


def nuisance_bounds(p: Params, name: str, dt: float, duration: float) -> tuple[float, float]:
    """Bounds of a nuisance parameter (module table); ``dt`` [s] the median sample step and
    ``duration`` [s] the run's length."""
    if name == "length_offset":
        return -0.05 * p.coil_length, 0.05 * p.coil_length
    if name == "T_offset":
        return -20.0, 20.0
    if name == "switch_delay":
        return -2.0 * dt, 2.0 * dt
    if name == "ambient_drift":
        return -50.0 / duration, 50.0 / duration
    raise ValueError(f"nuisance parameter {name!r} is unknown; allowed: "
                     f"{list(NUISANCE + PER_RUN)}")


def nuisance_scale(p: Params, name: str, dt: float, duration: float) -> float:
    """The scale of :data:`NUISANCE_SCALE` in the parameter's unit."""
    base = name.split("[")[0]
    if base == "length_offset":
        return NUISANCE_SCALE[base] * p.coil_length
    if base == "switch_delay":
        return dt
    if base == "ambient_drift":
        return NUISANCE_SCALE[base] / duration
    return NUISANCE_SCALE[base]


def advice(names: tuple[str, ...]) -> str:
    """The experiment that would determine the parameter(s) ``names`` (one or a pair)."""
    s = {n.split("[")[0] for n in names}
    if s == {"h_conv", "surface_factor"}:
        return "only their product enters the heat loss: fit one of them and hold the other"
    if s & {"length_offset", "T_offset"}:
        return ("zero the sensor at rest at ambient temperature, or record a few seconds at "
                "rest before the first power step")
    if "switch_delay" in s:
        return ("log each power switch as two rows at one time stamp (the exact switching "
                "time), or sample faster")
    if "ambient_drift" in s:
        return "log T_amb (a column) or run longer rests between power steps"
    if "T0" in s:
        return ("record the run from rest at ambient temperature, a few seconds before the "
                "first power step")
    if "specific_heat" in s:
        return ("a power step (a heating and a cooling transient) sets the thermal time "
                "constant")
    if "R_contraction" in s:
        return ("runs at several loads (another contraction at the same temperature) separate "
                "the contraction term from the temperature coefficient")
    if s & {"R_ref", "alpha_R"}:
        return ("a resistance reading over a range of temperatures (heating transients, runs "
                "at several powers) separates R_ref from alpha_R")
    if s & {"core_fraction", "internal_conductance"}:
        return ("a thermocouple and fast power steps (seconds) separate the core from the "
                "surface node")
    if s & {"convection_factor", "emissivity"}:
        return ("runs reaching several temperatures separate convection from radiation; hold "
                "emissivity at a measured value")
    if s & {"h_conv", "surface_factor"}:
        return ("a temperature column (thermocouple), or runs at several powers reaching "
                "different temperatures, separates the heat loss from the thermal stroke")
    if s == {"thermal_torsion_efficiency", "bias_angle"}:
        return ("both set the thermal untwisting stroke; hold bias_angle at a measured value "
                "(microscopy of the fibre surface), runs at several loads separate them only "
                "partly")
    if s == {"coil_radius", "thermal_torsion_efficiency"}:
        return ("runs at two or more different loads separate them (the load changes the "
                "coil's stretch, not its thermal stroke)")
    if s == {"coil_radius"}:
        return "runs at two or more different loads determine the coil's stiffness"
    if s & {"bias_angle", "coil_angle", "thermal_torsion_efficiency", "coil_radius"}:
        return "runs at several loads and powers (temperatures) separate the mechanical ones"
    return ""
