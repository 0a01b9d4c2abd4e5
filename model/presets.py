"""Named parameter sets. Every value the paper does not state is marked ``default:`` below and
listed in docs/model.md (section "Presets")."""

from __future__ import annotations

import math
from typing import Any

from .parameters import Params

_DEG = math.pi / 180.0

#: Spring index R_c0 / a of the paper's Sec. 4.2 FEM coil (0.7 mm / 0.38 mm), reused where the
#: paper gives no coil radius.
FEM_SPRING_INDEX = 0.7 / 0.38


def paper_3x3(**changes: Any) -> Params:
    """The paper's 3x3 hierarchical muscle: 0.15 mm filaments, theta_f0 = theta_b0 = 75 deg,
    homochiral (eta_f = eta_b = +1), Table 1 nylon.

    default: coil angle 20 deg and bias 45 deg (the Sec. 4.2 FEM coil), coil radius from the FEM
    spring index (1.84 x envelope radius 0.696 mm = 1.28 mm), fabricated length 100 mm,
    convection 25 W/(m2 K), reference temperature 25 degC.
    """
    base = Params(structure="hierarchical", n_bundles=3, m_filaments=3, filament_radius=0.15e-3,
                  filament_angle=75 * _DEG, bundle_angle=75 * _DEG, eta_f=1, eta_b=1,
                  coil_radius=0.5, coil_angle=20 * _DEG, bias_angle=45 * _DEG)
    from .parameters import rope_envelope_radius

    p = base.replace(coil_radius=FEM_SPRING_INDEX * rope_envelope_radius(base))
    return p.replace(**changes) if changes else p


def fem_single_fiber(**changes: Any) -> Params:
    """The Sec. 4.2 FEM coil: one nylon fibre of radius 0.38 mm, coil radius 0.7 mm, bias
    45 deg, pitch angle 20 deg. default: length 100 mm, thermal defaults."""
    p = Params(structure="monofilament", n_bundles=1, m_filaments=1, filament_radius=0.38e-3,
               coil_radius=0.7e-3, coil_angle=20 * _DEG, bias_angle=45 * _DEG)
    return p.replace(**changes) if changes else p


def monofilament(**changes: Any) -> Params:
    """A single coiled nylon fibre, the paper's baseline (Fig. 12c: d = 0.3 mm precursor).
    default: bias 30 deg (Sec. 2, twisted sample), coil angle 20 deg, the FEM spring index."""
    p = Params(structure="monofilament", n_bundles=1, m_filaments=1, filament_radius=0.15e-3,
               coil_radius=FEM_SPRING_INDEX * 0.15e-3, coil_angle=20 * _DEG,
               bias_angle=30 * _DEG)
    return p.replace(**changes) if changes else p


#: Hemispherical total emissivity [1] of the muscle's surface for ``emissivity`` (heat_loss_model
#: 'natural'; docs/model.md section "Thermal model options" gives the sources): bare nylon
#: (polymers 0.85-0.95 in the thermal infrared), a silver-plated thread (polished silver 0.02-0.03,
#: a plated textile surface rougher: 0.02-0.1)
EMISSIVITY = {"nylon": 0.88, "silver_plated": 0.05}

#: Coil radius R_c0 [m] of ``paper_3x3_fig16``: the least-squares fit of
#: :func:`tcp_muscle.identification.calibrate.calibrated_fig16` (1.685 +- 0.078 mm), stored so
#: that the preset runs no fit; a test re-fits it.
FIG16_COIL_RADIUS = 0.0016853256184910716


def paper_3x3_fig16(**changes: Any) -> Params:
    """CALIBRATED to one headline number: ``paper_3x3`` with the coil radius fitted so that the
    actuation strain at 120 degC under 100 g is the paper's 22 % (Fig. 16), by
    :func:`tcp_muscle.identification.calibrate.calibrated_fig16` (R_c0 = 1.685 +- 0.078 mm,
    :data:`FIG16_COIL_RADIUS`). Not a validation: it matches the number it was fitted to. The
    uncalibrated muscle is :func:`paper_3x3`."""
    p = paper_3x3(coil_radius=FIG16_COIL_RADIUS)
    return p.replace(**changes) if changes else p


PRESETS = {"paper_3x3": paper_3x3, "paper_3x3_fig16": paper_3x3_fig16,
           "fem_single_fiber": fem_single_fiber, "monofilament": monofilament}


def get(name: str) -> Params:
    """A preset by name; ``ValueError`` lists the known names."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"preset = {name!r} is unknown; allowed: {sorted(PRESETS)}") from None
