"""The Python side of the FMU's Python core: what ``tcpm_model.c`` calls, one
:class:`Instance` per FMU instance.

This file is copied into the FMU's ``resources/`` under a content-hashed module name by
:func:`tcp_muscle.fmu_build.core_build.build_python_fmu`; it is not imported from the installed
package at run time and imports only the standard library at module level. The model (a copy
of ``tcp_muscle`` under a content-hashed package name in ``resources/``, so two FMUs in one
interpreter never share a stale copy) is imported when an instance is created: a missing
third-party package (numpy) then is a readable fatal error at instantiation.

The C side holds the state (temperature, inputs, parameter values, the last equilibrium); an
:class:`Instance` holds what follows from it (the validated parameter set) and computes: the
state derivative and heat loss (:mod:`thermal`), the exact Co-Simulation step, the coil
equilibrium warm-started from the last one, and its sensitivities. Exceptions carry the
library's message; :func:`classify` maps them to the C core's error classes.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import os
import site
import sys
from pathlib import Path
from typing import Any

#: Name of the build configuration in ``resources/``.
CONFIG_NAME = "tcp_muscle_fmu.json"
#: The Python environment recorded at build time (``resources/``).
ENV_FILE = "tcp_muscle_python.json"
HOME_VAR, PATH_VAR = "TCP_MUSCLE_PYTHONHOME", "TCP_MUSCLE_PYTHONPATH"

#: error classes of ``tcpm_model.h`` (TCPM_OK, TCPM_RANGE, ...)
OK, RANGE, OVERLOAD, CONTACT, CONVERGENCE, ERROR = range(6)
#: equilibrium outputs in the order of ``tcpm_model.h`` (Y_LENGTH ... Y_FORCE)
OUTPUTS = ("length", "contraction", "actuation_strain", "stiffness", "recovery_torque",
           "bending_moment", "end_torque", "force")


class OutOfRange(ValueError):
    """The temperature left the model's range (a Co-Simulation step is then discarded)."""


def add_paths(resources: Path) -> list[str]:
    """For an interpreter the FMU started: ``TCP_MUSCLE_PYTHONPATH`` entries to the front of
    ``sys.path`` (their ``.pth`` files processed) and, unless ``TCP_MUSCLE_PYTHONHOME`` is set,
    the site-packages recorded in ``resources/tcp_muscle_python.json``. Returns warnings."""
    warnings = []
    extra = [p for p in os.environ.get(PATH_VAR, "").split(os.pathsep) if p]
    for p in reversed(extra):
        if not os.path.isdir(p):
            warnings.append(f"tcp-muscle FMU: {PATH_VAR} entry {p} does not exist")
            continue
        if p not in sys.path:
            sys.path.insert(0, p)
        site.addsitedir(p)   # .pth files (editable installs)
    cfg = resources / ENV_FILE
    recorded = []
    if not os.environ.get(HOME_VAR) and cfg.is_file():
        recorded = json.loads(cfg.read_text(encoding="utf-8")).get("site_packages", [])
    for p in recorded:
        if not os.path.isdir(p):
            warnings.append(f"tcp-muscle FMU: recorded site-packages {p} does not exist")
        elif p not in sys.path:
            site.addsitedir(p)
    return warnings


def interpreter(embedded: bool) -> str:
    """The Python really running: its executable if that exists, else the loaded libpython,
    with version and ``sys.prefix``."""
    ver = sys.version.split()[0]
    where = "embedded Python" if embedded else "the host's Python"
    exe = sys.executable
    if exe and Path(exe).is_file():
        return f"{where} {exe} ({ver}, sys.prefix={sys.prefix})"
    lib = None
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            lib = next((ln.split()[-1] for ln in maps if "/libpython" in ln), None)
    except OSError:
        pass
    return f"{where} {ver} (libpython {lib or 'unknown'}, sys.prefix={sys.prefix})"


