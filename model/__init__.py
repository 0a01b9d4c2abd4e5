"""Mechanics of hierarchical twisted-and-coiled polymer muscles (filament -> coiled TCP)."""

from . import presets
from .capacity import load_capacity
from .coil import (
    CoilBatch,
    CoilState,
    coil_equilibrium,
    coil_equilibrium_batch,
    coil_isometric,
    coil_sensitivity,
)
from .errors import CoilContactError, ConvergenceError, OverloadError, TCPModelError
from .hierarchy import bundle_resultants, rope_response, rope_resultants, rope_tangent_stiffness
from .metrics import ActuationMetrics, actuation_metrics
from .parameters import Params, parameter_table
from .section import section_constants

__all__ = [
    "Params", "parameter_table", "presets", "coil_equilibrium", "coil_equilibrium_batch",
    "coil_isometric", "coil_sensitivity", "CoilState", "CoilBatch", "rope_response",
    "rope_resultants", "bundle_resultants", "rope_tangent_stiffness", "section_constants",
    "TCPModelError", "ConvergenceError", "CoilContactError", "OverloadError",
    "actuation_metrics", "ActuationMetrics", "load_capacity",
]
