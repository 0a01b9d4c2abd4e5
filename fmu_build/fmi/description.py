"""The modelDescription.xml of the FMI layer, FMI 3.0 and FMI 2.0, for either model core: the
variables and value references of a variable table (:mod:`tcp_muscle.fmu_build.variables`, with
the native core's declarations from :func:`tcp_muscle.fmu_build.core_build.native_table`);
FMI 2.0's ModelStructure by 1-based index."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import tcp_muscle
from tcp_muscle.model import Params

from ..variables import UNITS
from ..variables import default_experiment as variables_default_experiment

#: modelIdentifier: the same as the Python-backed FMU's, so either file drops in
IDENTIFIER = "TCPMuscle"


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return repr(x)
    return str(x)


def unit_definitions(parent: ET.Element, table: list[dict[str, Any]]) -> None:
    """Append the UnitDefinitions of the units ``table`` uses (with display units)."""
    used = sorted({r["unit"] for r in table if r["unit"]})
    ud = ET.SubElement(parent, "UnitDefinitions")
    for name in used:
        base, displays = UNITS[name]
        u = ET.SubElement(ud, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in base.items()})
        for dname, (factor, offset) in displays.items():
            a = {"name": dname}
            if factor != 1.0:
                a["factor"] = repr(factor)
            if offset != 0.0:
                a["offset"] = repr(offset)
            ET.SubElement(u, "DisplayUnit", a)


DEPENDS = {"der(T)": ("P_heat", "T_amb", "T"), "heat_loss": ("T_amb", "T")}
DEFAULT_DEPENDS = ("F_load", "T")
#: the continuous states (two thermal nodes: T and T_surface) and their derivatives
STATES = ("T", "T_surface")
DERIVATIVES = {"der(T)": "T", "der(T_surface)": "T_surface"}
#: the heating inputs of the drives (:data:`tcp_muscle.fmu_build.variables.DRIVES`)
HEATING_INPUTS = ("P_heat", "V", "I")


def _inputs(table: list[dict[str, Any]]) -> tuple[str, str]:
    """(heating input, mechanical input) of a table."""
    names = {r["name"]: r for r in table}
    heat = next(n for n in HEATING_INPUTS if n in names and names[n]["causality"] == "input")
    mech = "length_set" if "length_set" in names else "F_load"
    return heat, mech


def _depends(name: str, table: list[dict[str, Any]]) -> tuple[str, ...]:
    """Inputs and state an output (or der(T)) depends on. Power drive: der(T) on P_heat,
    T_amb, T; heat_loss on T_amb, T; the equilibrium outputs on the mechanical input (F_load
    or length_set) and T. Voltage and current drives: the heating power depends on the
    resistance R(T, contraction), so der(T) and the electrical outputs also depend on the
    heating input and the mechanical input."""
    heat, mech = _inputs(table)
    if any(r["name"] == "T_surface" for r in table):   # two thermal nodes
        if name == "der(T_surface)":
            return ("T_amb", "T", "T_surface")
        if name == "heat_loss":
            return ("T_amb", "T_surface")
        if name == "der(T)" and heat == "P_heat":
            return ("P_heat", "T", "T_surface")
        if name == "der(T)":
            return (heat, mech, "T", "T_surface")
    if heat == "P_heat":
        if name in DEPENDS:
            return DEPENDS[name]
        return (mech, "T")
    if name == "der(T)":
        return (heat, mech, "T_amb", "T")
    if name == "heat_loss":
        return DEPENDS[name]
    if name in ("P_heat", "R", "V", "I"):
        return (heat, mech, "T") if name != "R" else (mech, "T")
    return (mech, "T")


def _model(identifier: str | None, description: str | None, tool: str | None, p: Params,
           fmi_version: int) -> tuple[str, str, str]:
    return (identifier or IDENTIFIER, description or description_text(p, fmi_version),
            tool or "tcp-muscle native backend (CasADi code generation)")


def _annotations(root: ET.Element, annotations: dict[str, str] | None) -> None:
    if annotations:
        an = ET.SubElement(root, "Annotations")
        for typ, text in annotations.items():
            a = ET.SubElement(an, "Annotation", type=typ)
            ET.SubElement(a, "Info").text = text


def description_text(p: Params, fmi_version: int, causality: str = "isotonic") -> str:
    """The modelDescription's ``description``: what the FMU is and what it needs."""
    return (f"Twisted-and-coiled polymer muscle (tcp-muscle {tcp_muscle.__version__}, {causality}, "
            f"native backend, FMI {fmi_version}.0): lumped thermal ODE for the temperature T "
            "plus the coil equilibrium, compiled C generated from the library's expressions; "
            "needs libc and libm only. Mechanical parameters are compiled in (rebuild for "
            "another muscle); the thermal parameters and strain_limit are tunable.")


