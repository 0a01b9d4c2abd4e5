"""Reference radii of the hierarchy's helices (closure 2: neighbours touch), from the structure
and the filament radius alone."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .parameters import Params


def bundle_reference_radius(p: Params) -> float:
    """r_b0: helix radius of the filaments in a bundle (closure 2: touching on a ring)."""
    if p.structure == "monofilament":
        return 0.0
    return p.filament_radius / math.sin(math.pi / p.m_filaments)


def rope_reference_radius(p: Params) -> float:
    """r_r0: helix radius of the bundle centrelines (closure 2: envelopes r_b0 + r_f0 touch)."""
    if p.structure == "monofilament":
        return 0.0
    return (bundle_reference_radius(p) + p.filament_radius) / math.sin(math.pi / p.n_bundles)


def rope_envelope_radius(p: Params) -> float:
    """a: radius of the rope's envelope section (the radius used in Eqs. 55 and 62)."""
    if p.structure == "monofilament":
        return p.filament_radius
    return rope_reference_radius(p) + bundle_reference_radius(p) + p.filament_radius
