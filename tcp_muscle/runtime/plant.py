"""The plant: an FMU driven like a test bench drives a real muscle.

This is the *simulator* of the model / controller / simulator / estimator split: controllers
set inputs, advance time and receive measurements; they never touch the model's internals.

Inputs are held constant between calls (sample-and-hold). The Model-Exchange interface is
integrated with SUNDIALS CVode (through :class:`fmpy.sundials.CVodeSolver`) driving the FMU's
continuous states and derivatives; the integrator is re-initialised (``solver.reset``) whenever
an input changes, because CVode's step-size and order history is only valid for the right-hand
side it was built on (without the reset the error after an input jump was 100x larger). The
Co-Simulation interface calls ``fmi3DoStep``.

Example
-------
>>> with FMUPlant("muscle.fmu", start={"T_amb": 298.15, "F_load": 0.981}) as plant:
...     plant.set_inputs(P_heat=1.0)
...     m = plant.step(0.1)          # {"time": 0.1, "length": ..., "contraction": ..., "T": ...}
"""

from __future__ import annotations

import contextlib
import copy
import math
import re
import shutil
import zipfile
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .fmi2_instance import Fmi2Instance

__all__ = ["FMUPlant", "PlantState", "PlantClosedError", "PlantError", "check_fmu_file",
           "run_open_loop", "INTERFACES"]

INTERFACES = ("ModelExchange", "CoSimulation")

_FLOAT_TYPES = ("Float64", "Float32", "Real")   # Real: FMI 2.0
_INT_TYPES = ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
              "Integer")


class PlantClosedError(RuntimeError):
    """The plant was used after :meth:`FMUPlant.close`."""


#: Model limits named from the FMU's error message: (pattern, name); the first match names it.
_LIMITS = (("temperature = .* out of range|reached the (upper|lower) limit T_m",
            "temperature_limit"),
           ("OverloadError|cannot carry|pulled straight|stretched straight", "overload"),
           ("CoilContactError|coil turns touch", "coil_contact"),
           ("ConvergenceError|did not converge", "no_convergence"))


_LIMIT_TEXT = {"temperature_limit": "the model's temperature range was left",
               "overload": "overload", "coil_contact": "coil contact",
               "no_convergence": "no converged equilibrium"}


class PlantError(RuntimeError):
    """An FMI call of the plant failed: the model reached one of its limits, or failed.

    The message is one line: what failed, at which time, with which inputs, and the FMU's own
    error message (which names the limit and the values).

    Attributes
    ----------
    time : float
        Simulation time of the failed call [s].
    inputs : dict
        The inputs held at that time, in their units.
    function : str
        The FMI function that failed (e.g. ``"fmi3GetFloat64"``).
    fmu_message : str
        First line of the FMU's error log message ("" if it logged none).
    limit : str
        ``"temperature_limit"``, ``"overload"``, ``"coil_contact"``, ``"no_convergence"`` or
        ``"plant_error"`` (anything else).
    partial : dict or None
        Set by :func:`run_open_loop`: the samples recorded before the failure.
    """

    def __init__(self, message: str, time: float, inputs: Mapping[str, float],
                 function: str = "", fmu_message: str = "", limit: str = "plant_error"):
        super().__init__(message)
        self.time = float(time)
        self.inputs = dict(inputs)
        self.function = function
        self.fmu_message = fmu_message
        self.limit = limit
        self.partial: dict[str, np.ndarray] | None = None