def default_experiment(p: Params) -> dict[str, str]:
    """DefaultExperiment attributes, the same for every core:
    :func:`tcp_muscle.fmu_build.variables.default_experiment` (five thermal time constants)."""
    d = variables_default_experiment(p)
    return dict(startTime=repr(d["start_time"]), stopTime=repr(d["stop_time"]),
                tolerance=repr(d["tolerance"]), stepSize=repr(d["step_size"]))


def model_description3(p: Params, table: list[dict[str, Any]], token: str, *,
                       identifier: str | None = None, description: str | None = None,
                       tool: str | None = None, experiment: dict[str, str] | None = None,
                       annotations: dict[str, str] | None = None,
                       sample_time: float | None = None,
                       dependencies: dict[str, tuple[str, ...]] | None = None) -> bytes:
    """The FMI 3.0 modelDescription.xml (defaults: those of the native FMU).

    ``sample_time`` [s]: a sampled (controller) core: Co-Simulation only, with a fixed
    communication step of ``sample_time``, no directional derivatives; ``dependencies``: the
    knowns each output depends on (by name; default the muscle's)."""
    ident, text, tool = _model(identifier, description, tool, p, 3)
    root = ET.Element("fmiModelDescription", dict(
        fmiVersion="3.0", modelName=ident, instantiationToken=token,
        description=text, author="tcp-muscle", license="MIT",
        version=tcp_muscle.__version__, generationTool=tool,
        variableNamingConvention="structured"))
    caps = dict(modelIdentifier=ident, canGetAndSetFMUState="true",
                canSerializeFMUState="true", providesDirectionalDerivatives="true",
                providesAdjointDerivatives="true",
                canBeInstantiatedOnlyOncePerProcess="false")
    if sample_time is None:
        ET.SubElement(root, "ModelExchange", dict(caps, needsCompletedIntegratorStep="true"))
        ET.SubElement(root, "CoSimulation", dict(
            caps, canHandleVariableCommunicationStepSize="true", hasEventMode="false"))
    else:
        caps.update(providesDirectionalDerivatives="false", providesAdjointDerivatives="false")
        ET.SubElement(root, "CoSimulation", dict(
            caps, fixedInternalStepSize=repr(float(sample_time)),
            canHandleVariableCommunicationStepSize="false", hasEventMode="false"))
    unit_definitions(root, table)
    lc = ET.SubElement(root, "LogCategories")
    for name, d in (("logEvents", "calls and events (with logging on)"),
                    ("logStatusWarning", "warnings"), ("logStatusDiscard", "discarded steps"),
                    ("logStatusError", "errors")):
        ET.SubElement(lc, "Category", name=name, description=d)
    ET.SubElement(root, "DefaultExperiment", experiment or default_experiment(p))
    mv = ET.SubElement(root, "ModelVariables")
    vr = {r["name"]: str(i) for i, r in enumerate(table)}
    for r in table:
        a = dict(name=r["name"], valueReference=vr[r["name"]], description=r["description"],
                 causality=r["causality"], variability=r["variability"])
        if r["fmi_type"] in ("Int32", "Boolean", "String") and \
                r["causality"] not in ("parameter", "local", "output"):
            raise ValueError(f"{r['name']}: only parameters, constants and outputs may be "
                             "non-Float64")
        if r["causality"] == "independent":
            del a["variability"]
            a["variability"] = "continuous"
        if r["fmi_type"] == "Float64":
            if r["unit"]:
                a["unit"] = r["unit"]
            if r.get("display_unit"):
                a["displayUnit"] = r["display_unit"]
            for k in ("min", "max", "nominal"):
                if r.get(k) is not None:
                    a[k] = repr(float(r[k]))
        elif r["fmi_type"] == "Int32":
            for k in ("min", "max"):
                if r.get(k) is not None:
                    a[k] = str(int(r[k]))
        if r["name"] in DERIVATIVES:
            a["derivative"] = vr[DERIVATIVES[r["name"]]]
        if r["causality"] in ("parameter", "input") or r["variability"] == "constant" \
                or r["name"] in STATES:
            if r["causality"] in ("parameter", "local", "output"):
                a["initial"] = "exact"
            if r["fmi_type"] == "String":
                el = ET.SubElement(mv, "String", a)
                ET.SubElement(el, "Start", value=r["start"])
                continue
            a["start"] = _fmt(r["start"]) if r["fmi_type"] != "Float64" \
                else repr(float(r["start"]))
        ET.SubElement(mv, r["fmi_type"], a)
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [r["name"] for r in table if r["causality"] == "output"]
    derivatives = [d for d in DERIVATIVES if d in vr]
    for name in outputs:
        if name in STATES:   # the state itself
            ET.SubElement(ms, "Output", valueReference=vr[name], dependencies=vr[name],
                          dependenciesKind="dependent")
            continue
        deps = [vr[n] for n in (dependencies[name] if dependencies is not None
                                else _depends(name, table))]
        ET.SubElement(ms, "Output", valueReference=vr[name], dependencies=" ".join(deps),
                      dependenciesKind=" ".join(["dependent"] * len(deps)))
    for der in derivatives:
        deps = [vr[n] for n in _depends(der, table)]
        ET.SubElement(ms, "ContinuousStateDerivative", valueReference=vr[der],
                      dependencies=" ".join(deps),
                      dependenciesKind=" ".join(["dependent"] * len(deps)))
    for name in outputs + derivatives:
        if name not in STATES:
            ET.SubElement(ms, "InitialUnknown", valueReference=vr[name])
    mech = next((r["name"] for r in table if r["name"] in ("F_load", "length_set")), "")
    for r in table:
        if "event_index" in r:   # the limits of the model's range: functions of T (and u)
            deps = [vr["T"]] + ([vr[mech]] if r["depends_on_input"] else [])
            ET.SubElement(ms, "EventIndicator", valueReference=vr[r["name"]],
                          dependencies=" ".join(deps),
                          dependenciesKind=" ".join(["dependent"] * len(deps)))
    _annotations(root, annotations)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)



