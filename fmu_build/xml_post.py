"""Post-processing of the modelDescription.xml that pythonfmu3 writes.

pythonfmu3 0.3.4 cannot write ``min``/``max``/``nominal``/``displayUnit``, display units or
ModelStructure dependencies; this module adds them from the variable table
(:mod:`tcp_muscle.fmu_build.variables`), rewrites UnitDefinitions and ModelStructure, sets the
interface capability flags and adds an Annotations block naming the host's requirements.
"""

from __future__ import annotations

import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from .variables import UNITS

#: Inputs and states every output / derivative may depend on (by name).
_DEPENDS = {
    "der(T)": ("P_heat", "T_amb", "T"),
    "heat_loss": ("T_amb", "T"),
    "T": ("T",),
}
_DEFAULT_DEPENDS = ("F_load", "length_set", "T")

_ORDER = ("ModelExchange", "CoSimulation", "ScheduledExecution", "UnitDefinitions",
          "TypeDefinitions", "LogCategories", "DefaultExperiment", "ModelVariables",
          "ModelStructure", "Annotations")


def _fmt(x: float) -> str:
    """Shortest text that round-trips the double (pythonfmu3 writes only 16 digits)."""
    return repr(float(x)) if isinstance(x, float) else str(x)


def patch_model_description(xml_text: bytes, table: list[dict[str, Any]],
                            annotations: dict[str, str]) -> bytes:
    """Return the patched modelDescription bytes."""
    root = ET.fromstring(xml_text)
    rows = {r["name"]: r for r in table}

    # capability flags (pythonfmu3's to_xml writes a stale loop variable into some of them)
    for tag in ("ModelExchange", "CoSimulation"):
        el = root.find(tag)
        if el is None:
            raise ValueError(f"modelDescription has no <{tag}>")
        el.set("canGetAndSetFMUState", "true")
        el.set("canSerializeFMUState", "true")
        el.set("canBeInstantiatedOnlyOncePerProcess", "false")
        el.set("providesDirectionalDerivatives", "true")
        el.set("providesAdjointDerivatives", "true")
        if tag == "ModelExchange":
            el.set("needsCompletedIntegratorStep", "false")
        else:
            el.set("canHandleVariableCommunicationStepSize", "true")

    # variables: check names and order, add min/max/nominal/displayUnit
    mv = root.find("ModelVariables")
    vr_of: dict[str, str] = {}
    for el in mv:
        name = el.get("name")
        if name not in rows:
            raise ValueError(f"variable {name!r} in the modelDescription is not in the table")
        r = rows[name]
        if el.tag != r["fmi_type"]:
            raise ValueError(f"variable {name!r}: type {el.tag} != {r['fmi_type']}")
        vr_of[name] = el.get("valueReference")
        for key in ("min", "max", "nominal"):
            if r.get(key) is not None and el.tag in ("Float64", "Int32"):
                el.set(key, _fmt(r[key]) if el.tag == "Float64" else str(int(r[key])))
        if el.tag == "Float64" and r.get("start") is not None:
            el.set("start", _fmt(float(r["start"])))
        if el.tag == "Float64" and r.get("display_unit"):
            el.set("displayUnit", r["display_unit"])
        if r["causality"] == "parameter":
            el.set("initial", "exact")
    missing = set(rows) - set(vr_of)
    if missing:
        raise ValueError(f"variables {sorted(missing)} missing from the modelDescription")

    # unit definitions: exactly the units used
    used = sorted({r["unit"] for r in table if r["unit"]})
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    ud = ET.Element("UnitDefinitions")
    for name in used:
        if name not in UNITS:
            raise ValueError(f"unit {name!r} has no definition in variables.UNITS")
        base, displays = UNITS[name]
        u = ET.SubElement(ud, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in base.items()})
        for dname, (factor, offset) in displays.items():
            attrib = {"name": dname}
            if factor != 1.0:
                attrib["factor"] = _fmt(factor)
            if offset != 0.0:
                attrib["offset"] = _fmt(offset)
            ET.SubElement(u, "DisplayUnit", attrib)
    root.append(ud)

    # model structure with dependencies on inputs and the state
    for old in root.findall("ModelStructure"):
        root.remove(old)
    ms = ET.Element("ModelStructure")
    outputs = [r["name"] for r in table if r["causality"] == "output"]

    def unknown(tag, name, deps=True):
        attrib = {"valueReference": vr_of[name]}
        if deps:
            d = [vr_of[n] for n in _DEPENDS.get(name, _DEFAULT_DEPENDS) if n in vr_of]
            attrib["dependencies"] = " ".join(d)
            attrib["dependenciesKind"] = " ".join(["dependent"] * len(d))
        ET.SubElement(ms, tag, attrib)

    for name in outputs:
        unknown("Output", name)
    unknown("ContinuousStateDerivative", "der(T)")
    # initial unknowns depend on parameters too: no dependencies attribute = all knowns
    # (an output with initial = exact, T, is known at initialisation, not an initial unknown)
    for name in outputs + ["der(T)"]:
        if rows[name].get("initial") != "exact":
            unknown("InitialUnknown", name, deps=False)
    root.append(ms)

    for old in root.findall("Annotations"):
        root.remove(old)
    if annotations:
        an = ET.Element("Annotations")
        for typ, text in annotations.items():
            a = ET.SubElement(an, "Annotation", type=typ)
            ET.SubElement(a, "Info").text = text
        root.append(an)

    # schema order of the top-level elements
    children = list(root)
    for c in children:
        root.remove(c)
    children.sort(key=lambda c: _ORDER.index(c.tag) if c.tag in _ORDER else len(_ORDER))
    root.extend(children)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def rewrite_fmu(fmu: Path, table: list[dict[str, Any]], annotations: dict[str, str]) -> None:
    """Patch ``modelDescription.xml`` inside ``fmu`` in place."""
    fmu = Path(fmu)
    with tempfile.TemporaryDirectory(prefix="tcpm_xml_") as td:
        tmp = Path(td) / fmu.name
        with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            for info in zin.infolist():
                data = zin.read(info.filename)
                if info.filename == "modelDescription.xml":
                    data = patch_model_description(data, table, annotations)
                zout.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
        shutil.move(str(tmp), str(fmu))