def check_fmu_file(path: str | Path) -> Path:
    """``path`` as a Path if it is an FMU file (a zip archive holding ``modelDescription.xml``).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        The file is not an FMU (names the path and what is wrong).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"FMU {str(p)!r} does not exist")
    if not zipfile.is_zipfile(p):
        raise ValueError(f"FMU {str(p)!r} is not an FMU: not a zip archive")
    with zipfile.ZipFile(p) as z:
        if "modelDescription.xml" not in z.namelist():
            raise ValueError(f"FMU {str(p)!r} is not an FMU: no modelDescription.xml in it")
    return p


@dataclass(frozen=True)
class PlantState:
    """A snapshot of a plant, from :meth:`FMUPlant.get_state`.

    Attributes
    ----------
    time : float
        Simulation time of the snapshot [s].
    inputs : dict
        The inputs held at that time.
    fmu_state : bytes or object
        The FMU's own state: serialized bytes when the FMU can serialize its state, else an
        ``fmi3FMUState`` handle owned (and freed on close) by the plant that made it.
    rng_state : dict
        State of the measurement-noise generator, so a restored run draws the same noise.
    owner : int
        ``id`` of the plant that made the snapshot (handles are valid only there).
    """

    time: float
    inputs: dict[str, float]
    fmu_state: Any = field(repr=False)
    rng_state: dict = field(repr=False)
    owner: int = field(repr=False)


class _NoInput:
    """Stand-in for fmpy's ``Input`` (the solver calls ``apply`` only from root functions)."""

    def apply(self, time, continuous=True, discrete=True, after_event=False):  # noqa: D401
        return None


