"""The closed loop as an SSP archive (System Structure and Parameterization 1.0): the muscle FMU
(native backend) and the controller FMU (:mod:`tcp_muscle.controllers.controller_fmu`), their
connections and parameter values, for independent co-simulation masters (ecos, libcosim, ...).

``LOOP.ssp`` holds ``SystemStructure.ssd`` and ``resources/muscle.fmu``,
``resources/controller.fmu``. Connections: ``muscle.length -> controller.length`` and the
command ``controller.P_heat -> muscle.P_heat`` (``V -> V`` for a voltage drive). The
controller's ``contraction_ref`` and the muscle's ``F_load`` and ``T_amb`` are left to the
master (an ecos scenario, a libcosim observer/manipulator, or set between steps): the
start values of the ParameterBindings are the told load and ambient. The SSD is checked against
the SSP 1.0 schema (the schema files shipped with ``pyssp-standard``).

:func:`run_ecos` runs such an archive in ecos (a Jacobi master: every FMU steps, then the
connections are exchanged, so the command reaches the muscle one step after the measurement it
was computed from); :func:`run_jacobi` is the same algorithm in the project's runtime, for
comparison.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
#: the two components' names in the SSD (and ecos's ``name::variable`` identifiers)
MUSCLE, CONTROLLER = "muscle", "controller"


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _connectors(parent: ET.Element, md, names: dict[str, str]) -> None:
    cs = ET.SubElement(parent, _q(SSD, "Connectors"))
    by = {v.name: v for v in md.modelVariables}
    for name, kind in names.items():
        v = by[name]
        c = ET.SubElement(cs, _q(SSD, "Connector"), name=name, kind=kind)
        real = ET.SubElement(c, _q(SSC, "Real"))
        if v.unit:
            real.set("unit", v.unit)


def _binding(parent: ET.Element, name: str, values: dict[str, float]) -> None:
    pb = ET.SubElement(ET.SubElement(parent, _q(SSD, "ParameterBindings")),
                       _q(SSD, "ParameterBinding"))
    pv = ET.SubElement(pb, _q(SSD, "ParameterValues"))
    ps = ET.SubElement(pv, _q(SSV, "ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(ps, _q(SSV, "Parameters"))
    for k, x in values.items():
        p = ET.SubElement(params, _q(SSV, "Parameter"), name=k)
        ET.SubElement(p, _q(SSV, "Real"), value=repr(float(x)))


def system_description(muscle: Path, controller: Path, muscle_values: dict[str, float],
                       controller_values: dict[str, float]) -> bytes:
    """``SystemStructure.ssd`` of the loop (module docstring)."""
    from fmpy import read_model_description

    mm, mc = read_model_description(str(muscle)), read_model_description(str(controller))
    heat = next(n for n in ("P_heat", "V") if any(v.name == n and v.causality == "output"
                                                  for v in mc.modelVariables))
    ET.register_namespace("ssd", SSD)
    ET.register_namespace("ssc", SSC)
    ET.register_namespace("ssv", SSV)
    root = ET.Element(_q(SSD, "SystemStructureDescription"), version="1.0", name="tcp_loop",
                      generationTool="tcp-muscle build-ssp")
    system = ET.SubElement(root, _q(SSD, "System"), name="loop",
                           description="a TCP muscle under its contraction controller")
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    for name, md, src, connectors, values in (
            (MUSCLE, mm, "resources/muscle.fmu",
             {heat: "input", "F_load": "input", "T_amb": "input", "length": "output",
              "contraction": "output", "T": "output"}, muscle_values),
            (CONTROLLER, mc, "resources/controller.fmu",
             {"length": "input", "contraction_ref": "input", "T_amb": "input", heat: "output",
              "T_est": "output", "F_est": "output"}, controller_values)):
        comp = ET.SubElement(elements, _q(SSD, "Component"), name=name,
                             type="application/x-fmu-sharedlibrary", source=src)
        _connectors(comp, md, connectors)
        _binding(comp, f"{name}_start", values)
    conns = ET.SubElement(system, _q(SSD, "Connections"))
    for a, x, b, y in ((MUSCLE, "length", CONTROLLER, "length"),
                       (CONTROLLER, heat, MUSCLE, heat)):
        ET.SubElement(conns, _q(SSD, "Connection"), startElement=a, startConnector=x,
                      endElement=b, endConnector=y)
    ET.SubElement(root, _q(SSD, "DefaultExperiment"), startTime="0.0", stopTime="240.0")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def validate_ssd(ssd: Path) -> None:
    """Check ``ssd`` against the SSP 1.0 SystemStructureDescription schema; a ``ValueError``
    naming the first problem."""
    import xmlschema
    from pyssp_standard.standard import ModelicaStandard

    schema = xmlschema.XMLSchema11(str(ModelicaStandard.schemas["ssd11"]))
    errors = list(schema.iter_errors(str(ssd)))
    if errors:
        raise ValueError(f"{ssd.name} does not validate against the SSP 1.0 schema: "
                         f"{errors[0].reason} at {errors[0].path}")


def build_ssp(out: Path, params=None, *, fmi_version: int = 3, drive: str = "power",
              dt: float = 0.2, load: float = 0.981, T_amb: float = 298.15,
              T_max: float = 393.15, controller: str = "pid",
              reference: tuple[Any, Any] | None = None) -> Path:
    """Write ``LOOP.ssp`` (module docstring) for the muscle ``params`` (default
    ``paper_3x3``) under its controller FMU, ``controller`` ``"pid"`` or ``"mpc"`` (with the
    preview table ``reference`` = (times [s], contractions [1]) compiled in, see
    :func:`~tcp_muscle.controllers.controller_fmu.build_mpc_fmu`); return its path."""
    from tcp_muscle.controllers.controller_fmu import (
        build_mpc_fmu,
        build_pid_fmu,
        parameter_values,
    )
    from tcp_muscle.fmu_build.core_build import build_native_fmu
    from tcp_muscle.model import presets

    from .loop import make_controller

    out = Path(out)
    if out.suffix != ".ssp":
        raise ValueError(f"--out {str(out)!r} must end in .ssp")
    if controller not in ("pid", "mpc"):
        raise ValueError(f"controller = {controller!r} is unknown; allowed: pid, mpc")
    if reference is not None and controller != "mpc":
        raise ValueError("reference: a preview table is for the MPC; allowed with "
                         "controller = 'mpc'")
    p = params if params is not None else presets.paper_3x3()
    ctrl = make_controller(controller, p, dt, T_max, None, T_amb, load, drive=drive)
    with tempfile.TemporaryDirectory(prefix="tcpm_ssp_") as td:
        root = Path(td) / "ssp"
        (root / "resources").mkdir(parents=True)
        muscle = build_native_fmu(root / "resources" / "muscle.fmu", p, fmi_version,
                                  drive=drive)
        target = root / "resources" / "controller.fmu"
        ctrl_fmu = (build_mpc_fmu(target, ctrl, fmi_version, reference=reference)
                    if controller == "mpc" else build_pid_fmu(target, ctrl, fmi_version))
        values = parameter_values(ctrl)
        if drive == "power":
            values.pop("V_max")
        ssd = root / "SystemStructure.ssd"
        ssd.write_bytes(system_description(muscle, ctrl_fmu,
                                           {"F_load": load, "T_amb": T_amb}, values))
        validate_ssd(ssd)
        built = Path(td) / out.name
        with zipfile.ZipFile(built, "w", zipfile.ZIP_DEFLATED) as z:
            for f in (ssd, muscle, ctrl_fmu):
                z.write(f, f.relative_to(root).as_posix())
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), str(out))
    return out


def run_ecos(ssp: Path, duration: float, dt: float, reference: Callable[[np.ndarray],
                                                                         np.ndarray],
             load_steps: Sequence[tuple[float, float]] = (), drive: str = "power"
             ) -> dict[str, np.ndarray]:
    """Run ``ssp`` in ecos for ``duration`` [s] at the step ``dt`` [s], setting the
    controller's ``contraction_ref`` and the muscle's ``F_load`` (``load_steps``: ``(time
    [s], load [N])``) before each step; the muscle's length and temperature and the command
    after each step, as arrays (row k: time (k + 1) dt)."""
    from ecospy import EcosSimulation

    heat = "P_heat" if drive == "power" else "V"
    n = int(round(duration / dt))
    rows: dict[str, Any] = {k: np.full(n, math.nan) for k in ("time", "length", "T", "u")}
    with EcosSimulation(dt, ssp_path=str(ssp)) as sim:
        sim.init()
        for k in range(n):
            t = k * dt
            sim.set_real(f"{CONTROLLER}::contraction_ref", float(reference(np.array([t]))[0]))
            F = None
            for ts, Fs in load_steps:
                if t >= ts - 1e-9:
                    F = Fs
            if F is not None:
                sim.set_real(f"{MUSCLE}::F_load", float(F))
            sim.step()
            rows["time"][k] = sim.get_time()
            rows["length"][k] = sim.get_real(f"{MUSCLE}::length")
            rows["T"][k] = sim.get_real(f"{MUSCLE}::T")
            rows["u"][k] = sim.get_real(f"{CONTROLLER}::{heat}")
        sim.terminate()
    return rows


class _Slave:
    """One Co-Simulation FMU of the archive through fmpy (FMI 3.0 or 2.0)."""

    def __init__(self, path: Path, name: str):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        md = read_model_description(str(path))
        self.v3 = md.fmiVersion.startswith("3")
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.dir = extract(str(path))
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=self.dir,
                       modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        if values:
            (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(
                [self.vr[k] for k in values], [float(x) for x in values.values()])

    def get(self, name: str) -> float:
        return float((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(
            [self.vr[name]])[0])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def _bindings(ssd: ET.Element) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for comp in ssd.iter(_q(SSD, "Component")):
        vals = out.setdefault(comp.get("name", ""), {})
        for p in comp.iter(_q(SSV, "Parameter")):
            real = p.find(_q(SSV, "Real"))
            if real is not None:
                vals[p.get("name", "")] = float(real.get("value", "nan"))
    return out


def run_jacobi(ssp: Path, duration: float, dt: float,
               reference: Callable[[np.ndarray], np.ndarray],
               load_steps: Sequence[tuple[float, float]] = (), drive: str = "power"
               ) -> dict[str, np.ndarray]:
    """:func:`run_ecos`'s loop in the project's runtime (fmpy): the archive's FMUs with its
    parameter values, initialised, the measurement of the muscle's start passed to the
    controller; then per step every FMU steps from the inputs of the last exchange and the
    connections are exchanged (Jacobi)."""
    heat = "P_heat" if drive == "power" else "V"
    n = int(round(duration / dt))
    rows: dict[str, Any] = {k: np.full(n, math.nan) for k in ("time", "length", "T", "u")}
    with tempfile.TemporaryDirectory(prefix="tcpm_jacobi_") as td:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(td)
        ssd = ET.parse(Path(td) / "SystemStructure.ssd").getroot()
        values = _bindings(ssd)
        m = _Slave(Path(td) / "resources" / "muscle.fmu", MUSCLE)
        c = _Slave(Path(td) / "resources" / "controller.fmu", CONTROLLER)
        try:
            m.set(values.get(MUSCLE, {}))
            c.set(values.get(CONTROLLER, {}))
            for s in (m, c):
                s.fmu.exitInitializationMode()
            c.set({"length": m.get("length")})
            m.set({heat: c.get(heat)})
            for k in range(n):
                t = k * dt
                c.set({"contraction_ref": float(reference(np.array([t]))[0])})
                for ts, Fs in load_steps:
                    if abs(t - ts) < 1e-9 or (k == 0 and ts <= 0.0):
                        m.set({"F_load": Fs})
                m.fmu.doStep(t, dt)
                c.fmu.doStep(t, dt)
                length, u = m.get("length"), c.get(heat)
                c.set({"length": length})
                m.set({heat: u})
                rows["time"][k] = (k + 1) * dt
                rows["length"][k], rows["T"][k], rows["u"][k] = length, m.get("T"), u
        finally:
            m.close()
            c.close()
    return rows


def run_libcosim(ssp: Path, duration: float, dt: float,
                 reference: Callable[[np.ndarray], np.ndarray],
                 load_steps: Sequence[tuple[float, float]] = (), drive: str = "power"
                 ) -> dict[str, np.ndarray]:
    """:func:`run_ecos` in libcosim (``libcosimpy``; FMI 2.0 archives): its fixed-step
    algorithm, the reference and the load set by an override manipulator before each step,
    the values read by a last-value observer."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    heat = "P_heat" if drive == "power" else "V"
    n = int(round(duration / dt))
    rows: dict[str, Any] = {k: np.full(n, math.nan) for k in ("time", "length", "T", "u")}
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(dt * 1e9)))   # [ns]
    idx = {name: ex.slave_index_from_instance_name(name) for name in (MUSCLE, CONTROLLER)}
    vr = {name: {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference
                 for v in ex.slave_variables(i)} for name, i in idx.items()}
    obs = CosimObserver.create_last_value()
    man = CosimManipulator.create_override()
    ex.add_observer(obs)
    ex.add_manipulator(man)
    for k in range(n):
        t = k * dt
        man.slave_real_values(idx[CONTROLLER], [vr[CONTROLLER]["contraction_ref"]],
                              [float(reference(np.array([t]))[0])])
        for ts, Fs in load_steps:
            if abs(t - ts) < 1e-9 or (k == 0 and ts <= 0.0):
                man.slave_real_values(idx[MUSCLE], [vr[MUSCLE]["F_load"]], [float(Fs)])
        ex.step()
        rows["time"][k] = (k + 1) * dt
        rows["length"][k], rows["T"][k] = obs.last_real_values(
            idx[MUSCLE], [vr[MUSCLE]["length"], vr[MUSCLE]["T"]])
        rows["u"][k] = obs.last_real_values(idx[CONTROLLER], [vr[CONTROLLER][heat]])[0]
    return rows


#: the SSD element writers, for the archives of other systems (:mod:`.pair_ssp`): a
#: component's ``Connectors`` (``names``: connector name -> kind) and its ``ParameterBindings``
add_connectors, add_parameter_binding = _connectors, _binding