_TYPE2 = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}


def _start(r: dict[str, Any]) -> str:
    v = r["start"]
    if r["fmi_type"] == "Boolean":
        return "true" if v else "false"
    if r["fmi_type"] == "Int32":
        return str(int(v))
    if r["fmi_type"] == "String":
        return str(v)
    return repr(float(v))


def model_description2(p: Params, table: list[dict[str, Any]], token: str, *,
                       identifier: str | None = None, description: str | None = None,
                       tool: str | None = None, experiment: dict[str, str] | None = None,
                       annotations: dict[str, str] | None = None,
                       source_files: list[str] | None = None,
                       sample_time: float | None = None,
                       dependencies: dict[str, tuple[str, ...]] | None = None) -> bytes:
    """The FMI 2.0 modelDescription.xml (defaults: those of the native FMU; ``annotations``
    are FMI 3.0 only and ignored here; ``source_files``: the C files in ``sources/`` that an
    importer compiles, listed as ``<SourceFiles>`` of both interfaces; ``sample_time`` and
    ``dependencies`` as :func:`model_description3`)."""
    ident, text, tool = _model(identifier, description, tool, p, 2)
    root = ET.Element("fmiModelDescription", dict(
        fmiVersion="2.0", modelName=ident, guid=token, description=text,
        author="tcp-muscle", license="MIT", version=tcp_muscle.__version__,
        generationTool=tool, variableNamingConvention="structured",
        numberOfEventIndicators=str(sum("event_index" in r for r in table))))
    caps = dict(modelIdentifier=ident, canGetAndSetFMUstate="true",
                canSerializeFMUstate="true", providesDirectionalDerivative="true",
                canNotUseMemoryManagementFunctions="true",
                canBeInstantiatedOnlyOncePerProcess="false")
    interfaces = []
    if sample_time is None:
        # fmi2CompletedIntegratorStep ends the simulation at the range limits
        interfaces.append(ET.SubElement(root, "ModelExchange", dict(
            caps, completedIntegratorStepNotNeeded="false")))
    else:
        caps.update(providesDirectionalDerivative="false")
    interfaces.append(ET.SubElement(root, "CoSimulation", dict(
        caps, canHandleVariableCommunicationStepSize="true" if sample_time is None
        else "false")))
    for el in interfaces if source_files else ():
        files = ET.SubElement(el, "SourceFiles")
        for name in source_files or ():
            ET.SubElement(files, "File", name=name)
    unit_definitions(root, table)
    lc = ET.SubElement(root, "LogCategories")
    for name in ("logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError"):
        ET.SubElement(lc, "Category", name=name)
    ET.SubElement(root, "DefaultExperiment", experiment or default_experiment(p))
    mv = ET.SubElement(root, "ModelVariables")
    # the independent variable is implicit in FMI 2.0 (no ScalarVariable); value references
    # stay those of the FMI 3.0 variant
    listed = [(i, r) for i, r in enumerate(table) if r["causality"] != "independent"]
    index = {r["name"]: str(k + 1) for k, (_, r) in enumerate(listed)}
    for i, r in listed:
        a = dict(name=r["name"], valueReference=str(i), description=r["description"],
                 causality=r["causality"], variability=r["variability"])
        has_start = r["causality"] in ("parameter", "input") or \
            r["variability"] == "constant" or r["name"] in STATES
        if has_start and r["causality"] != "input":
            a["initial"] = "exact"
        sv = ET.SubElement(mv, "ScalarVariable", a)
        t = {}
        if r["fmi_type"] == "Float64":
            if r["unit"]:
                t["unit"] = r["unit"]
            if r.get("display_unit"):
                t["displayUnit"] = r["display_unit"]
            for k in ("min", "max", "nominal"):
                if r.get(k) is not None:
                    t[k] = repr(float(r[k]))
            if r["name"] in DERIVATIVES:
                t["derivative"] = index[DERIVATIVES[r["name"]]]
        elif r["fmi_type"] == "Int32":
            for k in ("min", "max"):
                if r.get(k) is not None:
                    t[k] = str(int(r[k]))
        if has_start:
            t["start"] = _start(r)
        ET.SubElement(sv, _TYPE2[r["fmi_type"]], t)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    outputs = [r["name"] for r in table if r["causality"] == "output"]
    derivatives = [d for d in DERIVATIVES if d in index]
    for name in outputs:
        if name in STATES:   # the state itself
            ET.SubElement(outs, "Unknown", index=index[name], dependencies=index[name],
                          dependenciesKind="dependent")
            continue
        d = [index[n] for n in (dependencies[name] if dependencies is not None
                                else _depends(name, table))]
        ET.SubElement(outs, "Unknown", index=index[name], dependencies=" ".join(d),
                      dependenciesKind=" ".join(["dependent"] * len(d)))
    if derivatives:   # a sampled core has none (the schema wants an Unknown in Derivatives)
        ders = ET.SubElement(ms, "Derivatives")
    for der in derivatives:
        d = [index[n] for n in _depends(der, table)]
        ET.SubElement(ders, "Unknown", index=index[der], dependencies=" ".join(d),
                      dependenciesKind=" ".join(["dependent"] * len(d)))
    ini = ET.SubElement(ms, "InitialUnknowns")
    for name in sorted((n for n in outputs + derivatives if n not in STATES),
                       key=lambda n: int(index[n])):
        ET.SubElement(ini, "Unknown", index=index[name])
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_description3(identifier: str, source_files: list[str]) -> bytes:
    """FMI 3.0 ``sources/buildDescription.xml``: one C99 build of ``source_files`` (all in
    ``sources/``, which is also the include directory), linked with the C math library."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier,
                       description="every platform with a C99 compiler")
    fs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for name in source_files:
        ET.SubElement(fs, "SourceFile", name=name)
    ET.SubElement(fs, "IncludeDirectory", name=".")
    ET.SubElement(bc, "Library", name="m", description="the C math library (libm; part of "
                  "the C runtime on Windows and macOS)")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
