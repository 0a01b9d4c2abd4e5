"""The C sources of the MPC's solve (:class:`~.mpc.MPC`, solver ``"gn"``) for the C core.

:func:`write_mpc_sources` writes into a folder:

* ``mpc_gen.c`` / ``mpc_gen.h``: CasADi's C of the Functions the Python MPC evaluates (one
  source of truth for each formula): the contraction continuation from the previous
  linearisation's equilibria and from the reference state (``mpc_warm``, ``mpc_cold``, mapped
  over the K output points), its contraction-and-residual part for the final plan
  (``mpc_traj_warm``), the equilibrium from the reference state (``mpc_traj_cold``), the
  temperatures along a plan by the thermal step of every sample (``mpc_traj_T``) and, for a heat
  loss that is not affine, the temperatures with their sensitivities to the moves
  (``mpc_lin``); generated with the prefix ``mpc_`` so that it links beside other generated
  cores;
* ``mpc_config.h``: sizes and the fixed constants (:data:`CONSTANTS`), and the output and node
  times a controller core reads;
* ``mpc_data.h``: the tables only the solve reads (the affine rows phi, Gamma, psi of the
  condensed thermal model, the tracking weights, the shift of the plan by one sample), included
  by ``mpc_core.c`` alone;
* ``mpc_tuning.h`` (``tuning=True``, for a controller core): the per-run settings
  (:data:`TUNING_CONSTANTS`: power limit, ambient, weights, stop rule, G_low) with the
  initializer ``MPC_TUNING_INIT`` of the solve's ``tcpm_mpc_tuning``, and the block-end
  temperatures' sensitivities to the initial nodes and to the heat-flow disturbance (the
  back-off tube).

The solve itself (``mpc_core.c``) reads none of the per-run settings from a header: they are
its run-time argument ``tcpm_mpc_tuning`` (:class:`CoreMPC` fills it from the Python object),
so MPCs of one model and grid that differ in P_max, T_amb, T_max, T_margin, rho, y_scale, w_du,
tol or max_iter share one compiled host library.

Every constant is written as the shortest decimal that reads back as the same double
(``repr``), so the C core computes with the Python object's numbers bit for bit.
The C of what the Python MPC assembles in NumPy (the Gauss-Newton loop, the QP's data, the
hard/soft choice and its fallback, the checks) is ``fmu_build/cores/controller/mpc_core.c``;
the QP is solved by DAQP (:mod:`tcp_muscle.fmu_build.daqp`).
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from tcp_muscle.fmu_build.casadi_c import generate_c, work_sizes
from tcp_muscle.model.coil import NEWTON_TOL, RESIDUAL_GUARANTEE

if TYPE_CHECKING:
    from .mpc import MPC

#: the unit [K] of the soft QP's slack variables in DAQP (solver "c", or qp "daqp"): the same
#: QP, its slack block of the Hessian eps_s * SLACK_SCALE^2 instead of eps_s (well conditioned
#: for DAQP's Cholesky factor)
SLACK_SCALE = 1e4
#: DAQP's iteration limit (one constraint added or removed per iteration; the MPC's QPs take
#: a few, at most a few hundred)
QP_ITER_LIMIT = 1000
#: DAQP's infinity (a bound beyond it is absent)
DAQP_INF = 1e30

#: the generated functions' names, in the order written
FUNCTIONS = ("mpc_warm", "mpc_cold", "mpc_traj_warm", "mpc_traj_cold", "mpc_traj_T", "mpc_lin")
#: the scalar constants of ``mpc_config.h`` (the model's and the solver's, fixed per build):
#: macro name -> what it is
CONSTANTS = {
    "MPC_DT": "sample time [s]",
    "MPC_NEWTON_TOL": "the library's Newton tolerance (scaled residual)",
    "MPC_RESIDUAL_GUARANTEE": "the largest scaled residual trusted for a continued equilibrium",
    "MPC_EPS_S": "curvature of the slacks in the soft QP",
    "MPC_SLACK_SCALE": "unit of the soft QP's slack variables in DAQP [K]",
    "MPC_QP_ITER_LIMIT": "DAQP's iteration limit",
}
#: the per-run settings of ``mpc_tuning.h`` (a controller core's compiled-in values; the solve
#: takes them at run time as ``tcpm_mpc_tuning``): macro name -> what it is
TUNING_CONSTANTS = {
    "MPC_P_MAX": "power limit [W]",
    "MPC_T_MAX": "temperature limit [K]",
    "MPC_T_MARGIN": "least back-off of the limit [K]",
    "MPC_T_AMB": "the ambient temperature of the settings [K]",
    "MPC_RHO": "L1 penalty per K of violation per node",
    "MPC_Y_SCALE": "contraction error scale [1]",
    "MPC_W_DU": "move penalty",
    "MPC_TOL": "Gauss-Newton stop: max |dP| / P_max",
    "MPC_MAX_ITER": "Gauss-Newton iterations per sample",
    "MPC_G_LOW": "smallest secant conductance [W/K]: zero power cools to T_amb + d / G_LOW",
}
#: the fields of ``tcpm_mpc_tuning`` (mpc_core.h), in order: field -> its macro
TUNING_FIELDS = {"P_max": "MPC_P_MAX", "T_amb": "MPC_T_AMB", "G_low": "MPC_G_LOW",
                 "rho": "MPC_RHO", "y_scale": "MPC_Y_SCALE", "w_du": "MPC_W_DU",
                 "tol": "MPC_TOL", "max_iter": "MPC_MAX_ITER"}


def check_supported(mpc: MPC) -> None:
    """``ValueError`` naming what of ``mpc`` the C core does not provide."""
    s = mpc.s
    if s.solver not in ("gn", "c"):
        raise ValueError(f"solver = {s.solver!r}: the C core is the Gauss-Newton solve; "
                         "allowed: gn, c")
    if s.slew is not None:
        raise ValueError(f"slew = {s.slew!r} W/s: the MPC's C core has no slew rows; allowed: "
                         "None, or the Python solve (solver gn)")


def _c(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(x)


def _arr(name: str, values: Any, ctype: str = "double") -> str:
    a = np.asarray(values)
    f = (lambda x: str(int(x))) if ctype == "int" else _c

    def flat(v: np.ndarray) -> str:
        return ",\n    ".join(", ".join(f(x) for x in v[i:i + 4]) for i in range(0, len(v), 4))

    if a.ndim == 2:      # one brace per row
        body = ",\n    ".join("{" + flat(row) + "}" for row in a)
    else:
        body = flat(a.ravel())
    dims = "".join(f"[{d}]" for d in a.shape)
    return f"static const {ctype} {name}{dims} = {{\n    {body}\n}};\n"


def _renamed(name: str, f: ca.Function) -> ca.Function:
    args = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return ca.Function(name, args, f.call(args), [f.name_in(i) for i in range(f.n_in())],
                       [f.name_out(i) for i in range(f.n_out())])


def mpc_functions(mpc: MPC) -> list[ca.Function]:
    """The CasADi Functions of :data:`FUNCTIONS` (``mpc_lin`` only for a heat loss that is
    not affine), each the Function the Python MPC calls, renamed; the trajectories (``mpc_traj_T``,
    ``mpc_lin``) in their MX form, which calls the thermal step's Function at each sample
    where the Python MPC's SX form has the steps inlined (the same operations, a far smaller
    C file: tests/test_mpc_c.py checks that both give the same doubles)."""
    fs = [_renamed("mpc_warm", mpc._warm.function),
          _renamed("mpc_cold", mpc._cold.function),
          _renamed("mpc_traj_warm", mpc._traj_warm.function),
          _renamed("mpc_traj_cold", mpc._traj_cold.function),
          _renamed("mpc_traj_T", mpc.traj_temperatures_mx)]
    if mpc._lin is not None:
        # the same operations with each thermal step a call (compact C; the Python MPC's own
        # Function has the steps inlined)
        fs.append(_renamed("mpc_lin", mpc.linearise_function(ca.MX)))
    return fs


def config_header(mpc: MPC, fs: list[ca.Function]) -> str:
    """The text of ``mpc_config.h``."""
    s = mpc.s
    lines = ["/* generated by tcp_muscle.controllers.mpc_codegen: the sizes and constants of "
             "one MPC */", "#ifndef MPC_CONFIG_H", "#define MPC_CONFIG_H", "#include <math.h>",
             "", f"#define MPC_N {mpc.N}        /* moves */",
             f"#define MPC_K {mpc.K}        /* output points */",
             f"#define MPC_M {mpc.M}        /* samples of the horizon */",
             f"#define MPC_NZ {mpc.nz}       /* thermal nodes (core first) */",
             f"#define MPC_AFFINE {int(mpc.affine)}   /* linear heat loss: constant condensed "
             "matrices */"]
    lines += [f"#define {k} {v}" for k, v in work_sizes(fs, "MPC").items()]
    values = {"MPC_DT": s.dt, "MPC_NEWTON_TOL": NEWTON_TOL,
              "MPC_RESIDUAL_GUARANTEE": RESIDUAL_GUARANTEE, "MPC_EPS_S": 1e-8,
              "MPC_SLACK_SCALE": SLACK_SCALE, "MPC_QP_ITER_LIMIT": QP_ITER_LIMIT}
    lines += _defines(CONSTANTS, values)
    lines += ["", "/* output (cost) points and block ends, relative to now [s] */",
              _arr("MPC_OUT_TIMES", mpc.out_times), _arr("MPC_NODE_TIMES", mpc.node_times),
              "#endif"]
    return "\n".join(lines) + "\n"


def _defines(names: dict[str, str], values: dict[str, Any]) -> list[str]:
    return [f"#define {k} {v if isinstance(v, int) else '(' + _c(v) + ')'}   /* {desc} */"
            for k, desc in names.items() for v in (values[k],)]


def tuning_values(mpc: MPC) -> dict[str, Any]:
    """The values of :data:`TUNING_CONSTANTS` of ``mpc`` (the Python object's doubles)."""
    s = mpc.s
    return {"MPC_P_MAX": s.P_max, "MPC_T_MAX": s.T_max, "MPC_T_MARGIN": s.T_margin,
            "MPC_T_AMB": s.T_amb, "MPC_RHO": s.rho, "MPC_Y_SCALE": s.y_scale,
            "MPC_W_DU": s.w_du, "MPC_TOL": s.tol, "MPC_MAX_ITER": int(s.max_iter),
            "MPC_G_LOW": mpc.G_low}


def tuning_header(mpc: MPC) -> str:
    """The text of ``mpc_tuning.h``: the per-run settings of ``mpc`` as macros, the
    initializer ``MPC_TUNING_INIT`` of a ``tcpm_mpc_tuning`` from them, and the back-off tube's
    sensitivities (at the settings' operating point for a heat loss that is not affine)."""
    assert mpc.s.P_max is not None
    lines = ["/* generated by tcp_muscle.controllers.mpc_codegen: the per-run settings of one "
             "MPC (a controller core's compiled-in tcpm_mpc_tuning) */", "#ifndef MPC_TUNING_H",
             "#define MPC_TUNING_H", "#include <math.h>", ""]
    lines += _defines(TUNING_CONSTANTS, tuning_values(mpc))
    lines += ["#define MPC_TUNING_INIT {" + ", ".join(TUNING_FIELDS.values()) + "}", "",
              "/* d T(block end j) / d z0 [1] and / d d [K/W] (the back-off tube) */",
              _arr("MPC_DT_DZ0", mpc.dT_dz0), _arr("MPC_DT_DD", mpc.dT_dd), "#endif"]
    return "\n".join(lines) + "\n"


def data_header(mpc: MPC) -> str:
    """The text of ``mpc_data.h``."""
    s = mpc.s
    prev_starts = mpc.move_times
    t_new = mpc.move_times + s.dt
    shift = np.clip(np.searchsorted(prev_starts, t_new, side="right") - 1, 0, mpc.N - 1)
    lines = ["/* generated by tcp_muscle.controllers.mpc_codegen: the tables of the solve "
             "(mpc_core.c only) */", "#ifndef MPC_DATA_H", "#define MPC_DATA_H", "",
             "/* tracking weights (K) */", _arr("MPC_W", mpc._w),
             "/* the move of the previous plan at each move's start one sample later */",
             _arr("MPC_SHIFT", shift, "int"),
             "/* the unloaded reference state (eps_r, theta_c, R_c) of the Newton start */",
             _arr("MPC_X_REF", np.asarray(mpc.pred.reference_state, dtype=float))]
    if mpc.affine:
        phi, gam, psi = mpc._affine_rows
        lines += ["/* T = phi z0 + Gam (u + d) + psi T_amb: rows the block ends (N), then the "
                  "output points (K); row-major */",
                  _arr("MPC_PHI", np.asarray(phi)), _arr("MPC_GAM", np.asarray(gam)),
                  _arr("MPC_PSI", np.asarray(psi))]
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def write_mpc_sources(mpc: MPC, dest: Path | str, tuning: bool = True) -> list[Path]:
    """Write ``mpc_gen.c``, ``mpc_gen.h``, ``mpc_config.h``, ``mpc_data.h`` and (``tuning``)
    ``mpc_tuning.h`` of ``mpc`` into the folder ``dest`` (created); return their paths.

    Raises
    ------
    ValueError
        Naming a setting of ``mpc`` the C core does not support (:func:`check_supported`).
    """
    check_supported(mpc)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    fs = mpc_functions(mpc)
    generate_c(fs, dest, "mpc", "MPC", symbol_prefix="mpc_", sizes_header=False)
    (dest / "mpc_config.h").write_text(config_header(mpc, fs), encoding="utf-8")
    (dest / "mpc_data.h").write_text(data_header(mpc), encoding="utf-8")
    names = ["mpc_gen.c", "mpc_gen.h", "mpc_config.h", "mpc_data.h"]
    if tuning:
        (dest / "mpc_tuning.h").write_text(tuning_header(mpc), encoding="utf-8")
        names.append("mpc_tuning.h")
    return [dest / n for n in names]


# ------------------------------------------------------------------ the C core from Python
def core_dir() -> Path:
    """The folder of ``mpc_core.c`` and ``mpc_core.h``."""
    import tcp_muscle.fmu_build as fb

    return Path(fb.__file__).parent / "cores" / "controller"


def load_core_library(mpc: MPC, cache_dir: Path | None = None, extra: Sequence[Path] = ()
                      ) -> ctypes.CDLL:
    """The host library of ``mpc``'s C core (cached): the generated sources and
    ``mpc_core.c`` (and ``extra`` C files) compiled per model and grid (the per-run settings
    are run-time data, :func:`tuning_struct`: no rebuild for another P_max, T_amb or weights),
    DAQP's objects once (:func:`tcp_muscle.fmu_build.host_library.build_objects`)."""
    import tempfile

    from tcp_muscle.fmu_build.daqp import daqp_sources
    from tcp_muscle.fmu_build.host_library import build_objects, load_host_library

    dq = daqp_sources(cache_dir)
    objs = build_objects(dq.sources, [dq.include_dir], cache_dir=cache_dir)
    with tempfile.TemporaryDirectory(prefix="tcpm_mpc_") as td:
        gen = Path(td)
        write_mpc_sources(mpc, gen, tuning=False)
        return load_host_library("tcpm_mpc", [gen / "mpc_gen.c", core_dir() / "mpc_core.c",
                                              *extra],
                                 [gen, core_dir(), dq.include_dir], objects=objs,
                                 cache_dir=cache_dir)


def result_type(N: int, K: int) -> type[ctypes.Structure]:
    """The ctypes mirror of ``tcpm_mpc_result`` for N moves and K output points."""
    class Result(ctypes.Structure):
        _fields_ = [("power", ctypes.c_double), ("plan", ctypes.c_double * N),
                    ("temperatures", ctypes.c_double * N), ("outputs", ctypes.c_double * K),
                    ("iterations", ctypes.c_int), ("status", ctypes.c_int),
                    ("slack_max", ctypes.c_double)]
    return Result


class Tuning(ctypes.Structure):
    """The ctypes mirror of ``tcpm_mpc_tuning`` (mpc_core.h)."""
    _fields_ = [("P_max", ctypes.c_double), ("T_amb", ctypes.c_double),
                ("G_low", ctypes.c_double), ("rho", ctypes.c_double),
                ("y_scale", ctypes.c_double), ("w_du", ctypes.c_double),
                ("tol", ctypes.c_double), ("max_iter", ctypes.c_int)]


#: the ranges of ``tcpm_mpc_tuning_check`` (mpc_core.h): field, test, allowed
TUNING_RANGES = (
    ("P_max", lambda v: math.isfinite(v) and v > 0.0, "finite, > 0 W"),
    ("T_amb", math.isfinite, "finite [K]"),
    ("G_low", lambda v: math.isfinite(v) and v > 0.0, "finite, > 0 W/K"),
    ("rho", lambda v: math.isfinite(v) and v >= 0.0, "finite, >= 0"),
    ("y_scale", lambda v: math.isfinite(v) and v > 0.0, "finite, > 0"),
    ("w_du", lambda v: math.isfinite(v) and v >= 0.0, "finite, >= 0"),
    ("tol", lambda v: math.isfinite(v) and v >= 0.0, "finite, >= 0"),
    ("max_iter", lambda v: v >= 1, ">= 1"),
)


def tuning_struct(mpc: MPC) -> Tuning:
    """The ``tcpm_mpc_tuning`` of ``mpc``: its settings' doubles (and ``G_low``) unchanged."""
    v = tuning_values(mpc)
    return Tuning(**{f: v[m] for f, m in TUNING_FIELDS.items()})


class CoreMPC:
    """The C core of an :class:`~.mpc.MPC` (``mpc_core.c`` with its generated sources and
    DAQP) compiled into a host library (:mod:`tcp_muscle.fmu_build.host_library`, cached) and
    called with ctypes: one state (``tcpm_mpc``) and one work (``tcpm_mpc_work``) per
    instance.

    Raises
    ------
    ValueError
        For a setting the C core does not support (:func:`check_supported`).
    RuntimeError
        If DAQP's sources are not available or compilation fails.
    """

    def __init__(self, mpc: MPC, cache_dir: Path | None = None):
        check_supported(mpc)
        self.N, self.K, self.nz = mpc.N, mpc.K, mpc.nz
        try:
            lib = load_core_library(mpc, cache_dir)
        except RuntimeError as e:
            why = " ".join(str(e).split("\n")[0].split())
            raise RuntimeError(f"the MPC's C core (solver 'c') cannot be built: {why}; for DAQP "
                               "offline set TCPM_DAQP_SDIST, or run the Python solve "
                               "(--solver gn)") from None
        self.lib = lib
        dp = ctypes.POINTER(ctypes.c_double)
        lib.tcpm_mpc_sizeof.restype = ctypes.c_size_t
        lib.tcpm_mpc_work_sizeof.restype = ctypes.c_size_t
        lib.tcpm_mpc_result_sizeof.restype = ctypes.c_size_t
        self.Result = result_type(self.N, self.K)
        if lib.tcpm_mpc_result_sizeof() != ctypes.sizeof(self.Result):
            raise RuntimeError("tcpm_mpc_result: the library's layout differs from ctypes'")
        lib.tcpm_mpc_tuning_sizeof.restype = ctypes.c_size_t
        if lib.tcpm_mpc_tuning_sizeof() != ctypes.sizeof(Tuning):
            raise RuntimeError("tcpm_mpc_tuning: the library's layout differs from ctypes'")
        #: the solve's run-time settings (from ``mpc``'s, at construction)
        self.tuning = tuning_struct(mpc)
        lib.tcpm_mpc_tuning_check.restype = ctypes.c_int
        lib.tcpm_mpc_tuning_check.argtypes = [ctypes.c_void_p]
        if lib.tcpm_mpc_tuning_check(ctypes.byref(self.tuning)) != 0:
            for f, ok, allowed in TUNING_RANGES:
                v = getattr(self.tuning, f)
                if not ok(v):
                    raise ValueError(f"{f} = {v!r} is out of the C core's range; allowed: "
                                     f"{allowed}")
            raise ValueError("the MPC's settings are out of the C core's range")
        lib.tcpm_mpc_move_hessian.argtypes = [ctypes.c_void_p, dp]
        self.state = ctypes.create_string_buffer(lib.tcpm_mpc_sizeof())
        self.work = ctypes.create_string_buffer(lib.tcpm_mpc_work_sizeof())
        lib.tcpm_mpc_work_init.restype = ctypes.c_int
        lib.tcpm_mpc_work_init.argtypes = [ctypes.c_void_p]
        lib.tcpm_mpc_work_free.argtypes = [ctypes.c_void_p]
        lib.tcpm_mpc_reset.argtypes = [ctypes.c_void_p]
        lib.tcpm_mpc_newton_restarts.argtypes = [ctypes.c_void_p]
        lib.tcpm_mpc_newton_restarts.restype = ctypes.c_int
        lib.tcpm_mpc_qp_iterations.argtypes = [ctypes.c_void_p]
        lib.tcpm_mpc_qp_iterations.restype = ctypes.c_int
        lib.tcpm_mpc_solve.restype = ctypes.c_int
        lib.tcpm_mpc_solve.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, dp,
                                       ctypes.c_double, dp,
                                       ctypes.c_double, ctypes.c_double, ctypes.c_double, dp,
                                       dp, ctypes.c_void_p]
        if lib.tcpm_mpc_work_init(self.work) != 0:
            raise RuntimeError("tcpm_mpc_work_init failed (DAQP setup or memory)")
        self._free = lib.tcpm_mpc_work_free
        self.res = self.Result()
        self._z = np.zeros(self.nz)
        self._ref = np.zeros(self.K)
        self._Tl = np.zeros(self.N)
        self._Pu = np.zeros(self.N)
        self.reset()

    def reset(self) -> None:
        """A fresh state (no plan, no path, no active sets)."""
        self.lib.tcpm_mpc_reset(self.state)

    def solve(self, z0: np.ndarray, F: float, ref: np.ndarray, P_prev: float, T_amb: float,
              d: float, T_limit: np.ndarray, P_upper: np.ndarray | None) -> Any:
        """``tcpm_mpc_solve``; returns the ctypes result (overwritten by the next call)."""
        dp = ctypes.POINTER(ctypes.c_double)
        self._z[:] = z0
        self._ref[:] = ref
        self._Tl[:] = T_limit
        pu = None
        if P_upper is not None:
            self._Pu[:] = P_upper
            pu = self._Pu.ctypes.data_as(dp)
        self.lib.tcpm_mpc_solve(self.state, self.work, ctypes.byref(self.tuning),
                                self._z.ctypes.data_as(dp), float(F),
                                self._ref.ctypes.data_as(dp), float(P_prev), float(T_amb),
                                float(d), self._Tl.ctypes.data_as(dp), pu,
                                ctypes.byref(self.res))
        return self.res

    def move_hessian(self) -> np.ndarray:
        """The move penalty's Hessian (N, N) the C core computes from :attr:`tuning`."""
        H = np.zeros((self.N, self.N))
        self.lib.tcpm_mpc_move_hessian(ctypes.byref(self.tuning),
                                       H.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        return H

    @property
    def newton_restarts(self) -> int:
        """Continuations of the state that fell back to the reference start."""
        return int(self.lib.tcpm_mpc_newton_restarts(self.state))

    @property
    def qp_iterations(self) -> int:
        """DAQP iterations of the last solve's QPs."""
        return int(self.lib.tcpm_mpc_qp_iterations(self.work))

    def state_bytes(self) -> bytes:
        """A copy of the state (``tcpm_mpc`` is plain data)."""
        return bytes(self.state.raw)

    def set_state_bytes(self, b: bytes) -> None:
        """Restore a state from :meth:`state_bytes`."""
        ctypes.memmove(self.state, b, len(self.state.raw))

    def __del__(self):
        free = getattr(self, "_free", None)
        if free is not None:
            free(self.work)
            self._free = None
