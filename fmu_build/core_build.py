"""Build the native (no Python at run time) tcp-muscle FMU, FMI 3.0 or FMI 2.0.

``build_native_fmu(out, params, fmi_version=3)``:

1. generates C from the library's expressions for ``params`` (:mod:`.codegen`), plus two
   headers: the constants of the solver (``tcpm_config.h``) and the variable table
   (``tcpm_vars.h``, from :func:`tcp_muscle.fmu_build.variables.variable_table`, so names, units,
   ranges and value references are those of the Python-backed FMU);
2. compiles it with the hand-written FMI layer (``fmi/fmi3.c`` or ``fmi/fmi2.c``,
   ``fmi/tcpm_core.c`` and ``fmi/tcpm_common.c``) and the native model core
   (``cores/native/tcpm_model.c``) by the system C compiler into a shared library that needs
   libc and libm only;
3. writes ``modelDescription.xml`` (mechanical parameters as constants: they are compiled in),
   zips the FMU (the C sources go into ``sources/``) and checks it with
   ``fmpy.validation.validate_fmu``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import tcp_muscle
from tcp_muscle.model import Params, parameter_table, presets
from tcp_muscle.model import coil as _coil_module

from .bundle import (
    IDENTIFIERS,
    bundle_requirements,
    bundle_sources,
    content_hash,
    digest,
    validate_and_place,
    write_archive,
)
from .cores.native import codegen
from .environment import ENV_FILE, environment_record
from .fmi.description import (
    IDENTIFIER,
    build_description3,
    description_text,
    model_description2,
    model_description3,
)
from .platforms import PLATFORMS, check_binary, compile_for, host_platform, parse_platforms
from .variables import (
    check_drive,
    default_experiment,
    event_indicator_rows,
    heating_input,
    variable_table,
)

HERE = Path(__file__).resolve().parent
#: the FMI layer (state machines, variable access) and the native model core
FMI_DIR = HERE / "fmi"
NATIVE_CORE_DIR = HERE / "cores" / "native"
PYTHON_CORE_DIR = HERE / "cores" / "python"
C_DIRS = (FMI_DIR, NATIVE_CORE_DIR)
#: Co-Simulation: the error classes whose failed step is fmi3Discard (the state is rolled back;
#: a master may retry with a smaller step): a step that takes T out of the model's range or
#: whose equilibrium does not converge. Overload and contact are fmi3Error, as in the
#: Python-backed FMU.
_CS_DISCARD = ("TCPM_CONVERGENCE", "TCPM_RANGE")


def _bytes(text: str | bytes) -> bytes:
    return text.encode("utf-8") if isinstance(text, str) else text


def _c(x: float) -> str:
    return repr(float(x))


def _cstr(s: str) -> str:
    return json.dumps(s)   # a valid C string literal for ASCII text


def _token(p: Params, fmi_version: int, extra: bytes = b"", causality: str = "isotonic") -> str:
    h = hashlib.sha256(extra)
    h.update(json.dumps(p.to_dict(), sort_keys=True).encode())
    h.update(f"fmi{fmi_version}".encode())
    if causality != "isotonic":
        h.update(causality.encode())
    files = sorted(f for d in C_DIRS for f in d.glob("*.[ch]"))
    for f in files + [NATIVE_CORE_DIR / "codegen.py", HERE / "casadi_c.py", HERE / "core_build.py"]:
        h.update(f.read_bytes())
    d = h.hexdigest()
    return "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


def native_table(p: Params, causality: str = "isotonic",
                 drive: str = "power") -> list[dict[str, Any]]:
    """The Python-backed FMU's variable table (of ``causality`` and ``drive``) with the native
    backend's declarations.

    ``T`` is an output (the continuous state, monitored against the material law's range);
    parameters other than :func:`codegen.runtime_params` of ``drive`` are compiled in:
    causality ``local``, variability ``constant``.
    """
    rows = []
    runtime = codegen.runtime_params(drive)
    for r in variable_table(p, causality, drive):
        r = dict(r)
        if r["name"] == "T":
            r["causality"] = "output"
        if r["causality"] == "parameter":
            if r["name"] in runtime:
                r["variability"] = "tunable"
            else:
                r["causality"], r["variability"] = "local", "constant"
                r["description"] += ("; compiled into the native FMU: rebuild with "
                                     "'tcp-muscle build-fmu --backend native --params FILE' "
                                     "for another muscle")
        rows.append(r)
    return rows + event_indicator_rows()


_KIND = {"time": "K_TIME", "F_load": "K_F", "length_set": "K_F",
         "T_amb": "K_TAMB", "T": "K_T", "T_surface": "K_TS",
         "der(T)": "K_DER", "der(T_surface)": "K_DER_TS", "heat_loss": "K_LOSS"}
#: the heating quantities: the heating input (K_P) or an electrical output (K_ELEC, index)
_ELEC_IDX = {"P_heat": "E_P", "R": "E_R", "V": "E_V", "I": "E_I"}
#: the drives in the C code (TCPM_DRIVE)
_DRIVE_CODE = {"power": 0, "voltage": 1, "current": 2}
_OUT_IDX = {"length": "Y_LENGTH", "contraction": "Y_CONTRACTION",
            "actuation_strain": "Y_ACTUATION", "stiffness": "Y_STIFFNESS",
            "recovery_torque": "Y_MT", "bending_moment": "Y_MB", "end_torque": "Y_MC",
            "force": "Y_FORCE"}
_TYPE = {"Float64": "V_F64", "Int32": "V_I32", "Boolean": "V_BOOL", "String": "V_STR"}


def _vars_header(table: list[dict[str, Any]], token: str, runtime: tuple[str, ...] | None = None
                 ) -> str:
    """The variable table in C. ``runtime``: the names of the core's run-time parameters
    (index = position); None: every parameter of the table, in table order."""
    lines = ["/* generated by tcp_muscle.fmu_build.core_build: the variable table */",
             '#include "tcpm_core.h"', f"#define TCPM_NVR {len(table)}",
             "const tcpm_var TCPM_VARS[] = {"]
    params = [r["name"] for r in table if r["causality"] == "parameter"]
    for r in table:
        name = r["name"]
        idx = "0"
        if name in _ELEC_IDX and r["causality"] == "input":
            kind = "K_P"
        elif name in _ELEC_IDX and r["causality"] == "output":
            kind, idx = "K_ELEC", _ELEC_IDX[name]
        elif name in _KIND:
            kind = _KIND[name]
        elif name in _OUT_IDX:
            kind, idx = "K_OUT", _OUT_IDX[name]
        elif "event_index" in r:
            kind, idx = "K_EVENT", str(r["event_index"])
        elif runtime is not None and name in runtime:
            kind, idx = "K_PARAM", str(runtime.index(name))
        elif runtime is None and r["causality"] == "parameter":
            kind = "K_FIXED" if r["variability"] == "fixed" else "K_PARAM"
            idx = str(params.index(name))
        elif r["variability"] == "constant":
            kind = "K_CONST"
        else:
            raise ValueError(f"variable {name!r} has no implementation in this core")
        v = r["start"]
        f64 = _c(v) if r["fmi_type"] == "Float64" and v is not None else "0.0"
        i32 = str(int(v)) if r["fmi_type"] in ("Int32", "Boolean") else "0"
        s = _cstr(v) if r["fmi_type"] == "String" else "NULL"
        lines.append(f"    {{{_cstr(name)}, {kind}, {_TYPE[r['fmi_type']]}, {idx}, {f64}, "
                     f"{i32}, {s}, {_cstr(r['range'] or '')}}},")
    lines.append("};")
    return "\n".join(lines) + "\n"


def _drive_defs(table: list[dict[str, Any]], drive: str) -> dict[str, str]:
    """The drive's and the thermal nodes' constants of both cores' ``tcpm_config.h``."""
    vr = {r["name"]: i for i, r in enumerate(table)}
    start = {r["name"]: r["start"] for r in table}
    heat = heating_input(drive)
    two = "T_surface" in vr
    return dict(TCPM_DRIVE=str(_DRIVE_CODE[drive]), TCPM_HEAT_NAME=_cstr(heat),
                TCPM_HEAT_UNIT=_cstr(next(r["unit"] for r in table if r["name"] == heat)),
                TCPM_START_P=_c(start[heat]), TCPM_NX="2" if two else "1",
                TCPM_START_TS=_c(start["T_surface"] if two else start["T"]),
                TCPM_VR_TS=str(vr["T_surface"]) if two else "-1")


def _config_header(p: Params, table: list[dict[str, Any]], token: str,
                   drive: str = "power") -> str:
    from tcp_muscle.model import section_constants

    c = section_constants(p)
    vr = {r["name"]: i for i, r in enumerate(table)}
    start = {r["name"]: r["start"] for r in table}
    md = {m["name"]: m for m in parameter_table()}

    def rng(name):
        m = md[name]
        lo = "(" if m["lo_open"] else "["
        hi = ")" if m["hi_open"] else "]"
        return f"{lo}{m['lo']:g}, {m['hi']:g}{hi} {m['unit']}"

    th = codegen.THERMAL_PARAMS
    el = codegen.ELECTRICAL_PARAMS
    defs = dict(
        TCPM_TOKEN=_cstr(token),
        TCPM_T_MIN=_c(_coil_module.T_MIN), TCPM_T_MAX=_c(_coil_module.T_MAX),
        TCPM_NEWTON_TOL=_c(_coil_module.NEWTON_TOL),
        TCPM_RESIDUAL_GUARANTEE=_c(_coil_module.RESIDUAL_GUARANTEE),
        TCPM_MAX_ITER=str(_coil_module.MAX_ITER), TCPM_R_RUNAWAY=_c(_coil_module.R_RUNAWAY),
        TCPM_THERMAL_STRAIN_LIMIT=_c(_coil_module.THERMAL_STRAIN_LIMIT),
        TCPM_T_REF=_c(c.T_ref), TCPM_COIL_ANGLE=_c(p.coil_angle),
        TCPM_COIL_RADIUS=_c(p.coil_radius), TCPM_LENGTH_ROPE=_c(c.length_rope),
        TCPM_L0=_c(c.L0), TCPM_ENVELOPE_RADIUS=_c(c.a),
        TCPM_START_T=_c(start["T"]), TCPM_START_TAMB=_c(start["T_amb"]),
        TCPM_START_F=_c(start["length_set" if "length_set" in start else "F_load"]),
        TCPM_DENSITY=_c(p.density), TCPM_SPECIFIC_HEAT=_c(p.specific_heat),
        TCPM_H_CONV=_c(p.h_conv), TCPM_SURFACE_FACTOR=_c(p.surface_factor),
        TCPM_STRAIN_LIMIT=_c(p.strain_limit),
        TCPM_T_NOMINAL=_c(next(r["nominal"] for r in table if r["name"] == "T")),
        TCPM_VR_T=str(vr["T"]), TCPM_ISOMETRIC="1" if "length_set" in vr else "0",
        TCPM_TH_LO="{" + ", ".join(_c(md[n]["lo"]) for n in th) + "}",
        TCPM_TH_HI="{" + ", ".join(_c(md[n]["hi"]) for n in th) + "}",
        TCPM_TH_RANGE="{" + ", ".join(_cstr(rng(n)) for n in th) + "}",
        TCPM_EL_START="{" + ", ".join(_c(getattr(p, n)) for n in el) + "}",
        TCPM_EL_LO="{" + ", ".join(_c(md[n]["lo"]) for n in el) + "}",
        TCPM_EL_HI="{" + ", ".join(_c(md[n]["hi"]) for n in el) + "}",
        TCPM_EL_LO_OPEN="{" + ", ".join(str(int(md[n]["lo_open"])) for n in el) + "}",
        TCPM_EL_HI_OPEN="{" + ", ".join(str(int(md[n]["hi_open"])) for n in el) + "}",
        TCPM_EL_NAMES="{" + ", ".join(_cstr(n) for n in el) + "}",
        TCPM_EL_RANGE="{" + ", ".join(_cstr(rng(n)) for n in el) + "}",
        **_drive_defs(table, drive),
    )
    lines = ["/* generated by tcp_muscle.fmu_build.core_build: constants of one "
             "build */", "#ifndef TCPM_CONFIG_H", "#define TCPM_CONFIG_H",
             "#ifndef M_PI", "#define M_PI 3.14159265358979323846", "#endif"]
    lines += [f"#define {k} {v}" for k, v in defs.items()]
    cs = " || ".join(f"(e) == {k}" for k in _CS_DISCARD)
    lines += [f"#define TCPM_CS_STATUS(e) ({cs})", "#endif"]
    return "\n".join(lines) + "\n"


def fmi_headers() -> Path:
    """Directory of the FMI 2.0 and 3.0 C headers (shipped with fmpy)."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi3Functions.h").exists() or not (d / "fmi2Functions.h").exists():
        raise RuntimeError(f"FMI headers not found in {d} (fmpy's c-code)")
    return d


#: the compilation units of the native FMU (with ``fmi{2,3}.c`` for ``fmi.c``)
SOURCE_UNITS = ("tcpm_gen.c", "tcpm_model.c", "tcpm_core.c", "tcpm_common.c", "fmi.c")


def compile_library(src: Path, fmi_version: int, out: Path,
                    files: tuple[str, ...] = ("tcpm_gen.c", "tcpm_model.c", "tcpm_core.c",
                                              "tcpm_common.c"),
                    flags: tuple[str, ...] = (), platform: str | None = None,
                    host_cc: bool = True) -> Path:
    """Compile the generated and hand-written C in ``src`` (the model core's ``files`` and the
    FMI layer) into the shared library ``out``; ``flags`` go last (libraries).

    ``platform`` (an FMI 3.0 platform tuple, default the host's): with ``host_cc`` the host's
    binary is compiled by the system C compiler, every other binary (and the host's without
    ``host_cc``: the portable glibc 2.17 one on Linux) by ``zig cc`` (:mod:`.platforms`).
    """
    sources = [src / f for f in (*files, f"fmi{fmi_version}.c")]
    name = platform or host_platform() or "x86_64-linux"
    return compile_for(name, sources, [src, fmi_headers()], out, libs=flags, host_cc=host_cc)


def _compile_platforms(src: Path, fmi_version: int, binaries: Path, names: Sequence[str],
                       identifier: str = IDENTIFIER,
                       progress: Callable[[str], None] | None = None,
                       host_cc: bool = False) -> list[tuple[str, Path]]:
    """Compile one native binary per platform (two at a time); ``(arcname, file)`` of each.

    When any platform is cross-compiled, every binary is checked by
    :func:`.platforms.check_binary`; a problem is a RuntimeError naming it.
    """
    jobs = []
    for name in names:
        pl = PLATFORMS[name]
        arc = f"binaries/{pl.folder(fmi_version)}/{identifier}{pl.suffix}"
        jobs.append((name, arc, binaries / name / f"{identifier}{pl.suffix}"))
    say = progress or (lambda _: None)

    def one(job) -> None:
        t0 = time.perf_counter()
        say(f"compiling the {job[0]} binary ({len(jobs)} platform(s), two at a time)")
        compile_library(src, fmi_version, job[2], platform=job[0], host_cc=host_cc)
        say(f"compiled the {job[0]} binary in {time.perf_counter() - t0:.0f} s")

    with ThreadPoolExecutor(2) as pool:
        list(pool.map(one, jobs))
    if any(name != host_platform() for name in names):
        say("checking the binaries' exports and imports (LIEF)")
        problems = [m for name, _, lib in jobs
                    for m in check_binary(lib, name, fmi_version, fmi_headers())]
        if problems:
            raise RuntimeError("the native FMU's binaries fail their checks:\n"
                               + "\n".join(problems))
    return [(arc, lib) for _, arc, lib in jobs]


def stage_sources(p: Params, fmi_version: int, src: Path, model_source: Path | None = None,
                  causality: str = "isotonic",
                  drive: str = "power") -> tuple[list[dict[str, Any]], str]:
    """Write all C sources of one build into ``src``; return the table and the token."""
    src.mkdir(parents=True, exist_ok=True)
    table = native_table(p, causality, drive)
    extra = (model_source.read_bytes() if model_source else b"") + (
        b"" if drive == "power" else drive.encode())
    token = _token(p, fmi_version, extra, causality)
    codegen.generate(p, src, drive, causality)
    (src / "tcpm_vars.h").write_text(_vars_header(table, token, codegen.runtime_params(drive)),
                                     encoding="utf-8")
    (src / "tcpm_config.h").write_text(_config_header(p, table, token, drive),
                                       encoding="utf-8")
    for d in C_DIRS:
        for f in d.glob("*.[ch]"):
            shutil.copy2(f, src / f.name)
    if model_source is not None:
        shutil.copy2(model_source, src / "tcpm_model.c")
    return table, token


def build_native_fmu(out: Path, params: Params | None = None, fmi_version: int = 3,
                     causality: str = "isotonic", *, validate: bool = True,
                     model_source: Path | None = None,
                     platforms: str | Sequence[str] | None = None,
                     drive: str = "power",
                     progress: Callable[[str], None] | None = None,
                     host_cc: bool = False) -> Path:
    """Write the native FMU to ``out`` (FMI ``fmi_version`` 3 or 2) and return its path.

    Parameters
    ----------
    out : Path
        The .fmu file to write.
    params : Params, optional
        The muscle (default :func:`presets.paper_3x3`); its mechanical parameters are compiled
        in.
    fmi_version : int
        3 (Model Exchange + Co-Simulation, FMI 3.0) or 2 (the same, FMI 2.0).
    causality : str
        ``"isotonic"`` (input ``F_load`` [N]) or ``"isometric"`` (input ``length_set`` [m],
        outputs ``force`` [N] and ``stiffness``: :func:`tcp_muscle.model.coil_isometric`),
        model identifier ``TCPMuscle`` or ``TCPMuscleIsometric``.
    model_source : Path, optional
        A replacement of ``cores/native/tcpm_model.c`` (the benchmark's trivial baseline FMU).
    platforms : str or sequence of str, optional
        ``"all"``, or FMI 3.0 platform tuples of :data:`.platforms.PLATFORMS` (default: the
        host's only). Every binary goes into the one FMU; the cross-compiled ones need the
        ``platforms`` extra (``zig cc``, and LIEF, which checks each binary's exports and
        imports).
    drive : str
        The heating input (:data:`.variables.DRIVES`): ``"power"`` (``P_heat`` [W], the
        default), ``"voltage"`` (``V`` [V]) or ``"current"`` (``I`` [A]); the voltage and
        current drives add the outputs ``R`` [Ohm], ``P_heat`` [W] and ``I`` or ``V``.
    host_cc : bool
        Compile this machine's own binary with its C compiler (``$CC``, ``cc``): it then needs
        this machine's C library version or newer. Default False: every Linux binary is
        compiled by ``zig cc`` for glibc 2.17 (as manylinux2014), so it loads on the older
        distributions simulators still run on.
    progress : callable, optional
        Called with one line per stage (each platform's compilation started and done, the
        checks); the first build of a platform by zig also builds zig's C library stubs
        (minutes), so a long build shows where it is.
    """
    check_drive(drive)
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version = {fmi_version!r} is not supported; allowed: 3, 2")
    if causality not in IDENTIFIERS:
        raise ValueError(f"causality = {causality!r} is unknown; allowed: 'isotonic', "
                         "'isometric'")
    p = params if params is not None else presets.paper_3x3()
    if not isinstance(p, Params):
        raise ValueError(f"params must be a tcp_muscle.model.Params, not {type(p).__name__}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ValueError(f"--out {str(out)!r} must end in .fmu")
    names = parse_platforms(platforms)
    with tempfile.TemporaryDirectory(prefix="tcpm_native_") as td:
        src = Path(td) / "sources"
        table, token = stage_sources(p, fmi_version, src, model_source, causality, drive)
        identifier = IDENTIFIERS[causality]
        libs = _compile_platforms(src, fmi_version, Path(td) / "binaries", names, identifier,
                                  progress, host_cc)
        # a source-code FMU too: the C files an importer compiles, in build order
        units = [f for f in SOURCE_UNITS if f != "fmi.c"] + [f"fmi{fmi_version}.c"]
        text = description_text(p, fmi_version, causality)
        if fmi_version == 3:
            md = model_description3(p, table, token, identifier=identifier, description=text)
            (src / "buildDescription.xml").write_bytes(build_description3(identifier, units))
        else:
            md = model_description2(p, table, token, identifier=identifier, description=text,
                                    source_files=units)
        for f in [f for f in src.iterdir() if f.name.startswith("fmi") and f.suffix == ".c"]:
            if f.name not in units:   # the other FMI version's layer
                f.unlink()
        built = Path(td) / out.name
        members: dict[str, bytes | Path] = {"modelDescription.xml": _bytes(md)}
        members.update({arcname: lib for arcname, lib in libs})
        members.update({f"sources/{f.name}": f for f in sorted(src.iterdir())})
        write_archive(built, members)
        validate_and_place(built, out, validate, "the native FMU")
    return out


# ------------------------------------------------------------------ the Python core

#: Module name prefix of the Python core's module in ``resources/`` (a content hash follows).
PY_CORE_PREFIX = "tcp_muscle_core_"
#: Name of the build configuration in ``resources/`` (read by ``cores/python/core.py``).
PY_CONFIG_NAME = "tcp_muscle_fmu.json"


def python_link_flags() -> tuple[str, tuple[str, ...]]:
    """(include directory, linker flags) of the running interpreter's shared libpython.

    Raises
    ------
    RuntimeError
        If only a static libpython exists (Python built without ``--enable-shared``).
    """
    import sysconfig

    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ver = sysconfig.get_config_var("LDVERSION") or sysconfig.get_python_version()
    if not (Path(libdir) / f"libpython{ver}.so").exists():
        raise RuntimeError(
            f"no shared libpython{ver}.so in {libdir!r} (LDLIBRARY="
            f"{sysconfig.get_config_var('LDLIBRARY')!r}). The Python-backed FMU embeds a shared "
            "libpython: use a Python built with --enable-shared (pyenv: "
            "PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install 3.11) or the distribution's "
            "libpython3 package.")
    return sysconfig.get_paths()["include"], (
        f"-L{libdir}", f"-lpython{ver}", f"-Wl,-rpath,{libdir}", "-ldl", "-lpthread", "-lm",
        "-Wl,--no-undefined")


def _python_config_header(table: list[dict[str, Any]], token: str, module: str,
                          drive: str = "power") -> str:
    from tcp_muscle.model.coil import T_MAX, T_MIN

    vr = {r["name"]: i for i, r in enumerate(table)}
    start = {r["name"]: r["start"] for r in table}
    iso = "length_set" in vr
    defs = dict(
        TCPM_TOKEN=_cstr(token), TCPM_T_MIN=_c(T_MIN), TCPM_T_MAX=_c(T_MAX),
        TCPM_START_T=_c(start["T"]), TCPM_START_TAMB=_c(start["T_amb"]),
        TCPM_START_F=_c(start["length_set" if iso else "F_load"]),
        TCPM_T_NOMINAL=_c(next(r["nominal"] for r in table if r["name"] == "T")),
        TCPM_VR_T=str(vr["T"]), TCPM_ISOMETRIC="1" if iso else "0",
        TCPM_NPARAMS=str(sum(r["causality"] == "parameter" for r in table)),
        TCPM_PIDX_R_CONTRACTION=str([r["name"] for r in table
                                     if r["causality"] == "parameter"].index("R_contraction")),
        TCPM_PY_MODULE=_cstr(module),
        **_drive_defs(table, drive),
    )
    lines = ["/* generated by tcp_muscle.fmu_build.core_build: constants of one Python-core "
             "build */", "#ifndef TCPM_CONFIG_H", "#define TCPM_CONFIG_H"]
    lines += [f"#define {k} {v}" for k, v in defs.items()]
    cs = " || ".join(f"(e) == {k}" for k in _CS_DISCARD)
    lines += [f"#define TCPM_CS_STATUS(e) ({cs})", "#endif"]
    return "\n".join(lines) + "\n"


def build_python_fmu(out: Path, params: Params | None = None, causality: str = "isotonic",
                     fmi_version: int = 3, *, validate: bool = True,
                     drive: str = "power") -> Path:
    """Write the Python-backed FMU (FMI layer + Python core) to ``out`` and return its path.

    Parameters
    ----------
    out : Path
        The .fmu file to write.
    params : Params, optional
        Start values of the parameters (default :func:`presets.paper_3x3`); every parameter
        stays settable in the FMU (tunable or fixed, as the variable table says).
    causality : str
        ``"isotonic"`` (input ``F_load``) or ``"isometric"`` (input ``length_set``, output
        ``force``).
    fmi_version : int
        3 (FMI 3.0) or 2 (FMI 2.0); Model Exchange and Co-Simulation either way.
    drive : str
        The heating input: ``"power"`` (``P_heat``), ``"voltage"`` (``V``) or ``"current"``
        (``I``), as :func:`build_native_fmu`.
    """
    check_drive(drive)
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version = {fmi_version!r} is not supported; allowed: 3, 2")
    if causality not in IDENTIFIERS:
        raise ValueError(f"causality = {causality!r} is unknown; allowed: 'isotonic', "
                         "'isometric'")
    p = params if params is not None else presets.paper_3x3()
    if not isinstance(p, Params):
        raise ValueError(f"params must be a tcp_muscle.model.Params, not {type(p).__name__}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ValueError(f"--out {str(out)!r} must end in .fmu")
    import sys

    table = variable_table(p, causality, drive) + event_indicator_rows()
    identifier = IDENTIFIERS[causality]
    bundle = bundle_sources()
    core_py = PYTHON_CORE_DIR / "core.py"
    suffix = content_hash()
    package, module = f"tcp_muscle_{suffix}", f"{PY_CORE_PREFIX}{suffix}"
    c_files = sorted(f for d in (FMI_DIR, PYTHON_CORE_DIR) for f in d.glob("*.[ch]"))
    token_src = {f.name: f.read_bytes() for f in c_files}
    token_src["table"] = json.dumps(table, sort_keys=True, default=str).encode()
    token_src["fmi"] = f"{fmi_version}{suffix}".encode()
    d = digest(token_src)
    token = "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"
    with tempfile.TemporaryDirectory(prefix="tcpm_python_") as td:
        res = Path(td) / "resources"
        (res / package / "model").mkdir(parents=True)
        for rel, data in bundle.items():
            (res / package / rel).write_bytes(data)
        shutil.copy2(core_py, res / f"{module}.py")
        reqs = bundle_requirements(res, package)
        py = f"{sys.version_info.major}.{sys.version_info.minor}"
        mech = "length_set" if causality == "isometric" else "F_load"
        cfg = dict(package=package, causality=causality, drive=drive,
                   thermal_nodes=p.thermal_nodes, requirements=reqs,
                   python=py,
                   nominal_u=next(r["nominal"] for r in table if r["name"] == mech),
                   parameters=[dict(name=r["name"], fmi_type=r["fmi_type"])
                               for r in table if r["causality"] == "parameter"])
        (res / PY_CONFIG_NAME).write_text(json.dumps(cfg, indent=1), encoding="utf-8")
        (res / "requirements.txt").write_text(
            "".join(f"{k}=={v}\n" for k, v in sorted(reqs.items())), encoding="utf-8")
        (res / ENV_FILE).write_text(json.dumps(environment_record(), indent=2) + "\n",
                                    encoding="utf-8")
        src = Path(td) / "sources"
        src.mkdir()
        for f in c_files:
            shutil.copy2(f, src / f.name)
        (src / "tcpm_vars.h").write_text(_vars_header(table, token), encoding="utf-8")
        (src / "tcpm_config.h").write_text(_python_config_header(table, token, module, drive),
                                           encoding="utf-8")
        include, link = python_link_flags()
        platform = "x86_64-linux" if fmi_version == 3 else "linux64"
        lib = Path(td) / f"{identifier}.so"
        compile_library(src, fmi_version, lib, ("tcpm_model.c", "tcpm_core.c", "tcpm_common.c"),
                        (f"-I{include}", *link))
        req_text = ", ".join(f"{k}=={v}" for k, v in sorted(reqs.items()))
        description = (
            f"Twisted-and-coiled polymer muscle (tcp-muscle {tcp_muscle.__version__}, "
            f"{causality}, FMI {fmi_version}.0): lumped thermal ODE for the temperature T plus "
            f"the coil equilibrium. Runs Python code: the host needs CPython {py} with "
            f"{req_text or 'no extra packages'} (resources/requirements.txt); the tcp_muscle "
            f"package (as {package}) is bundled in resources/.")
        ex = default_experiment(p)
        experiment = dict(startTime=repr(ex["start_time"]), stopTime=repr(ex["stop_time"]),
                          tolerance=repr(ex["tolerance"]), stepSize=repr(ex["step_size"]))
        annotations = {"org.tcp-muscle.requirements": json.dumps(
            dict(python=py, packages=reqs, bundled_package=package))}
        md = (model_description3 if fmi_version == 3 else model_description2)(
            p, table, token, identifier=identifier, description=description,
            tool="tcp-muscle Python core (embedded CPython)", experiment=experiment,
            annotations=annotations)
        built = Path(td) / out.name
        members: dict[str, bytes | Path] = {"modelDescription.xml": _bytes(md),
                                            f"binaries/{platform}/{identifier}.so": lib}
        members.update({f"resources/{f.relative_to(res).as_posix()}": f
                        for f in sorted(res.rglob("*"))
                        if f.is_file() and "__pycache__" not in f.parts})
        write_archive(built, members)
        validate_and_place(built, out, validate, "the Python-backed FMU")
    return out
