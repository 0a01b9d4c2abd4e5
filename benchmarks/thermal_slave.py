"""A trivial one-state thermal FMU: the baseline of the FMU benchmarks and the stand-in plant of
the FMU runtime's tests (one definition for both).

    C dT/dt = P_heat - G (T - T_amb)

with, on request, the linear outputs ``contraction = k (T - T_amb)``,
``length = L0 (1 - contraction) + F_load / spring_rate`` and ``heat_loss = G (T - T_amb)``;
every other variable of its table holds its start value. The Co-Simulation step is the exact
solution for inputs held over the step, so both interfaces integrate the same linear ODE.

The variables (names, causalities, types, start values) and the constants come from
``thermal_slave.json`` in the FMU's resources, written by :func:`build_thermal_fmu`. This file is
also the FMU's slave script: at module level it imports only the standard library and
pythonfmu3.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pythonfmu3 import (
    Boolean,
    CoSimulation,
    Float64,
    Fmi3Causality,
    Fmi3Initial,
    Fmi3SlaveBase,
    Fmi3Variability,
    Int32,
    ModelExchange,
    String,
)

CONFIG_NAME = "thermal_slave.json"
MODEL_IDENTIFIER = "ThermalSlave"
#: the outputs it can compute; any other output is constant
LINEAR_OUTPUTS = ("contraction", "length", "heat_loss")
_TYPES = {"Float64": Float64, "Int32": Int32, "Boolean": Boolean, "String": String}


class ThermalSlave(Fmi3SlaveBase, ModelExchange, CoSimulation):
    """The one-state thermal slave; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        cfg = json.loads((Path(self.resources) / CONFIG_NAME).read_text())
        self.description = cfg["description"]
        self.time = 0.0
        self.v: dict[str, Any] = {}
        self._const = cfg["constants"]
        self._state, self._outputs = cfg["state"], set(cfg["outputs"])
        state_vr = None
        for row in cfg["variables"]:
            name = row["name"]
            if name == "time":
                self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                               variability=Fmi3Variability.continuous))
                continue
            self.v[name] = row["start"] if row["start"] is not None else 0.0
            kw: dict[str, Any] = dict(
                causality=getattr(Fmi3Causality, row["causality"]),
                variability=getattr(Fmi3Variability, row["variability"]),
                getter=(lambda n=name: self.v[n]),
                setter=(lambda x, n=name: self.v.__setitem__(n, x)))
            if row["causality"] == "parameter" or name == self._state:
                kw.update(initial=Fmi3Initial.exact, start=row["start"])
            elif row["causality"] == "input":
                kw["start"] = row["start"]
            if name == cfg["derivative"]:
                kw.update(getter=self._der, setter=None, derivative=state_vr)
            elif name in self._outputs:
                kw.update(getter=getattr(self, "_" + name), setter=None)
            var = _TYPES[row["fmi_type"]](name, **kw)
            self.register_variable(var)
            if name == self._state:
                state_vr = var.value_reference

    def _c(self, key: str) -> float:
        """A constant of the configuration: a number, or the name of a variable holding it."""
        c = self._const[key]
        return float(self.v[c]) if isinstance(c, str) else float(c)

    def _rise(self) -> float:
        return self.v[self._state] - self.v["T_amb"]

    def _der(self) -> float:
        return (self.v["P_heat"] - self._c("G") * self._rise()) / self._c("C")

    def _contraction(self) -> float:
        return self._c("k") * self._rise()

    def _length(self) -> float:
        return (self._c("L0") * (1.0 - self._contraction())
                + self.v["F_load"] / self._c("spring_rate"))

    def _heat_loss(self) -> float:
        return self._c("G") * self._rise()

    def get_continuous_state_derivatives(self) -> list[float]:
        return [float(self._der())]

    def do_step(self, current_time: float, step_size: float) -> bool:
        G, C = self._c("G"), self._c("C")
        T_eq = self.v["T_amb"] + self.v["P_heat"] / G
        self.v[self._state] = T_eq + (self.v[self._state] - T_eq) * math.exp(-step_size * G / C)
        self.time = current_time + step_size
        return True


def build_thermal_fmu(dest: Path, variables: list[dict[str, Any]], constants: dict[str, Any],
                      outputs: tuple[str, ...] = (), state: str = "T",
                      derivative: str = "der(T)", description: str = "one-state thermal FMU",
                      patched_binary: bool = True) -> Path:
    """Build the thermal FMU into the folder ``dest`` and return its path.

    Parameters
    ----------
    variables : list of dict
        Rows with ``name``, ``causality``, ``variability``, ``fmi_type`` and ``start``, in
        value-reference order (as :func:`tcp_muscle.fmu_build.variables.variable_table`); the
        state row comes before its derivative row.
    constants : dict
        ``C`` [J/K] and ``G`` [W/K], and for the linear outputs ``k`` [1/K], ``L0`` [m] and
        ``spring_rate`` [N/m]: each a number, or the name of the variable holding it.
    outputs : tuple of str
        Which of :data:`LINEAR_OUTPUTS` are computed (the others are constant).
    patched_binary : bool
        Install the patched crash-safe binary of :mod:`tcp_muscle.fmu_build.native` (the one
        the tcp-muscle FMU has), instead of pythonfmu3's stock one.
    """
    import subprocess
    import sys

    unknown = sorted(set(outputs) - set(LINEAR_OUTPUTS))
    if unknown:
        raise ValueError(f"outputs {unknown} are unknown; allowed: {list(LINEAR_OUTPUTS)}")
    dest = Path(dest)
    stage = dest / "thermal_stage"
    stage.mkdir(parents=True, exist_ok=True)
    cfg = dict(variables=variables, constants=constants, outputs=list(outputs), state=state,
               derivative=derivative, description=description)
    (stage / CONFIG_NAME).write_text(json.dumps(cfg))
    cmd = [sys.executable, "-m", "pythonfmu3", "build", "-f", __file__, "-d", str(dest),
           "--handle-state", "--serialize-state", str(stage / CONFIG_NAME)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    fmu = dest / f"{MODEL_IDENTIFIER}.fmu"
    if r.returncode != 0 or not fmu.is_file():
        raise RuntimeError(f"pythonfmu3 build of the thermal FMU failed:\n{r.stderr}")
    if patched_binary:
        from tcp_muscle.fmu_build import native

        native.install_binary(fmu, MODEL_IDENTIFIER)
    return fmu