def load_model(resources: Path, package: str, requirements: dict[str, str], embedded: bool):
    """Import ``<package>.model`` from ``resources/<package>`` (never from the host's path)."""
    mod = sys.modules.get(package)
    if mod is None:
        init = resources / package / "__init__.py"
        spec = importlib.util.spec_from_file_location(
            package, init, submodule_search_locations=[str(init.parent)])
        if spec is None or spec.loader is None:
            raise ImportError(f"tcp-muscle FMU: bundled package {package!r} not found in "
                              f"{resources}")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[package] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            sys.modules.pop(package, None)
            raise
    try:
        model = importlib.import_module(package + ".model")
        importlib.import_module(package + ".model.thermal")
        importlib.import_module(package + ".model.electrical")
        importlib.import_module(package + ".model.coil")
        return model
    except ImportError as e:
        for k in [k for k in sys.modules if k == package or k.startswith(package + ".")]:
            sys.modules.pop(k, None)
        need = ", ".join(f"{k}=={v}" for k, v in requirements.items()) or "see requirements.txt"
        ver = f"{sys.version_info.major}.{sys.version_info.minor}"
        if embedded:
            fix = (f"install them into that environment, or set {HOME_VAR} to a Python {ver} "
                   f"environment (venv or installation) that has them, or add the directory "
                   f"holding them with {PATH_VAR}")
        else:
            fix = (f"install them into the host's Python ({HOME_VAR}/{PATH_VAR} are ignored "
                   "when the host process runs Python)")
        raise ModuleNotFoundError(
            f"tcp-muscle FMU: {interpreter(embedded)} cannot import {e.name!r}, needed by the "
            f"model (requirements: {need}; resources/requirements.txt); {fix}: {e}",
            name=e.name) from e


def classify(exc: BaseException) -> tuple[int, str]:
    """(error class, message) of an exception raised by an :class:`Instance` method."""
    names = {c.__name__ for c in type(exc).__mro__}
    if "ConvergenceError" in names:
        code = CONVERGENCE
    elif "CoilContactError" in names:
        code = CONTACT
    elif "OverloadError" in names:
        code = OVERLOAD
    elif isinstance(exc, OutOfRange):
        code = RANGE
    else:
        code = ERROR
    text = str(exc)
    if code == ERROR and not isinstance(exc, ValueError):
        text = f"{type(exc).__name__}: {text}"
    return code, text


