"""CasADi Functions called through fixed NumPy buffers.

A CasADi ``Function`` called from Python converts every NumPy argument to a ``DM`` and every
result back (tens of microseconds each), which for the MPC's one call per iteration with a
dozen arguments costs more than the evaluation itself. CasADi's ``Function.buffer()`` binds
contiguous buffers to the inputs and outputs once; :class:`BufferedFunction` owns those
buffers as NumPy arrays, copies the arguments in and evaluates (about a microsecond of
overhead).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np


class BufferedFunction:
    """A dense-input, dense-output CasADi ``Function`` evaluated into NumPy arrays.

    Parameters
    ----------
    f : casadi.Function
        The function. Every input and output must be dense (wrap sparse outputs in
        ``casadi.densify`` when building it): their nonzeros are then the column-major
        entries, which is what the buffers hold.

    Calling it with the inputs (floats or arrays of the input's shape, or its number of
    entries) returns a tuple of the outputs, each a NumPy array of the output's shape
    (a column or row vector as 1-D; a matrix as 2-D). The arrays are the buffers themselves,
    overwritten by the next call: copy what must outlive it.
    """

    def __init__(self, f: ca.Function):
        self.function = f
        # casadi's stubs declare a size argument the binding does not take: untyped here
        buffer: Any
        buffer, self._evaluate = f.buffer()
        self._buffer = buffer
        self._inputs = [_bind(f, "input", i, buffer.set_arg) for i in range(f.n_in())]
        self._outputs = [_bind(f, "output", i, buffer.set_res) for i in range(f.n_out())]
        self._views: list[np.ndarray] = []
        for i, a in enumerate(self._outputs):
            rows, cols = f.size1_out(i), f.size2_out(i)
            self._views.append(a if min(rows, cols) == 1 else a.reshape(cols, rows).T)

    def __call__(self, *args: Any) -> tuple[np.ndarray, ...]:
        if len(args) != len(self._inputs):
            raise TypeError(f"{self.function.name()} takes {len(self._inputs)} inputs, "
                            f"got {len(args)}")
        for i, (a, v) in enumerate(zip(self._inputs, args, strict=True)):
            v = np.asarray(v, dtype=float)
            if v.size != a.size:
                raise ValueError(f"input {self.function.name_in(i)!r} of "
                                 f"{self.function.name()} has {v.size} entries; allowed: "
                                 f"{a.size}")
            a[...] = v.ravel(order="F") if v.ndim > 1 else v
        self._evaluate()
        return tuple(self._views)


def _bind(f: ca.Function, kind: str, i: int, bind: Any) -> np.ndarray:
    """A zeroed array bound as the buffer of input or output ``i`` of ``f``."""
    sp = f.sparsity_in(i) if kind == "input" else f.sparsity_out(i)
    name = f.name_in(i) if kind == "input" else f.name_out(i)
    if not sp.is_dense():
        raise ValueError(f"{kind} {name!r} of {f.name()!r} is sparse; allowed: dense "
                         f"{kind}s (casadi.densify)")
    a = np.zeros(sp.nnz())
    bind(i, a.data)
    return a
