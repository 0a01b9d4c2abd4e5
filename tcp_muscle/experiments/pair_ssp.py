"""An antagonistic pair as an SSP archive (System Structure and Parameterization 1.0): two
muscle FMUs, one PID controller FMU per muscle and the pulley joint FMU
(:mod:`tcp_muscle.fmu_build.joint_fmu`), their connections and parameter values, for
independent co-simulation masters; :func:`run_ecos_pair` runs it in ecos.

``PAIR.ssp`` holds ``SystemStructure.ssd`` and ``resources/muscle.fmu``,
``resources/controller.fmu`` (each used by two components) and ``resources/joint.fmu``.
Components ``muscle_1``, ``muscle_2``, ``controller_1``, ``controller_2``, ``joint``;
connections, for i = 1, 2: ``muscle_i.length -> controller_i.length``,
``controller_i.P_heat -> muscle_i.P_heat``, ``muscle_i.length -> joint.L_i`` and
``joint.F_i -> muscle_i.F_load`` (the tendon's force is the muscle's load). The controllers'
``contraction_ref`` are left to the master. Parameter values: the joint's (``L_ref_i`` the
muscles' lengths at the pretension and ambient, read from the muscle FMU), the controllers'
gains and limits, the muscles' start (``T``, ``T_amb``, ``F_load`` = the pretension).

The tendon stiffness must stay below the muscle's stiffness: a master couples the parts
explicitly (ecos steps every FMU, then exchanges: a one-sample delay on each connection), and
the loop muscle -> tendon -> muscle is stable only while k < dF/dL
(:func:`tcp_muscle.experiments.antagonistic.stiffness_bound`); the builder refuses a stiffer
tendon and the joint FMU refuses it when set.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .antagonistic import PAIR_KEYS, Reference, check_tendon, stiffness_bound
from .ssp import SSC, SSD, SSV, add_connectors, add_parameter_binding, validate_ssd

#: the components' names in the SSD (and ecos's ``name::variable`` identifiers)
MUSCLES, CONTROLLERS, JOINT = ("muscle_1", "muscle_2"), ("controller_1", "controller_2"), "joint"


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def pair_description(muscle: Path, controller: Path, joint: Path,
                     muscle_values: dict[str, float], controller_values: dict[str, float],
                     joint_values: dict[str, float], stop_time: float = 140.0) -> bytes:
    """``SystemStructure.ssd`` of the pair (module docstring)."""
    from fmpy import read_model_description

    mm, mc, mj = (read_model_description(str(f)) for f in (muscle, controller, joint))
    ET.register_namespace("ssd", SSD)
    ET.register_namespace("ssc", SSC)
    ET.register_namespace("ssv", SSV)
    root = ET.Element(_q(SSD, "SystemStructureDescription"), version="1.0",
                      name="tcp_antagonistic_pair", generationTool="tcp-muscle build-pair-ssp")
    system = ET.SubElement(root, _q(SSD, "System"), name="pair",
                           description="two TCP muscles on a pulley joint, one contraction "
                           "controller each")
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    parts = []
    for i in (0, 1):
        parts.append((MUSCLES[i], mm, "resources/muscle.fmu",
                      {"P_heat": "input", "F_load": "input", "T_amb": "input",
                       "length": "output", "contraction": "output", "T": "output"},
                      muscle_values))
        parts.append((CONTROLLERS[i], mc, "resources/controller.fmu",
                      {"length": "input", "contraction_ref": "input", "T_amb": "input",
                       "P_heat": "output", "T_est": "output", "F_est": "output"},
                      controller_values))
    parts.append((JOINT, mj, "resources/joint.fmu",
                  {"L_1": "input", "L_2": "input", "theta": "output", "omega": "output",
                   "F_1": "output", "F_2": "output"}, joint_values))
    for name, md, src, connectors, values in parts:
        comp = ET.SubElement(elements, _q(SSD, "Component"), name=name,
                             type="application/x-fmu-sharedlibrary", source=src)
        add_connectors(comp, md, connectors)
        add_parameter_binding(comp, f"{name}_start", values)
    conns = ET.SubElement(system, _q(SSD, "Connections"))
    for i in (0, 1):
        m, c = MUSCLES[i], CONTROLLERS[i]
        for a, x, b, y in ((m, "length", c, "length"), (c, "P_heat", m, "P_heat"),
                           (m, "length", JOINT, f"L_{i + 1}"),
                           (JOINT, f"F_{i + 1}", m, "F_load")):
            ET.SubElement(conns, _q(SSD, "Connection"), startElement=a, startConnector=x,
                          endElement=b, endConnector=y)
    ET.SubElement(root, _q(SSD, "DefaultExperiment"), startTime="0.0",
                  stopTime=repr(float(stop_time)))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _start_length(muscle: Path, T_amb: float, F_pre: float) -> float:
    """The muscle FMU's length [m] at ``T_amb`` [K] under ``F_pre`` [N] (Co-Simulation, as a
    master initialises it)."""
    from tcp_muscle.runtime.plant import FMUPlant

    pm = FMUPlant(muscle, start={"T": T_amb, "T_amb": T_amb, "F_load": F_pre, "P_heat": 0.0},
                  outputs=("length",), interface="CoSimulation")
    try:
        return float(pm.measure()["length"])
    finally:
        pm.close()


def build_pair_ssp(out: Path, params=None, *, fmi_version: int = 3, dt: float = 0.2,
                   r: float = 0.01, J: float = 2e-4, b: float = 2e-3, k: float = 40.0,
                   F_pre: float = 0.981, T_amb: float = 298.15, T_max: float = 393.15
                   ) -> Path:
    """Write ``PAIR.ssp`` (module docstring) for two muscles of ``params`` (default
    ``paper_3x3``) on a pulley of radius ``r`` [m], inertia ``J`` [kg m^2], damping ``b``
    [N m s/rad], tendons of stiffness ``k`` [N/m] and pretension ``F_pre`` [N] (the
    controllers' told load), PID controllers of sample time ``dt`` [s] (the defaults of
    :func:`tcp_muscle.experiments.antagonistic.run_pair`); return its path."""
    from tcp_muscle.controllers.controller_fmu import build_pid_fmu, parameter_values
    from tcp_muscle.fmu_build.core_build import build_native_fmu
    from tcp_muscle.fmu_build.joint_fmu import build_joint_fmu, joint_values
    from tcp_muscle.model import presets
    from tcp_muscle.model import pulley as pl

    from .loop import make_controller

    out = Path(out)
    if out.suffix != ".ssp":
        raise ValueError(f"--out {str(out)!r} must end in .ssp")
    p = params if params is not None else presets.paper_3x3()
    pl.Pulley(r=r, J=J, b=b, k=k, F_pre=F_pre, L_ref=(1.0, 1.0))   # checked before building
    K_m = stiffness_bound(p, F_pre, T_amb, T_max)
    check_tendon(k, K_m)
    ctrl = make_controller("pid", p, dt, T_max, None, T_amb, F_pre)
    with tempfile.TemporaryDirectory(prefix="tcpm_pair_ssp_") as td:
        root = Path(td) / "ssp"
        (root / "resources").mkdir(parents=True)
        muscle = build_native_fmu(root / "resources" / "muscle.fmu", p, fmi_version)
        controller = build_pid_fmu(root / "resources" / "controller.fmu", ctrl, fmi_version)
        L0 = _start_length(muscle, T_amb, F_pre)
        joint = pl.Pulley(r=r, J=J, b=b, k=k, F_pre=F_pre, L_ref=(L0, L0))
        jfmu = build_joint_fmu(root / "resources" / "joint.fmu", joint, fmi_version,
                               k_max=K_m, params=p)
        values = parameter_values(ctrl)
        values.pop("V_max")
        jv: dict[str, float] = dict(joint_values(joint), L_1=L0, L_2=L0)
        ssd = root / "SystemStructure.ssd"
        ssd.write_bytes(pair_description(muscle, controller, jfmu,
                                         {"T": T_amb, "T_amb": T_amb, "F_load": F_pre},
                                         values, jv))
        validate_ssd(ssd)
        built = Path(td) / out.name
        with zipfile.ZipFile(built, "w", zipfile.ZIP_DEFLATED) as z:
            for f in (ssd, muscle, controller, jfmu):
                z.write(f, f.relative_to(root).as_posix())
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), str(out))
    return out


def archive_values(ssp: Path) -> dict[str, dict[str, float]]:
    """The ParameterBindings' values of the archive ``ssp``: component -> name -> value."""
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    out: dict[str, dict[str, float]] = {}
    for comp in root.iter(_q(SSD, "Component")):
        vals = out.setdefault(comp.get("name", ""), {})
        for par in comp.iter(_q(SSV, "Parameter")):
            real = par.find(_q(SSV, "Real"))
            if real is not None:
                vals[par.get("name", "")] = float(real.get("value", "nan"))
    return out