class FMUPlant:
    """An FMI 3.0 FMU run with sample-and-hold inputs, returning measurements at sample times.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file.
    parameters : dict, optional
        Values of variables with causality ``parameter`` (e.g. ``{"h_conv": 30.0}``), set
        before initialisation. Unknown names, or names that are not parameters, raise
        ``ValueError``.
    interface : {"ModelExchange", "CoSimulation"}
        Which FMI interface to run. Model Exchange is integrated here with CVode; Co-Simulation
        uses the FMU's own solver (``rtol`` does not apply).
    start : dict, optional
        Start values, e.g. ``{"T": 298.15, "T_amb": 298.15, "F_load": 0.981}`` (state [K],
        inputs in their units). Inputs given here are the initially held inputs; inputs not
        given are held at the FMU's start values.
    outputs : tuple of str
        The measured variables returned by :meth:`step` and :meth:`measure`.
    noise : dict of str to float, optional
        Standard deviation of additive Gaussian measurement noise per measured output, in that
        output's unit. Noise is added to the returned measurements only, never to the FMU state.
    seed : int
        Seed of ``numpy.random.default_rng`` for the noise.
    rtol : float
        Relative tolerance of CVode (absolute tolerance ``rtol`` x the state nominal, as fmpy).

    Raises
    ------
    ValueError
        Unknown interface or variable names, non-finite values or values outside a variable's
        declared [min, max], negative noise.
    RuntimeError
        The FMU failed to initialise.
    FileNotFoundError
        ``fmu_path`` does not exist.

    Notes
    -----
    Time starts at 0 s. The FMU's variables are addressed by name; ``plant.input_names`` and
    ``plant.output_names`` list the inputs and measured outputs. The plant is a context manager
    and must be closed (:meth:`close`) to release the FMU instance.
    """

    def __init__(self, fmu_path: str | Path, parameters: Mapping[str, Any] | None = None,
                 interface: str = "ModelExchange", start: Mapping[str, Any] | None = None,
                 outputs: Sequence[str] = ("length", "contraction", "T"),
                 noise: Mapping[str, float] | None = None, seed: int = 0,
                 rtol: float = 1e-8) -> None:
        from fmpy import extract, read_model_description

        self._fmu: Any = None             # an fmpy FMU instance (fmpy is untyped)
        self._solver: Any = None          # fmpy's CVodeSolver (untyped), Model Exchange only
        self._unzipdir: str | None = None
        self._handles: list = []
        self._closed = True

        path = check_fmu_file(fmu_path)
        if interface not in INTERFACES:
            raise ValueError(f"interface = {interface!r} is unknown; allowed: {list(INTERFACES)}")
        if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and 0 < rtol < 1):
            raise ValueError(f"rtol = {rtol!r} must be a number in (0, 1)")

        try:
            md = read_model_description(str(path), validate=False)
        except Exception as e:  # fmpy raises plain Exceptions for an unreadable description
            raise ValueError(f"FMU {str(path)!r} is not a readable FMU: {e}") from None
        self._md = md
        self._log: deque = deque(maxlen=100)
        self._vars = {v.name: v for v in md.modelVariables}
        impl = md.modelExchange if interface == "ModelExchange" else md.coSimulation
        if impl is None:
            raise ValueError(f"FMU {path.name!r} does not implement {interface}")
        self._impl = impl
        self._interface = interface
        self._me = interface == "ModelExchange"
        self.fmu_path = path

        self._input_names = tuple(v.name for v in md.modelVariables if v.causality == "input")
        parameters = dict(parameters or {})
        start = dict(start or {})
        outputs = tuple(outputs)
        noise = dict(noise or {})

        for name in parameters:
            var = self._var(name, "parameter")
            if var.causality != "parameter":
                raise ValueError(f"parameter {name!r} is not a parameter of the FMU "
                                 f"(causality {var.causality!r}); use start= for other "
                                 "variables")
        for name in start:
            var = self._var(name, "start value")
            if var.variability == "constant" or not (
                    var.causality in ("input", "parameter")
                    or var.initial in ("exact", "approx")):
                raise ValueError(f"variable {name!r} (causality {var.causality!r}) has no "
                                 "settable start value")
        if not outputs:
            raise ValueError("outputs must name at least one variable")
        for name in outputs:
            var = self._var(name, "output")
            if var.type not in _FLOAT_TYPES:
                raise ValueError(f"output {name!r} is a {var.type}; measured outputs must be "
                                 "real-valued")
        if len(set(outputs)) != len(outputs) or "time" in outputs:
            raise ValueError(f"outputs = {outputs!r} must be distinct variable names, not "
                             "'time'")
        for name, sd in noise.items():
            if name not in outputs:
                raise ValueError(f"noise on {name!r}: not a measured output; measured: "
                                 f"{list(outputs)}")
            if not (isinstance(sd, (int, float)) and math.isfinite(sd) and sd >= 0):
                raise ValueError(f"noise[{name!r}] = {sd!r} must be a finite standard "
                                 "deviation >= 0")
        self._outputs = outputs
        self._out_vrs = [self._vars[n].valueReference for n in outputs]
        self._noise_sd = np.array([float(noise.get(n, 0.0)) for n in outputs])
        self._has_noise = bool(np.any(self._noise_sd > 0))
        self._rng = np.random.default_rng(seed)
        self._rtol = float(rtol)

        self._unzipdir = extract(str(path))
        self._open(parameters, start)

    # ------------------------------------------------------------------------------------
    # set-up and tear-down
    # ------------------------------------------------------------------------------------

    def _var(self, name: str, what: str):
        var = self._vars.get(name)
        if var is None:
            raise ValueError(f"{what} {name!r} is not a variable of the FMU "
                             f"{self._md.modelName!r}; known: {sorted(self._vars)}")
        return var

    def _checked(self, name: str, value: Any) -> float:
        """``value`` as a finite float inside the variable's declared [min, max]."""
        x = _finite(name, value)
        var = self._vars[name]
        lo = float(var.min) if var.min is not None else -math.inf
        hi = float(var.max) if var.max is not None else math.inf
        if not lo <= x <= hi:
            unit = f" {var.unit}" if getattr(var, "unit", None) else ""
            raise ValueError(f"{name} = {x!r}{unit} is outside the FMU's declared range "
                             f"[{var.min}, {var.max}]{unit}")
        return x

    def _set(self, name: str, value: Any) -> None:
        var = self._vars[name]
        vr = [var.valueReference]
        t = var.type
        if t in _FLOAT_TYPES:
            x = self._checked(name, value)
            getattr(self._fmu, "set" + t)(vr, [x])
        elif t in _INT_TYPES or t == "Enumeration":
            if isinstance(value, bool) or not float(value).is_integer():
                raise ValueError(f"{name} = {value!r} must be an integer")
            getattr(self._fmu, "setInt64" if t == "Enumeration" else "set" + t)(vr, [int(value)])
        elif t == "Boolean":
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} = {value!r} must be a bool")
            self._fmu.setBoolean(vr, [bool(value)])
        elif t == "String":
            self._fmu.setString(vr, [str(value)])
        else:
            raise ValueError(f"variable {name!r} of type {t} cannot be set")

    def _open(self, parameters: dict, start: dict) -> None:
        from fmpy.simulation import instantiate_fmu

        fmi3 = str(self._md.fmiVersion).startswith("3")
        # kept alive as long as the instance
        self._logger = _logger(self._log) if fmi3 else _logger2(self._log)
        if fmi3:
            fmu = instantiate_fmu(self._unzipdir, self._md, fmi_type=self._interface,
                                  logger=self._logger)
        elif self._unzipdir is None:
            raise RuntimeError("the FMU is not extracted")   # _open runs after extraction
        else:
            fmu = _instantiate_fmi2(self._unzipdir, self._md, self._interface, self._logger)
        self._fmu = fmu if fmi3 else Fmi2Instance(fmu)
        self._closed = False
        try:
            values = {**parameters, **start}
            later = {}
            for name, value in values.items():
                var = self._vars[name]
                if var.causality == "input" or var.initial in ("exact", "approx"):
                    self._set(name, value)
                else:
                    later[name] = value
            self._fmu.enterInitializationMode(startTime=0.0)
            for name, value in later.items():
                self._set(name, value)
            try:
                self._fmu.exitInitializationMode()
            except Exception as e:
                why = self.last_error or "see the FMU's log (plant.log_messages)"
                raise RuntimeError(f"FMU {self._md.modelName!r} failed to initialise ({e}): "
                                   f"{why}") from e
            self._time = 0.0
            if self._me:
                self._update_discrete_states()
                self._fmu.enterContinuousTimeMode()
                self._make_solver()
            self._held = {}
            for name in self._input_names:
                var = self._vars[name]
                if var.type in _FLOAT_TYPES:
                    self._held[name] = float(self._fmu.getFloat64([var.valueReference])[0])
            self._needs_reset = False
        except BaseException:
            self.close()
            raise

    @property
    def last_error(self) -> str:
        """First line of the FMU's last ERROR or FATAL log message ("" if none)."""
        for status, text in reversed(self._log):
            if status in ("ERROR", "FATAL"):
                return text.strip().splitlines()[0] if text.strip() else ""
        return ""

    def _update_discrete_states(self) -> None:
        need_update, terminate = True, False
        while need_update and not terminate:
            (need_update, terminate, _, _, time_defined, _) = self._fmu.updateDiscreteStates()
        if terminate:
            self._terminated("an event update")
        if time_defined:
            raise RuntimeError("the FMU schedules time events, which FMUPlant does not "
                               "support")

    def _terminated(self, where: str) -> None:
        """The FMU ended the simulation (at a limit of its range): a :class:`PlantError`
        with the FMU's message, which names the limit."""
        notes = [m for st, m in self._log if st in ("WARNING", "ERROR", "FATAL", "DISCARD")]
        fmu_message = _first_line(notes[-1]) if notes else ""
        limit = next((name for pat, name in _LIMITS if re.search(pat, fmu_message)),
                     "plant_error")
        held_now = getattr(self, "_held", {})
        held = ", ".join(f"{k} = {v:.6g}{_unit(self._vars[k])}" for k, v in held_now.items())
        what = _LIMIT_TEXT.get(limit, "the FMU ended the simulation")
        held = f" ({held})" if held else ""    # no inputs held yet: no empty brackets
        raise PlantError(f"{what} at t = {self._time:.6g} s{held}: the FMU ended the "
                         f"simulation in {where}: {fmu_message or 'no message'}", self._time,
                         held_now, "terminateSimulation", fmu_message, limit)

    def _make_solver(self) -> None:
        from fmpy.sundials import CVodeSolver

        fmu = self._fmu
        self._nx = self._md.numberOfContinuousStates
        self._solver = CVodeSolver(
            nx=self._nx, nz=self._md.numberOfEventIndicators,
            get_x=fmu.getContinuousStates, set_x=fmu.setContinuousStates,
            get_dx=fmu.getContinuousStateDerivatives, get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=_NoInput(), startTime=self._time, relativeTolerance=self._rtol,
            maxNumSteps=100_000)

    def close(self) -> None:
        """Terminate and free the FMU instance and delete its extracted files (idempotent)."""
        fmu, self._fmu = self._fmu, None
        self._closed = True
        self._solver = None  # CVodeFree in CVodeSolver.__del__
        if fmu is not None:
            for h in self._handles:
                try:
                    fmu.freeFMUState(h)
                except Exception:
                    pass
            self._handles = []
            try:
                fmu.terminate()
            except Exception:
                pass
            try:
                fmu.freeInstance()
            except Exception:
                pass
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __enter__(self) -> FMUPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def _check_open(self, action: str) -> None:
        if self._closed:
            raise PlantClosedError(f"cannot {action}: the plant is closed")

    # ------------------------------------------------------------------------------------
    # properties
    # ------------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Current simulation time [s]."""
        return self._time

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    @property
    def interface(self) -> str:
        """``"ModelExchange"`` or ``"CoSimulation"``."""
        return self._interface

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the FMU's inputs."""
        return self._input_names

    @property
    def output_names(self) -> tuple[str, ...]:
        """Names of the measured outputs (keys of a measurement besides ``"time"``)."""
        return self._outputs

    @property
    def inputs(self) -> dict[str, float]:
        """The inputs currently held (a copy)."""
        return dict(self._held)

    # ------------------------------------------------------------------------------------
    # running
    # ------------------------------------------------------------------------------------

    def set_inputs(self, **values: float) -> None:
        """Set inputs, held constant until the next call (sample-and-hold).

        Parameters
        ----------
        **values : float
            Input name to value in its unit, e.g. ``P_heat=1.5`` [W], ``F_load=0.98`` [N],
            ``T_amb=298.15`` [K]. Inputs not named keep their values.

        Raises
        ------
        ValueError
            An unknown input name, a non-finite value or one outside the input's declared
            [min, max] (nothing is set then).
        PlantClosedError
            The plant is closed.
        """
        self._check_open("set inputs")
        unknown = [n for n in values if n not in self._input_names]
        if unknown:
            raise ValueError(f"unknown input(s) {unknown}; the FMU's inputs are "
                             f"{list(self._input_names)}")
        new = {n: self._checked(n, v) for n, v in values.items()}
        for name, value in new.items():
            if self._held.get(name) != value:
                self._set(name, value)
                self._held[name] = value
                self._needs_reset = True

    def step(self, dt: float) -> dict[str, float]:
        """Advance by ``dt`` [s] with the held inputs and return the measurement at ``t + dt``.

        Returns
        -------
        dict
            ``{"time": t + dt, <output>: value, ...}`` in SI units, noise added if configured.

        Raises
        ------
        ValueError
            ``dt`` not a finite positive number (a negative ``dt`` would step backwards).
        PlantError
            An FMI call failed, e.g. the model left its temperature range (one-line message
            with the time, the inputs and the FMU's error).
        PlantClosedError
            The plant is closed.
        """
        self._check_open("step")
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)) \
                or not math.isfinite(dt):
            raise ValueError(f"dt = {dt!r} must be a finite number of seconds")
        if dt < 0:
            raise ValueError(f"dt = {dt!r} s: cannot step backwards in time "
                             f"(t = {self._time!r} s)")
        if dt == 0:
            raise ValueError("dt = 0 s: the sample time must be positive")
        with self._fmi_calls("step"):
            self._advance(self._time + float(dt))
        return self.measure()

    def step_to(self, t: float) -> dict[str, float]:
        """Advance to time ``t`` [s] (> :attr:`time`) and return the measurement there.

        Raises
        ------
        ValueError
            ``t`` not after the current time.
        """
        self._check_open("step")
        t = _finite("t", t)
        if t <= self._time:
            raise ValueError(f"t = {t!r} s: cannot step backwards or stand still "
                             f"(the plant is at t = {self._time!r} s)")
        with self._fmi_calls("step"):
            self._advance(t)
        return self.measure()

    def _advance(self, t_next: float) -> None:
        fmu = self._fmu
        if self._me:
            solver = self._solver
            if self._needs_reset:
                solver.reset(self._time)
                self._needs_reset = False
            t = self._time
            while True:
                state_event, _, t_ret = solver.step(t, t_next)
                done = t_ret >= t_next or math.isclose(t_ret, t_next, rel_tol=1e-12,
                                                       abs_tol=1e-12)
                t_ret = t_next if done else t_ret
                fmu.setTime(t_ret)
                step_event = False
                if self._impl.needsCompletedIntegratorStep:
                    step_event, terminate = fmu.completedIntegratorStep()
                    if terminate:
                        self._time = t_ret
                        self._terminated("an integrator step")
                if state_event or step_event:
                    fmu.enterEventMode()
                    self._update_discrete_states()
                    fmu.enterContinuousTimeMode()
                    solver.reset(t_ret)
                if done:
                    break
                t = t_ret
        else:
            _, terminate, early, last = fmu.doStep(self._time, t_next - self._time)
            if terminate:
                raise RuntimeError(f"the FMU requested termination at t = {last} s")
            if early:
                raise RuntimeError(f"the FMU returned early from doStep at t = {last} s")
        self._time = t_next

    def measure(self) -> dict[str, float]:
        """The measurement at the current time, without advancing (noise drawn if configured)."""
        self._check_open("measure")
        with self._fmi_calls("measure"):
            y = np.array(self._fmu.getFloat64(self._out_vrs), dtype=np.float64)
        if self._has_noise:
            y = y + self._noise_sd * self._rng.standard_normal(len(y))
        out = {"time": self._time}
        out.update(zip(self._outputs, y.tolist(), strict=True))
        return out

    def read(self, *names: str) -> dict[str, float]:
        """Noise-free values of any real variables (ground truth for logging and tests).

        Controllers should use :meth:`step` / :meth:`measure` instead.
        """
        self._check_open("read variables")
        vars_ = [self._var(n, "variable") for n in names]
        for v in vars_:
            if v.type not in _FLOAT_TYPES:
                raise ValueError(f"variable {v.name!r} is a {v.type}, not real-valued")
        with self._fmi_calls("read"):
            vals = self._fmu.getFloat64([v.valueReference for v in vars_]) if vars_ else []
        return dict(zip(names, (float(x) for x in vals), strict=True))

    @property
    def log_messages(self) -> list[tuple[str, str]]:
        """The FMU's log messages so far (last 100), as ``(status, message)``."""
        return list(self._log)

    @contextlib.contextmanager
    def _fmi_calls(self, action: str):
        """Turn a failed FMI call into a one-line :class:`PlantError`."""
        from fmpy.fmi1 import FMICallException

        try:
            yield
        except FMICallException as e:
            errors = [m for st, m in self._log if st in ("ERROR", "FATAL", "DISCARD")]
            fmu_message = _first_line(errors[-1]) if errors else ""
            limit = next((name for pat, name in _LIMITS if re.search(pat, fmu_message)),
                         "plant_error")
            held = ", ".join(f"{k} = {v:.6g}{_unit(self._vars[k])}"
                             for k, v in self._held.items())
            what = _LIMIT_TEXT.get(limit, f"{e.function} failed during {action}")
            text = re.sub(r"^[A-Z]\w*Error: ", "", fmu_message) if limit != "plant_error" \
                else fmu_message or str(e)
            held = f" ({held})" if held else ""
            raise PlantError(f"{what} at t = {self._time:.6g} s{held}: {text}", self._time,
                             self._held, e.function, fmu_message, limit) from None

    # ------------------------------------------------------------------------------------
    # state save / restore
    # ------------------------------------------------------------------------------------

    def get_state(self) -> PlantState:
        """Snapshot the plant (FMU state, time, held inputs, noise generator).

        The Model-Exchange integrator is re-initialised at the snapshot time both in this run
        and after any :meth:`set_state`, so a restored run reproduces the original one exactly.

        Raises
        ------
        RuntimeError
            The FMU cannot get and set its state (``canGetAndSetFMUState`` is false).
        """
        self._check_open("get the state")
        if not self._impl.canGetAndSetFMUstate:
            raise RuntimeError(f"FMU {self._md.modelName!r} cannot save its state "
                               "(canGetAndSetFMUState is false)")
        handle = self._fmu.getFMUState()
        if self._impl.canSerializeFMUstate:
            try:
                fmu_state = bytes(self._fmu.serializeFMUState(handle))
            finally:
                self._fmu.freeFMUState(handle)
        else:
            fmu_state = handle
            self._handles.append(handle)
        self._needs_reset = True
        return PlantState(self._time, dict(self._held), fmu_state,
                          copy.deepcopy(dict(self._rng.bit_generator.state)), id(self))

    def set_state(self, state: PlantState) -> None:
        """Restore a snapshot from :meth:`get_state` of this plant.

        Raises
        ------
        ValueError
            ``state`` is not a :class:`PlantState` of this plant.
        """
        self._check_open("set the state")
        if not isinstance(state, PlantState):
            raise ValueError(f"state must be a PlantState from get_state(), not "
                             f"{type(state).__name__}")
        if isinstance(state.fmu_state, bytes):
            handle = self._fmu.deserializeFMUState(state.fmu_state)
            try:
                self._fmu.setFMUState(handle)
            finally:
                self._fmu.freeFMUState(handle)
        else:
            if state.owner != id(self) or not any(h is state.fmu_state for h in self._handles):
                raise ValueError("this PlantState holds an FMU state handle of another plant")
            self._fmu.setFMUState(state.fmu_state)
        self._time = float(state.time)
        for name, value in state.inputs.items():
            self._set(name, value)
        self._held = dict(state.inputs)
        self._rng.bit_generator.state = copy.deepcopy(state.rng_state)
        if self._me:
            self._fmu.setTime(self._time)
        self._needs_reset = True


