"""Type aliases for the arguments of the physics layer's formulas.

Many formulas are written once and evaluated on a float, elementwise on a NumPy array, and on
a CasADi symbol (the controllers' prediction model differentiates them), so their arguments
and results are typed :data:`Value`: any of those three, in the unit the docstring names.
"""

from __future__ import annotations

from typing import Any, TypeAlias

#: a float, a NumPy array (elementwise) or a CasADi symbol; mypy checks it as ``Any``, because
#: the three share arithmetic but no common static type
Value: TypeAlias = Any