def _check_applied(ssp: Path, values: dict[str, dict[str, float]], get) -> None:
    """``ValueError`` naming the first parameter value of the archive that the master's FMU
    does not hold after initialization (an FMU refuses a value outside its range, and ecos
    goes on with the FMU's start value). Inputs are left out: connections overwrite them."""
    from fmpy import read_model_description

    source = {JOINT: "joint", **{m: "muscle" for m in MUSCLES},
              **{c: "controller" for c in CONTROLLERS}}
    with tempfile.TemporaryDirectory(prefix="tcpm_pair_md_") as td:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(td)
        mds = {name: {v.name: v for v in read_model_description(
            str(Path(td) / "resources" / f"{name}.fmu")).modelVariables}
            for name in set(source.values())}
    for comp, vals in values.items():
        variables = mds[source[comp]]
        for name, v in vals.items():
            var = variables.get(name)
            if var is None or var.causality != "parameter":
                continue
            held = get(f"{comp}::{name}")
            if held != v:
                rng = f"[{var.min}, {var.max}] {var.unit or ''}".rstrip()
                raise ValueError(f"{ssp.name}: {comp}.{name} = {v!r} was refused by the FMU "
                                 f"(it holds {held!r}); the FMU's range: {rng}")


def run_ecos_pair(ssp: Path, duration: float, dt: float, references: Sequence[Reference]
                  ) -> dict[str, np.ndarray]:
    """Run the pair ``ssp`` in ecos for ``duration`` [s] at the step ``dt`` [s] (the
    controllers' sample time), setting ``controller_i.contraction_ref`` from ``references``
    before each step; the rows of
    :func:`tcp_muscle.experiments.antagonistic.run_pair_jacobi` (after each step:
    ``time`` = (k + 1) ``dt``). A parameter value of the archive that an FMU refused (ecos
    goes on without it) is a ``ValueError`` naming it."""
    from ecospy import EcosSimulation

    if len(references) != 2:
        raise ValueError(f"references: {len(references)} given; allowed: two (muscle 1, 2)")
    n = int(round(duration / dt))
    rows: dict[str, Any] = {key: np.full(n, math.nan) for key in PAIR_KEYS}
    values = archive_values(ssp)
    with EcosSimulation(dt, ssp_path=str(ssp)) as sim:
        sim.init()
        _check_applied(ssp, values, sim.get_real)
        for i in range(n):
            t = i * dt
            ref = [float(rf(np.array([t]))[0]) for rf in references]
            for c, rv in zip(CONTROLLERS, ref, strict=True):
                sim.set_real(f"{c}::contraction_ref", rv)
            sim.step()
            rows["time"][i] = sim.get_time()
            rows["theta"][i] = sim.get_real(f"{JOINT}::theta")
            rows["omega"][i] = sim.get_real(f"{JOINT}::omega")
            for j in (1, 2):
                m, c = MUSCLES[j - 1], CONTROLLERS[j - 1]
                rows[f"F{j}"][i] = sim.get_real(f"{JOINT}::F_{j}")
                rows[f"L{j}"][i] = sim.get_real(f"{m}::length")
                rows[f"c{j}"][i] = sim.get_real(f"{m}::contraction")
                rows[f"T{j}"][i] = sim.get_real(f"{m}::T")
                rows[f"P{j}"][i] = sim.get_real(f"{c}::P_heat")
                rows[f"ref{j}"][i] = ref[j - 1]
        sim.terminate()
    return rows


def write_figure(out: Path, duration: float = 140.0, fmi_version: int = 3) -> Path:
    """The example of :func:`tcp_muscle.experiments.antagonistic.write_figure` built as an SSP
    (:func:`build_pair_ssp`, its defaults) and run in ecos, as
    ``out/antagonistic_pair_ssp.png``."""
    from .antagonistic import TITLE, example_references, plot_pair

    with tempfile.TemporaryDirectory(prefix="tcpm_pair_fig_") as td:
        ssp = build_pair_ssp(Path(td) / "PAIR.ssp", fmi_version=fmi_version)
        rows = run_ecos_pair(ssp, duration, 0.2, example_references())
    title = TITLE.replace("antagonistic pair:", "antagonistic pair as an SSP in ecos:")
    return plot_pair(rows, Path(out) / "antagonistic_pair_ssp.png", title)


if __name__ == "__main__":  # pragma: no cover
    import sys

    print(write_figure(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/figures")))
