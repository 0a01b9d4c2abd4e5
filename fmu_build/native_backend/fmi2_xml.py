"""The FMI 2.0 modelDescription.xml of the native FMU (same variables and value references as
the FMI 3.0 variant; ModelStructure by 1-based variable index)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import tcp_muscle
from tcp_muscle.model import Params

from .build import (
    _DEFAULT_DEPENDS,
    _DEPENDS,
    IDENTIFIER,
    _description,
    _experiment,
    _unit_definitions,
)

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


def model_description2(p: Params, table: list[dict[str, Any]], token: str) -> bytes:
    """The FMI 2.0 modelDescription.xml of the native FMU."""
    root = ET.Element("fmiModelDescription", dict(
        fmiVersion="2.0", modelName=IDENTIFIER, guid=token, description=_description(p, 2),
        author="tcp-muscle", license="MIT", version=tcp_muscle.__version__,
        generationTool="tcp-muscle native backend (CasADi code generation)",
        variableNamingConvention="structured", numberOfEventIndicators="0"))
    caps = dict(modelIdentifier=IDENTIFIER, canGetAndSetFMUstate="true",
                canSerializeFMUstate="true", providesDirectionalDerivative="true",
                canNotUseMemoryManagementFunctions="true",
                canBeInstantiatedOnlyOncePerProcess="false")
    ET.SubElement(root, "ModelExchange", dict(caps, completedIntegratorStepNotNeeded="true"))
    ET.SubElement(root, "CoSimulation", dict(caps, canHandleVariableCommunicationStepSize="true"))
    _unit_definitions(root, table)
    lc = ET.SubElement(root, "LogCategories")
    for name in ("logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError"):
        ET.SubElement(lc, "Category", name=name)
    ET.SubElement(root, "DefaultExperiment", _experiment(p))
    mv = ET.SubElement(root, "ModelVariables")
    index = {r["name"]: str(i + 1) for i, r in enumerate(table)}
    for i, r in enumerate(table):
        a = dict(name=r["name"], valueReference=str(i), description=r["description"],
                 causality=r["causality"], variability=r["variability"])
        has_start = r["causality"] in ("parameter", "input") or \
            r["variability"] == "constant" or r["name"] == "T"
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
            if r["name"] == "der(T)":
                t["derivative"] = index["T"]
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
    for name in outputs:
        if name == "T":
            ET.SubElement(outs, "Unknown", index=index[name])
            continue
        d = [index[n] for n in _DEPENDS.get(name, _DEFAULT_DEPENDS)]
        ET.SubElement(outs, "Unknown", index=index[name], dependencies=" ".join(d),
                      dependenciesKind=" ".join(["dependent"] * len(d)))
    ders = ET.SubElement(ms, "Derivatives")
    d = [index[n] for n in _DEPENDS["der(T)"]]
    ET.SubElement(ders, "Unknown", index=index["der(T)"], dependencies=" ".join(d),
                  dependenciesKind=" ".join(["dependent"] * len(d)))
    ini = ET.SubElement(ms, "InitialUnknowns")
    for name in sorted((n for n in outputs + ["der(T)"] if n != "T"), key=lambda n: int(index[n])):
        ET.SubElement(ini, "Unknown", index=index[name])
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