def _logger(log: deque):
    """An FMI 3 log callback that keeps ``(status, message)`` in ``log`` (nothing printed)."""
    labels = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")

    def log_message(env, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        log.append((labels[status] if 0 <= status < len(labels) else str(status), text))

    return log_message


def _logger2(log: deque):
    """An FMI 2.0 log callback (the message is a format string; its arguments are not read)
    that keeps ``(status, message)`` in ``log``."""
    labels = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")

    def log_message(env, instance, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        log.append((labels[status] if 0 <= status < len(labels) else str(status), text))

    return log_message


def fmi2_callbacks(log_message: Any) -> Any:
    """fmpy FMI 2.0 callbacks (``fmi2CallbackFunctions``) whose logger is ``log_message``
    itself, called as ``log_message(env, instance_name, status, category, message)``.

    fmpy's default callbacks and its ``instantiate_fmu(logger=...)`` route every FMI 2.0
    logger through one process-wide varargs proxy that points at the last logger it was
    given: once that logger is gone, any FMU of the process that logs through the proxy calls
    freed memory (a segmentation fault). The project's FMUs pass the logger a finished message
    (no format arguments), so no proxy is needed. Keep the returned object alive as long as
    the instance (an fmpy FMU keeps the callbacks it was instantiated with)."""
    from fmpy.fmi2 import (
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        free,
    )

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log_message)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return callbacks


def _instantiate_fmi2(unzipdir: str, md: Any, interface: str, log_message: Any) -> Any:
    """An instantiated fmpy FMI 2.0 FMU (``interface`` ``"ModelExchange"`` or
    ``"CoSimulation"``) with the callbacks of :func:`fmi2_callbacks`."""
    from fmpy.fmi2 import FMU2Model, FMU2Slave

    cs = interface == "CoSimulation"
    kind = md.coSimulation if cs else md.modelExchange
    fmu = (FMU2Slave if cs else FMU2Model)(guid=md.guid, unzipDirectory=unzipdir,
                                           modelIdentifier=kind.modelIdentifier)
    fmu.instantiate(callbacks=fmi2_callbacks(log_message))   # the FMU keeps them alive
    return fmu


def _unit(var) -> str:
    unit = getattr(var, "unit", None) or getattr(getattr(var, "declaredType", None), "unit",
                                                  None)
    return f" {unit}" if unit and unit != "1" else ""


def _first_line(message: str) -> str:
    """The first line of an FMU log message, without the wrapper's "Python exception in ..."
    prefix: ``"ValueError: temperature = ... K is out of range; ..."``."""
    line = message.strip().splitlines()[0] if message.strip() else ""
    m = re.search(r"\b([A-Z]\w*(?:Error|Exception)): (.*)", line)
    return f"{m.group(1)}: {m.group(2)}" if m else line


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} = {value!r} must be a finite number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a finite number") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} = {value!r} must be a finite number")
    return x


