"""FMU robustness: misuse of the FMI API, long runs, many instances.

Every case runs in its own process (``tests/fixtures/fmu_harness.py``: in a child forked from a
parent that has imported fmpy, numpy and scipy; the runs that measure the resident set, the long
runs and the many instances, in a fresh interpreter), so a crash of the host is a negative
return code and a failed test, never a crashed session.

**Misuse.** Each case makes one FMI call through fmpy's low-level ctypes API and is judged
against FMI 3.0: "When detecting illegal arguments or a function call not allowed in the current
state according to the respective state machine, the FMU must return fmi3Error" (section 2.2.3,
status ``fmi3Error``), plus a log message, and the host must survive (a fresh instance works
afterwards in the same process). The allowed states per function follow the FMI 3.0 state
machine (e.g. ``fmi3SetContinuousStates`` only in Continuous-Time Mode, ``fmi3DoStep`` only in
Step Mode of a Co-Simulation instance, ``fmi3GetContinuousStates``/``...Derivatives`` from
Initialization Mode on, ``fmi3Set*`` in Event/Continuous-Time Mode only on inputs and tunable
parameters).

Where the FMU cannot give the prescribed status, the case carries a :class:`Known` defect: the
test then checks that the observed behaviour is exactly the recorded one and reports it as
``xfail`` with call, observed and prescribed status; any other outcome fails, including the
defect being fixed (then move the case to the conforming list).
The wrong status is never asserted as correct.

Double free through a stale pointer is undefined behaviour in any FMI implementation and is not
called; ``test_double_free_is_unreachable_through_fmuplant`` shows our host code never makes that
call (fmpy's own ``freeInstance`` does not guard against a second call).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from textwrap import dedent

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tcp_muscle.model import coil_equilibrium, presets, thermal
from tests.fixtures.fmu_builds import built
from tests.fixtures.fmu_harness import STATUS, run_child, run_forked

OK, ERROR = "fmi3OK", "fmi3Error"


@pytest.fixture(scope="session")
def fmu(tcp_fmu) -> Path:
    """The Python-backed FMU, the isometric one next to it (for the FMU-state cases)."""

    iso = tcp_fmu.with_name("TCPMuscleIsometric.fmu")
    if not iso.exists():
        try:
            os.link(built("python", causality="isometric"), iso)
        except FileExistsError:      # another xdist worker linked it first
            pass
    return tcp_fmu


@pytest.fixture(scope="session", params=["python", "native"])
def core_fmu(request, tcp_fmu, tmp_path_factory) -> Path:
    """The isotonic FMI 3.0 FMU on each model core (the misuse cases above set parameters the
    native core compiles in, so they run on the Python core; the native core's misuse cases
    are in tests/test_native_fmu.py and tests/test_fmu_abuse.py)."""
    if request.param == "python":
        return tcp_fmu

    return built("native")


def _is_python_core(fmu: Path) -> bool:
    """Whether the FMU runs the Python core (its resources hold the core's module)."""
    import zipfile

    with zipfile.ZipFile(fmu) as z:
        return any(n.startswith("resources/tcp_muscle_core_") for n in z.namelist())


# ============================================================================ misuse


@dataclass(frozen=True)
class Known:
    """A recorded deviation from the standard: what the FMU does instead, and why."""

    observed: str      # "fmi3OK", "fmi3Error", ... or a signal name ("SIGSEGV")
    why: str


@dataclass(frozen=True)
class Case:
    id: str
    call: str          # the call and the FMI state it is made in
    body: str          # child code; ends with one probe("call", ...)
    prescribed: str    # status the standard prescribes
    words: tuple[str, ...] = ()   # the log message must contain these (prescribed error)
    kind: str = "me"   # interface of the healthy() check after the call
    known: Known | None = None
    logs: bool = True  # False: the FMU cannot log (NULL instance); then no message must come


def _me(setup: str = "start(f)") -> str:
    return f"md, f, vr = open_fmu(FMU)\n{setup}\n"


def _cs(setup: str = "start(f, 'cs')") -> str:
    return f"md, f, vr = open_fmu(FMU, 'cs')\n{setup}\n"


CASES = [
    # ---------------------------------------------------------------- wrong FMI state
    Case("do_step_on_model_exchange",
         "fmi3DoStep on a Model Exchange instance (Continuous-Time Mode)",
         _me() + """
f.setFloat64([vr["P_heat"]], [3.0])
T0 = f.getFloat64([vr["T"]])[0]
probe("call", raw_do_step, f, 0.0, 1.0)
emit(label="T", before=T0, after=f.getFloat64([vr["T"]])[0])
""", ERROR, ("fmi3DoStep", "not allowed for a Model Exchange instance")),
    Case("do_step_co_simulation_before_initialization",
         "fmi3DoStep on a Co-Simulation instance in Instantiated state",
         _cs("") + 'probe("call", raw_do_step, f, 0.0, 1.0)\n', ERROR,
         ("fmi3DoStep", "not allowed in state Instantiated"), kind="cs"),
    Case("do_step_after_terminate",
         "fmi3DoStep on a Co-Simulation instance in Terminated state",
         _cs() + 'f.terminate()\nprobe("call", raw_do_step, f, 0.0, 1.0)\n', ERROR,
         ("fmi3DoStep", "not allowed in state Terminated"), kind="cs"),
    Case("set_states_instantiated",
         "fmi3SetContinuousStates in Instantiated state",
         _me("") + 'probe("call", f.setContinuousStates, states(300.0), 1)\n', ERROR,
         ("fmi3SetContinuousStates", "not allowed in state Instantiated")),
    Case("set_states_initialization_mode",
         "fmi3SetContinuousStates in Initialization Mode",
         _me("f.enterInitializationMode()")
         + 'probe("call", f.setContinuousStates, states(300.0), 1)\n', ERROR,
         ("fmi3SetContinuousStates", "not allowed in state InitializationMode")),
    Case("set_states_event_mode",
         "fmi3SetContinuousStates in Event Mode (after fmi3ExitInitializationMode)",
         _me("f.enterInitializationMode(); f.exitInitializationMode()")
         + 'probe("call", f.setContinuousStates, states(300.0), 1)\n', ERROR,
         ("fmi3SetContinuousStates", "not allowed in state EventMode")),
    Case("set_states_on_co_simulation",
         "fmi3SetContinuousStates (Model Exchange only) on a Co-Simulation instance",
         _cs() + 'probe("call", f.fmi3SetContinuousStates, f.component, states(300.0), 1)\n',
         ERROR, ("fmi3SetContinuousStates", "not allowed for a Co-Simulation instance"),
         kind="cs"),
    Case("get_derivatives_instantiated",
         "fmi3GetContinuousStateDerivatives in Instantiated state",
         _me("") + 'probe("call", f.getContinuousStateDerivatives, states(0.0), 1)\n', ERROR,
         ("fmi3GetContinuousStateDerivatives", "not allowed in state Instantiated")),
    Case("get_states_instantiated",
         "fmi3GetContinuousStates in Instantiated state",
         _me("") + 'probe("call", f.getContinuousStates, states(0.0), 1)\n', ERROR,
         ("fmi3GetContinuousStates", "not allowed in state Instantiated")),
    Case("set_state_output_variable_continuous_time",
         "fmi3SetFloat64 on T (output, initial=exact) in Continuous-Time Mode",
         _me() + 'probe("call", f.setFloat64, [vr["T"]], [300.0])\n', ERROR,
         ("fmi3SetFloat64", "T (causality output, initial exact) cannot be set after "
          "initialisation")),
    Case("getter_with_null_instance",
         "fmi3GetFloat64 before instantiation (instance = NULL; fmpy FMU3Model not "
         "instantiated)",
         'md, f, vr = open_fmu(FMU, instantiate=False)\n'
         # the standard defines only fmi3FreeInstance(NULL); fmi3Error is the Reference FMUs'
         # convention. A NULL instance has no logger: no message is possible (and none comes)
         'probe("call", f.getFloat64, [vr["length"]])\n', ERROR, logs=False),
    # ------------------------------------------------------- fixed parameters after init
    Case("fixed_float64_after_initialization",
         "fmi3SetFloat64 of a fixed parameter (coil_length) in Continuous-Time Mode",
         _me() + """
probe("call", f.setFloat64, [vr["coil_length"]], [0.2])
assert f.getFloat64([vr["coil_length"]])[0] == 0.1
""", ERROR, ("coil_length", "fixed")),
    Case("fixed_float64_in_event_mode",
         "fmi3SetFloat64 of a fixed parameter (coil_angle) in Event Mode",
         _me("f.enterInitializationMode(); f.exitInitializationMode()") + """
probe("call", f.setFloat64, [vr["coil_angle"]], [0.3])
assert f.getFloat64([vr["coil_angle"]])[0] != 0.3
""", ERROR, ("coil_angle", "fixed")),
    Case("fixed_string_after_initialization",
         "fmi3SetString of a fixed parameter (structure) in Continuous-Time Mode",
         _me() + """
probe("call", f.setString, [vr["structure"]], ["monofilament"])
assert f.getString([vr["structure"]])[0] == "hierarchical"
""", ERROR, ("structure", "fixed")),
    Case("fixed_boolean_after_initialization",
         "fmi3SetBoolean of a fixed parameter (rope_coupling) in Continuous-Time Mode",
         _me() + """
probe("call", f.setBoolean, [vr["rope_coupling"]], [True])
assert f.getBoolean([vr["rope_coupling"]])[0] is False
""", ERROR, ("rope_coupling", "fixed")),
    Case("fixed_int32_after_initialization",
         "fmi3SetInt32 of a fixed parameter (n_bundles = 4) in Continuous-Time Mode",
         _me() + """
probe("call", f.setInt32, [vr["n_bundles"]], [4])
assert f.getInt32([vr["n_bundles"]])[0] == 3
""", ERROR, ("n_bundles", "fixed")),
    Case("fixed_int32_same_value_after_initialization",
         "fmi3SetInt32 of a fixed parameter to its current value (n_bundles = 3) in "
         "Continuous-Time Mode",
         _me() + 'probe("call", f.setInt32, [vr["n_bundles"]], [3])\n', ERROR,
         ("n_bundles", "fixed", "cannot be set after initialisation")),
    # ------------------------------------------------------------ unknown / wrong VRs
    Case("unknown_value_reference_get", "fmi3GetFloat64 with value reference 9999",
         _me() + 'probe("call", f.getFloat64, [9999])\n', ERROR, ("KeyError", "9999")),
    Case("unknown_value_reference_set", "fmi3SetFloat64 with value reference 9999",
         _me() + 'probe("call", f.setFloat64, [9999], [1.0])\n', ERROR, ("KeyError", "9999")),
    Case("value_reference_uint32_max", "fmi3GetFloat64 with value reference 2**32 - 1",
         _me() + 'probe("call", f.getFloat64, [2**32 - 1])\n', ERROR, ("KeyError",)),
    Case("value_reference_of_other_type", "fmi3GetFloat64 of an Int32 variable (n_bundles)",
         _me() + 'probe("call", f.getFloat64, [vr["n_bundles"]])\n', ERROR,
         ("not of type Float64",)),
    # --------------------------------------------------- array sizes (nValues != nvr)
    Case("get_float64_more_values_than_references",
         "fmi3GetFloat64 with nValueReferences = 1, nValues = 3",
         _me() + 'probe("call", f.getFloat64, [vr["length"]], 3)\n', ERROR,
         ("expected 3 values, got 1",)),
    Case("get_float64_fewer_values_than_references",
         "fmi3GetFloat64 with nValueReferences = 2, nValues = 1",
         _me() + 'probe("call", f.getFloat64, [vr["length"], vr["T"]], 1)\n', ERROR,
         ("fmi3GetFloat64: nValues = 1 but the 2 value references need 2",)),
    Case("set_float64_more_values_than_references",
         "fmi3SetFloat64 with nValueReferences = 1, nValues = 2",
         _me() + 'probe("call", f.setFloat64, [vr["P_heat"]], [1.0, 2.0])\n', ERROR,
         ("fmi3SetFloat64: nValues = 2 but the 1 value reference needs 1",)),
    Case("set_float64_fewer_values_than_references",
         "fmi3SetFloat64 with nValueReferences = 2, nValues = 1",
         # status as prescribed; note: P_heat is applied before F_load fails (allowed: after
         # fmi3Error the values are undefined)
         _me() + 'probe("call", f.setFloat64, [vr["P_heat"], vr["F_load"]], [1.5])\n', ERROR,
         ("IndexError",)),
    Case("get_int32_more_values_than_references",
         "fmi3GetInt32 with nValueReferences = 1, nValues = 2",
         # status as prescribed, message unhelpful ("SystemError: bad argument to internal
         # function": PyLong_AsLong(NULL) after PyList_GetItem out of range)
         _me() + 'probe("call", f.getInt32, [vr["n_bundles"]], 2)\n', ERROR, ("getInt32",)),
    Case("get_boolean_more_values_than_references",
         "fmi3GetBoolean with nValueReferences = 1, nValues = 2",
         _me() + 'probe("call", f.getBoolean, [vr["rope_coupling"]], 2)\n', ERROR,
         ("fmi3GetBoolean: nValues = 2 but the 1 value reference needs 1",)),
    Case("get_string_more_values_than_references",
         "fmi3GetString with nValueReferences = 1, nValues = 2",
         _me() + 'probe("call", f.getString, [vr["structure"]], 2)\n', ERROR,
         ("fmi3GetString: nValues = 2 but the 1 value reference needs 1",)),
    Case("set_string_fewer_values_than_references",
         "fmi3SetString with nValueReferences = 2, nValues = 1 (fmpy setString([a, b], [x]))",
         _me("") + 'probe("call", f.setString, [vr["structure"], vr["bending"]], '
         '["hierarchical"])\n', ERROR,
         ("fmi3SetString: nValues = 1 but the 2 value references need 2",)),
    Case("set_string_more_values_than_references",
         "fmi3SetString with nValueReferences = 1, nValues = 2",
         # status as prescribed; message misleading ("no attribute 'set_string'": the
         # IndexError of PyList_SetItem is pending when the method is looked up)
         _me("") + """
arr = (ctypes.c_char_p * 2)(b"hierarchical", b"solid")
vrs = (ctypes.c_uint32 * 1)(vr["structure"])
probe("call", f.fmi3SetString, f.component, vrs, 1, arr, 2)
""", ERROR, ("setString",)),
    Case("get_states_wrong_size", "fmi3GetContinuousStates with nContinuousStates = 2 (FMU: 1)",
         _me() + 'probe("call", f.getContinuousStates, states(0.0, 0.0), 2)\n', ERROR,
         ("expected 2 values, got 1",)),
    Case("get_derivatives_wrong_size",
         "fmi3GetContinuousStateDerivatives with nContinuousStates = 2 (FMU: 1)",
         _me() + 'probe("call", f.getContinuousStateDerivatives, states(0.0, 0.0), 2)\n',
         ERROR, ("expected 2 values, got 1",)),
    Case("set_states_zero_size", "fmi3SetContinuousStates with nContinuousStates = 0 (FMU: 1)",
         _me() + 'probe("call", f.setContinuousStates, states(300.0), 0)\n', ERROR,
         ("IndexError",)),
    Case("set_states_wrong_size", "fmi3SetContinuousStates with nContinuousStates = 2 (FMU: 1)",
         _me() + 'probe("call", f.setContinuousStates, states(300.0, 301.0), 2)\n', ERROR,
         ("fmi3SetContinuousStates: nContinuousStates = 2 but the FMU has 1 continuous state",)),
    Case("get_states_zero_size", "fmi3GetContinuousStates with nContinuousStates = 0 (FMU: 1)",
         _me() + 'probe("call", f.getContinuousStates, states(0.0), 0)\n', ERROR,
         ("fmi3GetContinuousStates: nContinuousStates = 0 but the FMU has 1 continuous state",)),
    Case("get_nominals_wrong_size",
         "fmi3GetNominalsOfContinuousStates with nContinuousStates = 2 (FMU: 1)",
         _me() + 'probe("call", f.getNominalsOfContinuousStates, states(0.0, 0.0), 2)\n',
         ERROR, ("fmi3GetNominalsOfContinuousStates: nContinuousStates = 2 but the FMU has 1 "
                 "continuous state",)),
    # ----------------------------------------------- illegal arguments (no state change)
    *[Case(f"do_step_{label}", f"fmi3DoStep({cp}, {h}) at time 0 (Step Mode)",
           _cs() + f"""
before = f.getFloat64([vr["time"], vr["T"]])
probe("call", raw_do_step, f, {cp}, {h})
assert f.getFloat64([vr["time"], vr["T"]]) == before, (before, f.getFloat64([vr["time"]]))
""", ERROR, ("fmi3DoStep", *words), kind="cs")
      for label, cp, h, words in [
          ("zero_step", "0.0", "0.0", ("communicationStepSize = 0 must be finite and > 0",)),
          ("negative_step", "0.0", "-1.0", ("communicationStepSize = -1 must be",)),
          ("infinite_step", "0.0", "math.inf", ("communicationStepSize = inf must be",)),
          ("nan_step", "0.0", "math.nan", ("communicationStepSize = nan must be",)),
          ("nan_communication_point", "math.nan", "1.0",
           ("currentCommunicationPoint = nan is not finite",)),
          ("communication_point_not_the_fmu_time", "5.0", "1.0",
           ("currentCommunicationPoint = 5.0 s differs from the FMU's time 0.0 s",)),
      ]],
    Case("do_step_past_stop_time", "fmi3DoStep(0, 1e300) with stopTime = 10 s",
         _cs("f.enterInitializationMode(stopTime=10.0); f.exitInitializationMode()") + """
before = f.getFloat64([vr["time"], vr["T"]])
probe("call", raw_do_step, f, 0.0, 1e300)
assert f.getFloat64([vr["time"], vr["T"]]) == before
f.doStep(0.0, 10.0)   # up to the stop time is fine
assert f.getFloat64([vr["time"]]) == [10.0]
""", ERROR, ("fmi3DoStep", "1.0000000000000001e+300 is after stopTime = 10"), kind="cs"),
    Case("do_step_to_overflowing_time", "fmi3DoStep(1e308, 1e308) (the end time overflows)",
         _cs("f.enterInitializationMode(startTime=1e308); f.exitInitializationMode()") + """
before = f.getFloat64([vr["time"], vr["T"]])
probe("call", raw_do_step, f, 1e308, 1e308)
assert f.getFloat64([vr["time"], vr["T"]]) == before == [1e308, 298.15]
""", ERROR, ("fmi3DoStep", "is not a finite time after currentCommunicationPoint"),
         kind="cs"),
    *[Case(f"set_time_{label}", f"fmi3SetTime({value}) in Continuous-Time Mode",
           _me() + f"""
f.setTime(2.0)
probe("call", f.setTime, {value})
assert f.getFloat64([vr["time"]]) == [2.0]
""", ERROR, (f"fmi3SetTime: time = {label} is not finite",))
      for label, value in [("nan", "math.nan"), ("inf", "math.inf"), ("-inf", "-math.inf")]],
    Case("set_independent_variable_time", "fmi3SetFloat64 of the independent variable time",
         _me() + """
f.setTime(2.0)
probe("call", f.setFloat64, [vr["time"]], [5.0])
assert f.getFloat64([vr["time"]]) == [2.0]
""", ERROR, ("time is the independent variable", "5.0")),
    *[Case(f"enter_initialization_{label}", f"fmi3EnterInitializationMode({args})",
           _me("") + f"""
probe("call", f.enterInitializationMode, {args})
start(f)   # still Instantiated: a correct initialisation follows
assert f.getFloat64([vr["time"]]) == [0.0]
""", ERROR, ("fmi3EnterInitializationMode", *words))
      for label, args, words in [
          ("nan_start_time", "None, math.nan", ("startTime = nan is not finite",)),
          ("inf_start_time", "None, math.inf", ("startTime = inf is not finite",)),
          ("nan_tolerance", "math.nan, 0.0", ("tolerance = nan must be finite and > 0",)),
          ("negative_tolerance", "-1e-6, 0.0", ("tolerance = -9.9999999999999995e-07",)),
          ("stop_before_start", "None, 5.0, 1.0", ("stopTime = 1 is before startTime = 5",)),
      ]],
    # ------------------------------------------------------------------------ FMU states
    Case("set_state_of_the_other_variant",
         "fmi3SetFMUState with a state of the isometric FMU (another binary)",
         _me() + """
md2, g, vr2 = open_fmu(FMU.replace("TCPMuscle.fmu", "TCPMuscleIsometric.fmu"), "me", "g")
start(g)
other = g.getFMUState()
before = f.getFloat64([vr["time"], vr["T"], vr["length"]])
probe("call", f.setFMUState, other)
assert f.getFloat64([vr["time"], vr["T"], vr["length"]]) == before
""", ERROR, ("fmi3SetFMUState", "is not a live FMU state of this FMU")),
    Case("deserialize_state_of_the_other_variant",
         "fmi3DeserializeFMUState with a buffer serialized by the isometric FMU",
         _me() + """
md2, g, vr2 = open_fmu(FMU.replace("TCPMuscle.fmu", "TCPMuscleIsometric.fmu"), "me", "g")
start(g)
buf = g.serializeFMUState(g.getFMUState())
before = f.getFloat64([vr["time"], vr["T"], vr["length"]])
probe("call", f.deserializeFMUState, buf)
assert f.getFloat64([vr["time"], vr["T"], vr["length"]]) == before
""", ERROR, ("DeSerializeFMUstate", "belongs to another FMU", "isometric")),
    Case("deserialize_garbage", "fmi3DeserializeFMUState with 16 bytes that are no state",
         _me() + 'probe("call", f.deserializeFMUState, bytes(range(16)))\n', ERROR,
         ("fmi3DeserializeFMUState: the 16 bytes are not an FMU state serialized by this "
          "binary",)),
    Case("deserialize_header_bytes_that_are_no_state",
         "fmi3DeserializeFMUState with the binary's header but a body that is no state",
         _me() + """
buf = f.serializeFMUState(f.getFMUState())
probe("call", f.deserializeFMUState, bytes(buf[:8]) + b"not json")
""", ERROR, ("not a serialized tcp-muscle FMU state",)),
    Case("set_state_restores_the_mode",
         "fmi3SetFMUState in Terminated with a state taken in Step Mode (the mode comes back)",
         _cs() + """
f.setFloat64([vr["P_heat"]], [2.0])
f.doStep(0.0, 1.0)
st = f.getFMUState()
T1 = f.getFloat64([vr["T"]])[0]
f.doStep(1.0, 1.0)
f.terminate()
probe("call", f.setFMUState, st)
assert f.getFloat64([vr["time"], vr["T"]]) == [1.0, T1]
f.doStep(1.0, 1.0)   # Step Mode again
buf = f.serializeFMUState(st)   # and through a serialized state
f.terminate()
f.setFMUState(f.deserializeFMUState(buf))
f.doStep(1.0, 1.0)
""", OK, kind="cs"),
    Case("free_state_passed_by_value",
         "fmi3FreeFMUState given the state instead of its address (an importer's type slip)",
         _me() + """
from fmpy.fmi3 import fmi3FMUState
st = f.getFMUState()
stale = fmi3FMUState(st.value)
probe("call", f.fmi3FreeFMUState, f.component, ctypes.cast(st, ctypes.POINTER(fmi3FMUState)))
assert logged("fmi3FreeFMUState: FMUState is an FMU state, not the address of one")
assert status(f.setFMUState, stale) == 3   # freed
""", OK),
    Case("set_state_foreign_pointer", "fmi3SetFMUState with a pointer that is no state (0x3039)",
         _me() + """
from fmpy.fmi3 import fmi3FMUState
before = f.getFloat64([vr["T"]])
probe("call", f.setFMUState, fmi3FMUState(12345))
assert f.getFloat64([vr["T"]]) == before
""", ERROR, ("fmi3SetFMUState: FMUState 0x3039 is not a live FMU state",)),
    Case("set_freed_state", "fmi3SetFMUState with a state freed before (stale pointer)",
         _me() + """
from fmpy.fmi3 import fmi3FMUState
st = f.getFMUState()
stale = fmi3FMUState(st.value)
f.freeFMUState(st)
probe("call", f.setFMUState, stale)
""", ERROR, ("fmi3SetFMUState", "is not a live FMU state")),
    Case("get_state_overwrites_given_state",
         "fmi3GetFMUState with a non-NULL *FMUState (FMI 3.0: that state is overwritten)",
         _me() + """
st = f.getFMUState()
ptr = st.value
f.setTime(1.0); f.setContinuousStates(states(310.0), 1)
probe("call", f.fmi3GetFMUState, f.component, ctypes.byref(st))
assert st.value == ptr, (st.value, ptr)          # no new state allocated
f.setTime(2.0); f.setContinuousStates(states(320.0), 1)
f.setFMUState(st)
assert f.getFloat64([vr["time"], vr["T"]]) == [1.0, 310.0]   # the overwritten content
""", OK),
    Case("free_state_sets_null", "fmi3FreeFMUState sets *FMUState to NULL",
         _me() + """
st = f.getFMUState()
probe("call", f.fmi3FreeFMUState, f.component, ctypes.byref(st))
assert st.value is None, st.value
f.freeFMUState(st)   # *FMUState == NULL: ignored (fmi3OK)
""", OK),
    # ---------------------------------------------------------------------- derivatives
    Case("directional_derivative_by_a_parameter",
         "fmi3GetDirectionalDerivative of length by a parameter (coil_length; not a known)",
         _me() + 'probe("call", f.getDirectionalDerivative, [vr["length"]], '
         '[vr["coil_length"]], [1.0])\n', ERROR,
         ("fmi3GetDirectionalDerivative", "(coil_length) is not one of", "F_load")),
    Case("directional_derivative_wrong_seed_size",
         "fmi3GetDirectionalDerivative with 2 knowns and nSeed = 1",
         _me() + """
from fmpy.fmi3 import fmi3Float64, fmi3ValueReference
u = (fmi3ValueReference * 1)(vr["length"]); k = (fmi3ValueReference * 2)(vr["T"], vr["F_load"])
seed = (fmi3Float64 * 1)(1.0); out = (fmi3Float64 * 1)()
probe("call", f.fmi3GetDirectionalDerivative, f.component, u, 1, k, 2, seed, 1, out, 1)
""", ERROR, ("fmi3GetDirectionalDerivative: nSeed = 1, nSensitivity = 1 but 1 unknowns and "
             "2 knowns (scalars) need nSeed = 2, nSensitivity = 1",)),
    Case("directional_derivative_instantiated",
         "fmi3GetDirectionalDerivative in Instantiated state",
         _me("") + 'probe("call", f.getDirectionalDerivative, [vr["length"]], [vr["T"]], '
         '[1.0])\n', ERROR, ("fmi3GetDirectionalDerivative", "not allowed in state Instantiated")),
    # --------------------------------------------------------------------- free(NULL)
    Case("free_null_instance", "fmi3FreeInstance(NULL) (the standard: the call is ignored)",
         _me("") + 'probe("call", f.fmi3FreeInstance, None)\n'
         'assert f.getFloat64([vr["T"]])[0] == 298.15\n', OK),
]


#: the FMI layer's words for the cases whose message differs (case id -> words)
LAYER_WORDS: dict[str, tuple[str, ...]] = {
    "do_step_on_model_exchange": ("fmi3DoStep", "not allowed in state ContinuousTimeMode"),
    "set_states_on_co_simulation": ("fmi3SetContinuousStates", "not allowed in state StepMode"),
    "set_state_output_variable_continuous_time": (
        "fmi3SetFloat64", "T (continuous state, initial exact) cannot be set after "
        "initialisation"),
    "fixed_int32_same_value_after_initialization": (
        "n_bundles", "fixed", "before the end of initialization only"),
    "unknown_value_reference_get": ("fmi3GetFloat64", "value reference 9999 does not exist"),
    "unknown_value_reference_set": ("fmi3SetFloat64", "value reference 9999 does not exist"),
    "value_reference_uint32_max": ("value reference 4294967295 does not exist",),
    "value_reference_of_other_type": ("(n_bundles) is a Int32 variable, not Float64",),
    "get_float64_more_values_than_references": (
        "fmi3GetFloat64: nValues = 3 does not match nValueReferences = 1",),
    "get_float64_fewer_values_than_references": (
        "fmi3GetFloat64: nValues = 1 does not match nValueReferences = 2",),
    "set_float64_more_values_than_references": (
        "fmi3SetFloat64: nValues = 2 does not match nValueReferences = 1",),
    "set_float64_fewer_values_than_references": (
        "fmi3SetFloat64: nValues = 1 does not match nValueReferences = 2",),
    "get_int32_more_values_than_references": (
        "fmi3GetInt32: nValues = 2 does not match nValueReferences = 1",),
    "get_boolean_more_values_than_references": (
        "fmi3GetBoolean: nValues = 2 does not match nValueReferences = 1",),
    "get_string_more_values_than_references": (
        "fmi3GetString: nValues = 2 does not match nValueReferences = 1",),
    "set_string_fewer_values_than_references": (
        "fmi3SetString: nValues = 1 does not match nValueReferences = 2",),
    "set_string_more_values_than_references": (
        "fmi3SetString: nValues = 2 does not match nValueReferences = 1",),
    "get_states_wrong_size": ("fmi3GetContinuousStates: nContinuousStates = 2, the FMU has 1",),
    "get_derivatives_wrong_size": (
        "fmi3GetContinuousStateDerivatives: nContinuousStates = 2, the FMU has 1",),
    "set_states_zero_size": ("fmi3SetContinuousStates: nContinuousStates = 0, the FMU has 1",),
    "set_states_wrong_size": ("fmi3SetContinuousStates: nContinuousStates = 2, the FMU has 1",),
    "get_states_zero_size": ("fmi3GetContinuousStates: nContinuousStates = 0, the FMU has 1",),
    "get_nominals_wrong_size": (
        "fmi3GetNominalsOfContinuousStates: nContinuousStates = 2, the FMU has 1",),
    "do_step_zero_step": ("fmi3DoStep", "communicationStepSize = 0 is not a positive finite"),
    "do_step_negative_step": ("fmi3DoStep", "communicationStepSize = -1 is not a positive"),
    "do_step_infinite_step": ("fmi3DoStep", "communicationStepSize = inf is not a positive"),
    "do_step_nan_step": ("fmi3DoStep", "communicationStepSize = nan is not a positive"),
    "do_step_communication_point_not_the_fmu_time": (
        "fmi3DoStep", "currentCommunicationPoint = 5 differs from the FMU's time 0"),
    "do_step_past_stop_time": ("fmi3DoStep", "by 1e+300 ends after stopTime = 10"),
    "do_step_to_overflowing_time": (
        "fmi3DoStep", "communicationStepSize = 1e+308 is not a positive finite step from time "
        "1e+308"),
    "set_independent_variable_time": ("fmi3SetFloat64", "time", "is not settable"),
    "enter_initialization_nan_tolerance": (
        "fmi3EnterInitializationMode", "tolerance = nan is not a positive finite number"),
    "enter_initialization_negative_tolerance": (
        "fmi3EnterInitializationMode", "tolerance = -1e-06 is not a positive finite number"),
    "set_state_of_the_other_variant": ("fmi3SetFMUState", "is not a state of this instance"),
    "deserialize_state_of_the_other_variant": (
        "fmi3DeserializeFMUState", "not a serialized state of this FMU"),
    "deserialize_garbage": (
        "fmi3DeserializeFMUState: size = 16, a serialized state of this FMU has",),
    "deserialize_header_bytes_that_are_no_state": (
        "fmi3DeserializeFMUState: size = 16, a serialized state of this FMU has",),
    "set_state_foreign_pointer": (
        "fmi3SetFMUState: FMUState 0x3039 is not a state of this instance",),
    "set_freed_state": ("fmi3SetFMUState", "is not a state of this instance"),
    "directional_derivative_by_a_parameter": (
        "fmi3GetDirectionalDerivative", "known coil_length is not an input or a continuous "
        "state"),
    "directional_derivative_wrong_seed_size": ("fmi3GetDirectionalDerivative: nSeed = 1, "
                                               "expected 2",),
}
#: cases the FMI layer answers differently and still by the standard (case id -> its case):
#: given a state where the address of one is expected, it looks the bytes up in its list of
#: states and refuses them
LAYER_CASES: dict[str, Case] = {
    "free_state_passed_by_value": Case(
        "free_state_passed_by_value",
        "fmi3FreeFMUState given the state instead of its address (an importer's type slip)",
        _me() + """
from fmpy.fmi3 import fmi3FMUState
st = f.getFMUState()
probe("call", f.fmi3FreeFMUState, f.component, ctypes.cast(st, ctypes.POINTER(fmi3FMUState)))
f.setFMUState(st)     # not freed: still a state of this instance
f.freeFMUState(st)
""", ERROR, ("fmi3FreeFMUState", "is not a state of this instance")),
}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_misuse(fmu, case):
    case = LAYER_CASES.get(case.id) or replace(case, words=LAYER_WORDS.get(case.id, case.words))
    child = run_forked(fmu, case.body + f"healthy(FMU, {case.kind!r})\n")
    if child.crashed:
        observed = child.crash_name()
    else:
        assert child.returncode == 0, f"harness/assertion failure in the child:\n{child.report()}"
        observed = STATUS[child.result("call")["status"]]
    if case.known is not None and observed == case.known.observed:
        pytest.xfail(f"DEFECT {case.call}: observed {observed}, prescribed {case.prescribed} "
                     f"({case.known.why})")
    assert not child.crashed, f"{case.call}: the host crashed ({observed}):\n{child.report()}"
    assert observed == case.prescribed, (
        f"{case.call}: observed {observed}, prescribed {case.prescribed}\n{child.report()}")
    if case.prescribed == ERROR and not case.logs:
        assert not case.words and not child.result("call")["log"], child.result("call")["log"]
    elif case.prescribed == ERROR:
        msgs = [m for s, m in child.result("call")["log"] if s >= 3]
        assert msgs, f"{case.call}: fmi3Error without a log message"
        assert any(all(w in m for w in case.words) for m in msgs), (case.words, msgs)
    assert child.healthy, f"no healthy instance after the misuse:\n{child.report()}"
    assert case.known is None, (f"{case.call}: the recorded defect ({case.known}) no longer "
                                "reproduces; move the case to the conforming ones")


# ------------------------------------------------------------------ reset, terminate, free

_RUN = """
OUT = [vr[n] for n in ("T", "length", "contraction", "stiffness", "end_torque", "heat_loss")]
def full_run(f, kind):
    # 120 s: 3 W for 60 s, then 0 W for 60 s, 1 s steps (CS: fmi3DoStep; ME: explicit Euler
    # at 0.1 s on fmi3GetContinuousStateDerivatives); the outputs after every second
    rows = []
    x = states(0.0); dx = states(0.0)
    for k in range(120):
        f.setFloat64([vr["P_heat"]], [3.0 if k < 60 else 0.0])
        if kind == "cs":
            f.doStep(float(k), 1.0)
        else:
            for j in range(10):
                f.getContinuousStates(x, 1); f.getContinuousStateDerivatives(dx, 1)
                f.setTime(k + 0.1 * (j + 1))
                f.setContinuousStates(states(x[0] + 0.1 * dx[0]), 1)
        rows.append(f.getFloat64(OUT))
    return rows
"""


@pytest.mark.parametrize("kind", ["me", "cs"])
def test_reset_then_full_run_equals_fresh_instance(core_fmu, kind):
    """fmi3Reset returns the instance to Instantiated with default values: a full run after the
    reset is bitwise the run of a fresh instance, also after an error and a changed parameter."""
    child = run_forked(core_fmu, dedent(f"""
        kind = {kind!r}
        md, fresh, vr = open_fmu(FMU, kind, "fresh")
    """) + _RUN + dedent("""
        start(fresh, kind)
        want = full_run(fresh, kind)
        fresh.terminate(); fresh.freeInstance()

        md, f, vr = open_fmu(FMU, kind, "reused")
        f.setFloat64([vr["h_conv"]], [30.0])             # non-default parameter
        start(f, kind)
        first = full_run(f, kind)
        f.setFloat64([vr["F_load"]], [50.0])             # an error: load it cannot carry
        st = status(f.getFloat64, [vr["length"]]) if kind == "me" else \\
            status(f.doStep, 120.0, 1.0)
        assert st == 3 and logged("cannot carry", min_status=3), (st, LOG)
        probe("reset", f.reset)
        assert f.getFloat64([vr["h_conv"], vr["F_load"], vr["T"]]) == [25.0, 0.981, 298.15]
        start(f, kind)
        again = full_run(f, kind)
        assert again == want, "run after fmi3Reset differs from a fresh instance"
        assert first != want                             # h_conv = 30 did change the run
        probe("reset2", f.reset)
        f.setFloat64([vr["h_conv"]], [30.0])
        start(f, kind)
        assert full_run(f, kind) == first
        f.terminate(); f.freeInstance()
        healthy(FMU, kind)
    """))
    assert child.returncode == 0, child.report()
    assert child.result("reset")["status"] == 0 and child.result("reset2")["status"] == 0
    assert child.healthy


def test_terminate_then_free(core_fmu):
    """fmi3Terminate -> Terminated: getters still answer (allowed there), fmi3FreeInstance
    releases the instance, and the process goes on with new instances."""
    child = run_forked(core_fmu, """
        import gc
        md, f, vr = open_fmu(FMU, "cs")
        start(f, "cs")
        f.setFloat64([vr["P_heat"]], [3.0]); f.doStep(0.0, 10.0)
        before = f.getFloat64([vr["T"], vr["length"]])
        probe("terminate", f.terminate)
        assert f.getFloat64([vr["T"], vr["length"]]) == before
        probe("free", f.freeInstance)
        gc.collect()
        n = sum(1 for o in gc.get_objects() if type(o).__name__ == "Instance"
                and type(o).__module__.startswith("tcp_muscle_core_"))
        emit(label="instances", alive=n)
        healthy(FMU, "cs")
    """)
    assert child.returncode == 0, child.report()
    assert child.result("terminate")["status"] == 0 and child.result("free")["status"] == 0
    assert child.result("instances")["alive"] == 0, \
        "the Python core's instance survived fmi3FreeInstance"
    assert child.healthy


def test_free_then_instantiate_again(core_fmu):
    """Instantiate, run, free, five times in one process: every run is bitwise the first."""
    child = run_forked(core_fmu, 'md, f, vr = open_fmu(FMU, "me", "vrs"); f.freeInstance()\n'
                      + _RUN + dedent("""
        runs = []
        for i in range(5):
            md, f, vr = open_fmu(FMU, "me", f"again{i}")
            start(f)
            runs.append(full_run(f, "me"))
            f.terminate(); f.freeInstance()
        assert all(r == runs[0] for r in runs), "a re-instantiated FMU ran differently"
        healthy(FMU)
    """))
    assert child.returncode == 0, child.report()
    assert child.healthy


def test_double_free_is_unreachable_through_fmuplant(fmu):
    """A second fmi3FreeInstance on a freed pointer is undefined behaviour, so it is not called
    here. Instead: FMUPlant (our host code) frees its instance exactly once however often it is
    closed (close twice, context exit, __del__), and refuses use after close. (fmpy's own
    ``freeInstance`` has no guard: a second call would pass the stale pointer again.)"""
    child = run_forked(fmu, """
        import gc
        import fmpy.fmi3
        from tcp_muscle.runtime.plant import FMUPlant, PlantClosedError
        calls = []
        orig = fmpy.fmi3._FMU3.freeInstance      # fmi3FreeInstance(component) + dlclose
        def counting(self):
            calls.append(self.component)
            return orig(self)
        fmpy.fmi3._FMU3.freeInstance = counting
        for iface in ("ModelExchange", "CoSimulation"):
            calls.clear()
            with FMUPlant(FMU, interface=iface) as plant:
                plant.set_inputs(P_heat=1.0); plant.step(1.0)
                plant.close()
                plant.close()
            del plant; gc.collect()
            assert len(calls) == 1, (iface, calls)
            plant = FMUPlant(FMU, interface=iface)
            plant.close()
            try:
                plant.measure()
            except PlantClosedError:
                pass
            else:
                raise AssertionError("measure after close")
            del plant; gc.collect()
            assert len(calls) == 2, (iface, calls)
        emit(label="ok")
        healthy(FMU)
    """)
    assert child.returncode == 0, child.report()
    assert child.healthy


# ============================================================================ long runs

P_ON, HALF = 3.0, 60          # 3 W for 60 s, then 0 W for 60 s
LOAD, T_AMB = 0.981, 298.15   # 100 g
RTOL = 1e-8                   # FMUPlant's CVode relative tolerance (abs: RTOL x nominal 300 K)
#: Allowed drift of each cycle's min/max contraction from the first periodic cycle (the
#: integrator tolerance expressed in contraction: RTOL x 300 K x dc/dT (1.8e-3 /K) = 5.5e-9).
DRIFT_TOL = 1e-8
#: Allowed deviation of the FMU run from the library run (scipy DOP853, rtol 1e-11) at the
#: sample times; CVode's global error at RTOL = 1e-8 over a 60 s segment.
T_TOL, C_TOL = 2e-4, 5e-7     # K, 1
#: Allowed RSS growth of the FMU process after warm-up (the first 600 simulated seconds).
RSS_TOL_KB = 4096

_LONG = """
import time
import numpy as np
from tcp_muscle.runtime.plant import FMUPlant
stop, half, p_on, rtol, out = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), \\
    float(sys.argv[5]), sys.argv[6]
T = np.full(stop + 1, np.nan); c = np.full(stop + 1, np.nan)   # pages touched now
rss = []
t0 = time.perf_counter()
with FMUPlant(FMU, start={"F_load": 0.981, "T_amb": 298.15}, outputs=("contraction", "T"),
              rtol=rtol) as plant:
    m = plant.measure(); T[0] = m["T"]; c[0] = m["contraction"]
    for k in range(stop):
        if k % half == 0:
            plant.set_inputs(P_heat=p_on if (k // half) % 2 == 0 else 0.0)
        m = plant.step(1.0)
        T[k + 1] = m["T"]; c[k + 1] = m["contraction"]
        if (k + 1) % 600 == 0:
            rss.append(rss_kb())
wall = time.perf_counter() - t0
np.save(out, np.vstack([T, c]))
emit(label="long", wall=wall, rss=rss)
healthy(FMU)
"""


@lru_cache(maxsize=2)
def library_run(stop: int) -> tuple[np.ndarray, np.ndarray]:
    """The library model on the same schedule: solve_ivp of thermal_rhs per constant-power
    segment, coil_equilibrium (warm-started) at every second."""
    p = presets.paper_3x3()
    T = np.empty(stop + 1)
    T[0] = T_AMB
    for s in range(stop // HALF):
        P = P_ON if s % 2 == 0 else 0.0
        te = np.arange(s * HALF, (s + 1) * HALF + 1, dtype=float)
        sol = solve_ivp(lambda t, y, P=P: [thermal.thermal_rhs(p, y[0], P, T_AMB)],
                        (te[0], te[-1]), [T[s * HALF]], t_eval=te, method="DOP853",
                        rtol=1e-11, atol=1e-9)
        assert sol.success, sol.message
        T[s * HALF:(s + 1) * HALF + 1] = sol.y[0]
    c = np.empty(stop + 1)
    g = None
    for k in range(stop + 1):
        g = coil_equilibrium(p, T[k], LOAD, guess=g)
        c[k] = g.contraction
    return T, c


def _closed_form(stop: int) -> np.ndarray:
    p = presets.paper_3x3()
    tau = thermal.time_constant(p)
    T = np.empty(stop + 1)
    T[0] = T_AMB
    for k in range(stop):
        Tinf = thermal.steady_temperature(p, P_ON if (k // HALF) % 2 == 0 else 0.0, T_AMB)
        T[k + 1] = Tinf + (T[k] - Tinf) * math.exp(-1.0 / tau)
    return T


def _long_run(fmu: Path, tmp_path: Path, hours: int) -> dict:
    stop = hours * 3600
    out = tmp_path / f"long_{hours}h.npy"
    t0 = time.perf_counter()
    child = run_child(fmu, _LONG, str(stop), str(HALF), str(P_ON), str(RTOL), str(out))
    wall_child = time.perf_counter() - t0
    assert child.returncode == 0, child.report()
    assert child.healthy
    T_fmu, c_fmu = np.load(out)
    T_lib, c_lib = library_run(stop)
    # the reference itself is accurate: the thermal ODE is linear with a closed form
    assert np.max(np.abs(T_lib - _closed_form(stop))) < 1e-7
    assert np.all(np.isfinite(T_fmu)) and np.all(np.isfinite(c_fmu))
    cyc = 2 * HALF
    ncyc = stop // cyc
    mx = np.array([c_fmu[k * cyc:(k + 1) * cyc + 1].max() for k in range(ncyc)])
    mn = np.array([c_fmu[k * cyc:(k + 1) * cyc + 1].min() for k in range(ncyc)])
    # cycle 0 starts at T_amb exactly, cycle 1 still remembers it (exp(-120 s / 12 s) = 5e-5):
    # the periodic regime is compared from cycle 2 on
    rss = child.result("long")["rss"]
    nums = dict(
        hours=hours, cycles=int(ncyc),
        max_drift=float(np.max(np.abs(mx[2:] - mx[2]))),
        min_drift=float(np.max(np.abs(mn[2:] - mn[2]))),
        cycle_max=float(mx[2]), cycle_min=float(mn[2]),
        dev_T=float(np.max(np.abs(T_fmu - T_lib))), dev_c=float(np.max(np.abs(c_fmu - c_lib))),
        rss_start_kb=rss[0], rss_growth_kb=max(rss) - rss[0],
        wall_fmu=child.result("long")["wall"], wall_child=wall_child,
    )
    print("long run:", json.dumps(nums))
    assert nums["max_drift"] <= DRIFT_TOL and nums["min_drift"] <= DRIFT_TOL, nums
    assert nums["cycle_max"] - nums["cycle_min"] > 0.1, nums      # it does actuate
    assert nums["dev_T"] <= T_TOL and nums["dev_c"] <= C_TOL, nums
    assert nums["rss_growth_kb"] <= RSS_TOL_KB, nums
    return nums


def test_long_run_1h(core_fmu, tmp_path):
    """1 h of cyclic actuation (30 cycles) through the FMU (FMUPlant, CVode, 1 s samples)."""
    _long_run(core_fmu, tmp_path, 1)


@pytest.mark.long
def test_long_run_24h(core_fmu, tmp_path):
    """24 h of cyclic actuation (720 cycles): a soak, in the long set of .ci/run (the 1 h run
    above checks the same in the README's test command)."""
    _long_run(core_fmu, tmp_path, 24)


# ============================================================================ many instances

#: RSS growth bounds [kB], measured from the end of the first instance's warm-up
SEQ_RSS_TOL_KB = 5 * 1024        # 50 sequential instantiate/run/free
CONC_RSS_TOL_KB = 20 * 1024      # plus 3 rounds of 50 instances alive at once, then freed
ROUND_RSS_TOL_KB = 3 * 1024      # round 3 vs round 1 (a per-instance leak would add up here)


@pytest.mark.slow
def test_many_instances(core_fmu):
    """50 instances instantiated, run and freed in one process, sequentially and all alive at
    once (3 rounds): RSS comes back near its level after the first instance, every instance's
    results are bitwise those of a single instance, and no Python core instance outlives its
    free."""
    fmu = core_fmu
    child = run_child(fmu, """
        import gc
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Slave
        md = read_model_description(FMU); d = extract(FMU)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        OUT = [vr[n] for n in ("T", "length", "contraction", "actuation_strain", "stiffness",
                               "recovery_torque", "bending_moment", "end_torque", "heat_loss")]
        def make(i):
            f = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="TCPMuscle",
                          instanceName=f"m{i}")
            f.instantiate(loggingOn=True, logMessage=log_message)
            start(f, "cs")
            return f
        def step(f, k):
            f.setFloat64([vr["P_heat"]], [3.0 if k < 3 else 0.5])
            f.doStep(float(k), 1.0)
            return f.getFloat64(OUT)
        def alive():
            gc.collect()
            # the Python core's per-instance object
            return sum(1 for o in gc.get_objects() if type(o).__name__ == "Instance"
                       and type(o).__module__.startswith("tcp_muscle_core_"))
        f = make(0); ref = [step(f, k) for k in range(5)]; f.terminate(); f.freeInstance()
        del f
        rss = {"first": rss_kb()}
        same = True
        for i in range(50):
            f = make(i); same &= [step(f, k) for k in range(5)] == ref
            f.terminate(); f.freeInstance()
        del f
        rss["sequential"] = rss_kb()
        for rnd in range(3):
            fs = [make(i) for i in range(50)]
            rows = [[] for _ in fs]
            for k in range(5):                  # interleaved: all 50 alive and stepping
                for j, f in enumerate(fs):
                    rows[j].append(step(f, k))
            rss[f"alive{rnd}"] = rss_kb()
            n_alive = alive()
            for f in fs:
                f.terminate(); f.freeInstance()
            del fs, f
            same &= all(r == ref for r in rows)
            rss[f"round{rnd}"] = rss_kb()
            emit(label=f"round{rnd}", alive=n_alive, after=alive())
        emit(label="many", rss=rss, same=same, ref_last=ref[-1])
        healthy(FMU, "cs")
    """)
    assert child.returncode == 0, child.report()
    assert child.healthy
    r = child.result("many")
    rss = r["rss"]
    print("many instances:", json.dumps(r))
    assert r["same"], "an instance's results differ from the single instance's"
    per_instance = 1 if _is_python_core(fmu) else 0    # Python objects of one instance
    for rnd in range(3):
        counts = child.result(f"round{rnd}")
        assert counts["alive"] == 50 * per_instance and counts["after"] == 0, counts
    assert rss["sequential"] - rss["first"] <= SEQ_RSS_TOL_KB, rss
    assert rss["round2"] - rss["first"] <= CONC_RSS_TOL_KB, rss
    assert rss["round2"] - rss["round0"] <= ROUND_RSS_TOL_KB, rss


#: RSS growth bounds [kB] of the endurance runs (a leak of 100 bytes per step or per instance
#: would exceed them: 9e4 steps x 100 B = 8.8 MB, 900 cycles x 10 kB = 8.8 MB)
STEPS_RSS_TOL_KB = 2 * 1024
CYCLES_RSS_TOL_KB = 4 * 1024


@pytest.mark.long
def test_memory_flat_over_1e5_steps_and_1000_instances(core_fmu):
    """1e5 Co-Simulation steps of one instance (heating switched every 100 steps), then 1000
    instantiate / initialize / step / free cycles in one process: the resident set after the
    first tenth of each run is where it stays."""
    child = run_child(core_fmu, """
        md, f, vr = open_fmu(FMU, "cs")
        start(f, "cs")
        rss = {}
        for k in range(100000):
            if k % 100 == 0:
                f.setFloat64([vr["P_heat"]], [2.0 if (k // 100) % 2 == 0 else 0.0])
            f.doStep(0.01 * k, 0.01)
            if k == 9999:
                rss["steps_tenth"] = rss_kb()
        rss["steps_end"] = rss_kb()
        T_end = f.getFloat64([vr["T"]])[0]
        f.terminate(); f.freeInstance()
        from fmpy import extract
        from fmpy.fmi3 import FMU3Slave
        d = extract(FMU)
        for i in range(1000):
            g = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="TCPMuscle",
                          instanceName=f"c{i}")
            g.instantiate(loggingOn=True, logMessage=log_message)
            start(g, "cs")
            g.doStep(0.0, 0.1)
            g.terminate(); g.freeInstance()
            if i == 99:
                rss["cycles_tenth"] = rss_kb()
        rss["cycles_end"] = rss_kb()
        emit(label="memory", rss=rss, T_end=T_end)
        healthy(FMU, "cs")
    """)
    assert child.returncode == 0, child.report()
    assert child.healthy
    r = child.result("memory")
    rss = r["rss"]
    print("memory:", json.dumps(r))
    assert 298.15 < r["T_end"] < 400.0, r      # it did heat, and cool, within the range
    assert rss["steps_end"] - rss["steps_tenth"] <= STEPS_RSS_TOL_KB, rss
    assert rss["cycles_end"] - rss["cycles_tenth"] <= CYCLES_RSS_TOL_KB, rss


@pytest.mark.slow
def test_instances_in_threads_equal_one_alone(core_fmu):
    """Four instances, each with its own heating schedule, stepped at the same time in four
    threads: every one's outputs are bitwise those of the same instance run alone."""
    child = run_forked(core_fmu, """
        import threading
        OUT = None
        def run(i, name):
            global OUT
            md, f, vr = open_fmu(FMU, "cs", name)
            OUT = [vr[n] for n in ("T", "length", "contraction", "stiffness", "heat_loss")]
            start(f, "cs")
            rows = []
            for k in range(150):
                f.setFloat64([vr["P_heat"]], [0.5 * (i + 1) if k < 100 else 0.0])
                f.doStep(0.1 * k, 0.1)
                rows.append(f.getFloat64(OUT))
            f.terminate(); f.freeInstance()
            return rows
        alone = [run(i, f"alone{i}") for i in range(4)]
        together = [None] * 4
        def work(i):
            together[i] = run(i, f"thread{i}")
        ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
        for t in ts: t.start()
        for t in ts: t.join()
        emit(label="threads", same=[a == b for a, b in zip(alone, together)],
             differ=alone[0][-1] != alone[3][-1], done=[b is not None for b in together])
        healthy(FMU, "cs")
    """)
    assert child.returncode == 0, child.report()
    r = child.result("threads")
    assert all(r["done"]), r
    assert r["differ"], r            # the four schedules do give four results
    assert all(r["same"]), r
    assert child.healthy