class Instance:
    """The model of one FMU instance: the bundled library with one validated parameter set."""

    def __init__(self, resources: str, embedded: int):
        res = Path(resources)
        cfg = json.loads((res / CONFIG_NAME).read_text(encoding="utf-8"))
        self.warnings = "; ".join(add_paths(res)) if embedded else ""
        self.model = load_model(res, cfg["package"], cfg.get("requirements", {}),
                                bool(embedded))
        self.coil = sys.modules[cfg["package"] + ".model.coil"]
        self.names = [r["name"] for r in cfg["parameters"]]
        self.isometric = cfg["causality"] == "isometric"
        self.drive = cfg.get("drive", "power")
        self.nodes = cfg.get("thermal_nodes", "one")
        self.nominal_u = float(cfg["nominal_u"])
        self.p: Any = None
        self._last: tuple[tuple, Any] = ((), None)   # (fields, CoilState) of the last solve

    # ------------------------------------------------------------------ parameters
    def _params(self, values) -> Any:
        p = self.model.Params.from_dict(dict(zip(self.names, values, strict=True)))
        if p.thermal_nodes != self.nodes:   # structural: the FMU's states were built for it
            raise ValueError(f"parameter 'thermal_nodes' = {p.thermal_nodes!r}; allowed: "
                             f"{self.nodes!r} (this FMU was built with that many states)")
        return p

    def set_params(self, values: tuple) -> None:
        """Validate the whole parameter set (ValueError names parameter, value and range)."""
        self.p = self._params(values)

    def check_param(self, values: tuple, i: int, value: Any, initialized: int) -> None:
        """Refuse a value that parameter ``i`` cannot take. After initialization the whole
        set with the new value must be valid; before, only what concerns this parameter is
        refused here (the others may still change: the set is checked when initialization
        ends)."""
        new = list(values)
        new[i] = value
        try:
            self._params(new)
        except ValueError as e:
            if initialized or str(e).startswith(f"parameter '{self.names[i]}'"):
                raise

    # ------------------------------------------------------------------ thermal model
    def thermal(self, T: float, Ts: float, u: float, Tamb: float, c: float,
                partials: int) -> tuple[float, ...]:
        """The thermal model at core temperature ``T`` [K], surface temperature ``Ts`` [K] (two
        nodes; ignored for one), heating input ``u`` (P_heat [W], V [V] or I [A]), ambient
        ``Tamb`` [K] and contraction ``c`` (the resistance's): the values of ``tcpm_heat``
        (der(T), der(T_surface), heat_loss, P_heat, R, V, I), then (with ``partials``, else
        zeros) their partials with respect to (T, T_surface, u, T_amb, c), row by row.

        The power drive with one node takes :func:`thermal.rhs_partials` and
        :func:`thermal.heat_loss_partials` (closed form); every other variant differentiates
        the library's functions by the complex step (exact to rounding).
        """
        th, p = self.model.thermal, self.p
        if self.drive == "power" and th.n_states(p) == 1:
            der = th.thermal_rhs(p, T, u, Tamb)
            if not math.isfinite(der):
                raise ValueError(f"der(T) = {der!r} K/s is not finite at T = {T!r} K, P_heat = "
                                 f"{u!r} W, T_amb = {Tamb!r} K")
            loss = th.heat_loss(p, T, Tamb)
            values = [float(der), 0.0, float(loss), float(u), 0.0, 0.0, 0.0]
            jac = [[0.0] * 5 for _ in values]
            if partials:
                jac[0][0], jac[0][2], jac[0][3] = th.rhs_partials(p, T, u, Tamb)
                jac[2][0], jac[2][3] = th.heat_loss_partials(p, T, Tamb)
                jac[3][2] = 1.0
            return (*values, *(x for row in jac for x in row))
        point = (T, Ts, u, Tamb, c)
        values = [float(v) for v in self._heat(*point)]
        for name, v in zip(("der(T)", "der(T_surface)", "heat_loss"), values, strict=False):
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r} is not finite at T = {T!r} K, T_surface = "
                                 f"{Ts!r} K, heating input = {u!r}, T_amb = {Tamb!r} K")
        jac = [[0.0] * 5 for _ in values]
        if partials:
            h = 1e-30
            for j in range(5):
                z = [complex(x) for x in point]
                z[j] += 1j * h
                for i, v in enumerate(self._heat(*z)):
                    jac[i][j] = float(complex(v).imag / h)
        return (*values, *(x for row in jac for x in row))

    def _heat(self, T: Any, Ts: Any, u: Any, Tamb: Any, c: Any) -> list[Any]:
        """(der(T), der(T_surface), heat_loss, P_heat, R, V, I) on floats or complex numbers."""
        th, el, p = self.model.thermal, self.model.electrical, self.p
        two = th.n_states(p) == 2
        P = el.heating_power(p, self.drive, u, T, c)
        der = th.state_rhs(p, [T, Ts] if two else [T], P, Tamb)
        loss = th.heat_loss(p, Ts if two else T, Tamb)
        if self.drive == "power":
            return [der[0], der[1] if two else 0.0, loss, P, 0.0, 0.0, 0.0]
        R = el.resistance(p, T, c)
        V = u if self.drive == "voltage" else el.voltage_from_current(p, u, T, c)
        current = u if self.drive == "current" else el.current_from_voltage(p, u, T, c)
        return [der[0], der[1] if two else 0.0, loss, P, R, V, current]

    def cs_step(self, T: float, Ts: float, u: float, Tamb: float, c: float, dc_dT: float,
                h: float) -> tuple[float, float]:
        """(T, T_surface) [K] after a step of ``h`` [s] of the thermal ODE, the inputs held and
        the contraction of the resistance linear in T over the step, c + dc_dT (T - T_start):
        :func:`thermal.advance` for the power drive with one node (exact for the linear heat
        loss), the matrix exponential for the linear two-node power drive (exact), else an
        adaptive integration of :func:`thermal.state_rhs` with the drive's heating power
        (rtol 1e-12)."""
        th, p = self.model.thermal, self.p
        if self.drive == "power" and th.n_states(p) == 1:
            T_next = float(th.advance(p, T, u, Tamb, h))
            return (T_next, T_next)
        if self.drive == "power" and p.heat_loss_model == "linear":
            # the linear 2x2 system, exact: x(h) = x_inf + expm(A h) (x - x_inf), with A the
            # Jacobian of state_rhs (complex step: exact for a linear right-hand side)
            from scipy.linalg import expm

            x_inf = [float(v) for v in th.steady_state(p, u, Tamb)]
            A = [[0.0, 0.0], [0.0, 0.0]]
            for j in range(2):
                z = [complex(T), complex(Ts)]
                z[j] += 1e-30j
                for i, v in enumerate(th.state_rhs(p, z, u, Tamb)):
                    A[i][j] = complex(v).imag / 1e-30
            x = [a + d for a, d in zip(x_inf, expm([[a * h for a in row] for row in A]) @ [
                T - x_inf[0], Ts - x_inf[1]], strict=True)]
            return (float(x[0]), float(x[1]))
        from scipy.integrate import solve_ivp

        el, two = self.model.electrical, th.n_states(p) == 2

        def rhs(_t, x):
            return th.state_rhs(p, x, el.heating_power(p, self.drive, u, x[0],
                                                       c + dc_dT * (x[0] - T)), Tamb)

        sol = solve_ivp(rhs, (0.0, h), [T, Ts] if two else [T], method="LSODA", rtol=1e-12,
                        atol=1e-10)
        if not sol.success:
            raise ValueError(f"the thermal step of {h!r} s from T = {T!r} K did not converge: "
                             f"{sol.message}")
        x = [float(v) for v in sol.y[:, -1]]
        return (x[0], x[1] if two else x[0])

    # ------------------------------------------------------------------ equilibrium
    def _state(self, fields) -> Any:
        if fields == self._last[0]:   # the solution this instance returned last
            return self._last[1]
        names = self.model.CoilState.__slots__
        d = dict(zip(names, fields, strict=True))
        d["iterations"] = int(d["iterations"])
        return self.model.CoilState(**d)

    def _equilibrium(self, T: float, u: float, guess) -> Any:
        m, p = self.model, self.p
        if not self.coil.T_MIN <= T <= self.coil.T_MAX:
            raise OutOfRange(f"T = {T:.6g} K is outside the model's range "
                             f"[{self.coil.T_MIN:g}, {self.coil.T_MAX:g}] K (retry with a "
                             "smaller step or less heating)")
        if self.isometric:
            try:
                return m.coil_isometric(p, T, u, guess=guess)
            except m.ConvergenceError:
                if guess is None:
                    raise
                return m.coil_isometric(p, T, u, guess=None)
        return m.coil_equilibrium(p, T, u, guess=guess)

    def solve(self, T: float, u: float, guess) -> tuple[float, ...]:
        """The equilibrium outputs (:data:`OUTPUTS`) followed by the CoilState fields of the
        solution (the next call's warm start ``guess``; None: a cold start)."""
        s = self._equilibrium(T, u, None if guess is None else self._state(guess))
        y = [getattr(s, name) for name in OUTPUTS[:-1]] + [s.load]
        for name, x in zip(OUTPUTS, y, strict=True):
            if not math.isfinite(x):
                raise self.model.ConvergenceError(
                    f"coil equilibrium gave a non-finite {name} = {x!r} at T = {T:.6g} K",
                    T, s.load)
        fields = tuple(float(getattr(s, k)) for k in s.__slots__)
        self._last = (fields, s)
        return (*map(float, y), *fields)

    def sensitivities(self, T: float, u: float, state) -> tuple[float, ...]:
        """d(outputs)/dT then d(outputs)/du at the solution ``state`` (u: load or length):
        length and contraction (and force) from the library's implicit sensitivity
        (``coil_sensitivity``), the other outputs by central differences of warm-started
        solves (one-sided at a limit of the model)."""
        s = self._state(state)
        p = self.p
        dLdT, dLdF = self.model.coil_sensitivity(p, s)
        L0 = p.coil_length
        dT = dict.fromkeys(OUTPUTS, 0.0)
        du = dict.fromkeys(OUTPUTS, 0.0)
        if self.isometric:   # L = length_set: dF = (dL - dLdT dT) / dLdF
            du.update(length=1.0, contraction=-1.0 / L0, force=1.0 / dLdF)
            dT["force"] = -dLdT / dLdF
            exact = {"length", "contraction", "force"}
        else:
            dT.update(length=dLdT, contraction=-dLdT / L0, force=0.0)
            du.update(length=dLdF, contraction=-dLdF / L0, force=1.0)
            exact = {"length", "contraction", "force"}
        for name in OUTPUTS:
            if name not in exact:
                dT[name] = self._difference(s, T, u, name, "T")
                du[name] = self._difference(s, T, u, name, "u")
        return (*(float(dT[k]) for k in OUTPUTS), *(float(du[k]) for k in OUTPUTS))

    def _difference(self, s, T: float, u: float, name: str, known: str) -> float:
        m = self.model
        h = 1e-3 if known == "T" else 1e-5 * max(abs(u), self.nominal_u * 1e-2)
        base = s.load if name == "force" else getattr(s, name)
        sides = []
        for dx in (h, -h):
            Tx, ux = (T + dx, u) if known == "T" else (T, u + dx)
            try:
                r = self._equilibrium(Tx, ux, s)
            except (m.TCPModelError, ValueError):
                continue
            sides.append((dx, r.load if name == "force" else getattr(r, name)))
        if len(sides) == 2:
            return (sides[0][1] - sides[1][1]) / (2.0 * h)
        if len(sides) == 1:
            dx, v = sides[0]
            return (v - base) / dx
        raise m.ConvergenceError(f"no equilibrium next to T = {T:.6g} K for the derivative of "
                                 f"{name} by {'T' if known == 'T' else 'the mechanical input'}",
                                 T, s.load)