def run_open_loop(plant: FMUPlant, schedule: Sequence[tuple[float, Mapping[str, float]]],
                  duration: float, dt: float) -> dict[str, np.ndarray]:
    """Run ``plant`` open loop through an input schedule, sampling every ``dt``.

    Parameters
    ----------
    plant : FMUPlant
        An open plant; the run starts at its current time ``t0``.
    schedule : list of (t_start, {input: value})
        Input changes at ``t0 + t_start`` [s], ``0 <= t_start <= duration``, in non-decreasing
        order. A change between samples splits the integration at that time.
    duration : float
        Length of the run [s], a whole number of samples ``dt`` [s].
    dt : float
        Sample time [s].

    Returns
    -------
    dict of str to numpy.ndarray
        ``"time"``, every measured output, and every input (the value held from that sample
        on), each of length ``duration / dt + 1`` (the initial sample included).

    Raises
    ------
    PlantError
        An FMI call failed (a model limit reached); its ``partial`` holds the samples recorded
        before the failure, in the same format as the return value.

    Notes
    -----
    As on a test bench, the measurement at a sample time is taken before the inputs changing
    at that time are applied (outputs with direct feedthrough, such as ``length`` on
    ``F_load``, show a load step one sample later); at ``t0`` the schedule's first inputs are
    applied before the initial measurement.
    """
    dt = _finite("dt", dt)
    duration = _finite("duration", duration)
    if dt <= 0:
        raise ValueError(f"dt = {dt!r} s must be positive")
    if duration <= 0:
        raise ValueError(f"duration = {duration!r} s must be positive")
    n = round(duration / dt)
    if n < 1 or abs(n * dt - duration) > 1e-9 * duration:
        raise ValueError(f"duration = {duration!r} s is not a whole number of samples "
                         f"dt = {dt!r} s")
    events = []
    last = -math.inf
    for item in schedule:
        try:
            ts, inputs = item
        except (TypeError, ValueError):
            raise ValueError(f"schedule entry {item!r} must be (t_start, {{input: value}})") \
                from None
        ts = _finite("t_start", ts)
        if not 0.0 <= ts <= duration:
            raise ValueError(f"schedule time {ts!r} s is outside [0, {duration!r}] s")
        if ts < last:
            raise ValueError("schedule times must be in non-decreasing order")
        last = ts
        events.append((ts, dict(inputs)))

    t0 = plant.time
    eps = 1e-9 * dt
    i_ev = 0

    def apply_until(t_rel: float) -> None:
        nonlocal i_ev
        while i_ev < len(events) and events[i_ev][0] <= t_rel + eps:
            plant.set_inputs(**events[i_ev][1])
            i_ev += 1

    names = ("time",) + plant.output_names + plant.input_names
    rec = {k: np.empty(n + 1) for k in names}

    def record(k: int, m: Mapping[str, float]) -> None:
        held = plant.inputs
        for key in names:
            rec[key][k] = m[key] if key in m else held.get(key, np.nan)

    done = 0
    try:
        apply_until(0.0)
        record(0, plant.measure())
        done = 1
        for k in range(n):
            t_end = (k + 1) * dt
            while i_ev < len(events) and events[i_ev][0] < t_end - eps:
                # an input change between samples: integrate to it without a measurement
                if events[i_ev][0] > plant.time - t0 + eps:
                    plant._check_open("step")
                    with plant._fmi_calls("step"):
                        plant._advance(t0 + events[i_ev][0])
                apply_until(events[i_ev][0])
            m = plant.step_to(t0 + t_end)
            apply_until(t_end)
            record(k + 1, m)
            done = k + 2
    except PlantError as e:
        e.partial = {k: v[:done].copy() for k, v in rec.items()}
        raise
    return rec
