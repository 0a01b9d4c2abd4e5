"""What every tcp-muscle FMU bundles and how builds are named: the copy of the physics layer
(``tcp_muscle/__init__.py`` and ``model/``), its third-party requirements measured in a fresh
interpreter, the digest of the builder's inputs, and the final validate-and-place step."""

from __future__ import annotations

import hashlib
import inspect
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import tcp_muscle
import tcp_muscle.model

HERE = Path(__file__).resolve().parent
PYTHON_CORE = HERE / "cores" / "python" / "core.py"
IDENTIFIERS = {"isotonic": "TCPMuscle", "isometric": "TCPMuscleIsometric"}
#: file endings of the builder's own inputs (sources, C code, data)
BUILDER_SUFFIXES = (".py", ".c", ".h", ".txt", ".json")


def bundle_sources() -> dict[str, bytes]:
    """Relative path (inside the bundled package) -> bytes of the files to bundle."""
    files = {"__init__.py": Path(inspect.getfile(tcp_muscle)).read_bytes()}
    model_dir = Path(inspect.getfile(tcp_muscle.model)).resolve().parent
    for f in sorted(model_dir.glob("*.py")):
        files[f"model/{f.name}"] = f.read_bytes()
    return files


def digest(files: dict[str, bytes]) -> str:
    """SHA-256 (hex) of named byte strings, in name order: the one hashing scheme of builds."""
    h = hashlib.sha256()
    for name in sorted(files):
        data = files[name]
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def content_hash() -> str:
    """Hash of the Python core's module and the bundled package: the suffix of their module
    names in an FMU's ``resources/``."""
    files = {f"package/{rel}": data for rel, data in bundle_sources().items()}
    files["core.py"] = PYTHON_CORE.read_bytes()
    return digest(files)[:12]


def source_digest() -> str:
    """Hash of everything a build depends on besides its arguments: the bundled package and
    every builder file (Python, the C of the FMI layer and of the cores). A changed builder is
    a new FMU."""
    files = {f"package/{rel}": data for rel, data in bundle_sources().items()}
    for f in sorted(HERE.rglob("*")):
        if f.is_file() and f.suffix in BUILDER_SUFFIXES and "__pycache__" not in f.parts:
            files[f"fmu_build/{f.relative_to(HERE).as_posix()}"] = f.read_bytes()
    return digest(files)


_REQ_PROBE = r"""
import importlib.metadata as md, importlib.util, json, pkgutil, sys
name, init, direct = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
spec = importlib.util.spec_from_file_location(name, init,
                                              submodule_search_locations=[init[:-12]])
mod = importlib.util.module_from_spec(spec); sys.modules[name] = mod; spec.loader.exec_module(mod)
importlib.import_module(name + ".model")
for m in pkgutil.iter_modules([init[:-12] + "/model"]):
    importlib.import_module(name + ".model." + m.name)
for extra in sys.argv[4:]:   # what the model core imports itself
    importlib.import_module(extra)
dists = md.packages_distributions()
out = {}
for t in direct:
    for d in dists.get(t, []):
        out[d] = md.version(d)
print(json.dumps(out))
"""


def source_imports(source: str | bytes) -> set[str]:
    """The absolute imports anywhere in a Python source (module level or inside functions),
    outside the standard library and the tcp_muscle package."""
    import ast

    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.add(node.module)
    return {m for m in found if m.split(".")[0] not in sys.stdlib_module_names
            and m.split(".")[0] != "tcp_muscle"}


def core_imports(core: Path = PYTHON_CORE) -> list[str]:
    """The third-party modules the Python model core imports itself (:func:`source_imports`)."""
    return sorted(source_imports(core.read_bytes()))


def bundle_requirements(stage: Path, package: str) -> dict[str, str]:
    """Third-party distributions (name -> version) of what the bundled model (every module of
    it) and the Python model core import by name, checked by importing all of it in a fresh
    interpreter. Their own dependencies follow from pip's resolution; an optional import deep
    inside one of them is not a requirement. Measured once per process and set of sources."""
    sources = {rel: data for rel, data in bundle_sources().items() if rel.endswith(".py")}
    key = digest({**sources, "core.py": PYTHON_CORE.read_bytes()})
    if key not in _REQUIREMENTS:
        tops = {m.split(".")[0] for m in core_imports()}
        for data in sources.values():
            tops |= {m.split(".")[0] for m in source_imports(data)}
        r = subprocess.run([sys.executable, "-I", "-c", _REQ_PROBE, package,
                            str(stage / package / "__init__.py"), json.dumps(sorted(tops)),
                            *core_imports()], capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError("could not import the bundled model to list its requirements:"
                               f"\n{r.stderr.strip()}")
        _REQUIREMENTS[key] = json.loads(r.stdout.strip().splitlines()[-1])
    return dict(_REQUIREMENTS[key])


_REQUIREMENTS: dict[str, dict[str, str]] = {}


#: the time stamp of every FMU member (the zip format's earliest): builds are byte-identical
ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_archive(path: Path, members: dict[str, bytes | Path]) -> Path:
    """Write the FMU archive ``path`` from ``members`` (archive name -> bytes or a file),
    reproducibly: ``modelDescription.xml`` first, then the names in sorted order, every member
    with the time stamp :data:`ZIP_EPOCH`, Unix permissions 0644 (0755 for binaries) and
    deflate level 9, so two builds of the same inputs are the same bytes."""
    names = sorted(members, key=lambda n: (n != "modelDescription.xml", n))
    with zipfile.ZipFile(path, "w") as z:
        for name in names:
            data = members[name]
            blob = data.read_bytes() if isinstance(data, Path) else data
            info = zipfile.ZipInfo(name, date_time=ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3    # Unix: the permissions below are read as such
            mode = 0o755 if name.startswith("binaries/") else 0o644
            info.external_attr = (0o100000 | mode) << 16
            z.writestr(info, blob, compresslevel=9)
    return path


def validate_and_place(built: Path, out: Path, validate: bool = True,
                       what: str = "the FMU") -> Path:
    """Check ``built`` with fmpy's ``validate_fmu`` (when ``validate``), then move it to ``out``.

    Raises
    ------
    RuntimeError
        The FMU does not validate; the message lists fmpy's problems.
    """
    if validate:
        from fmpy.validation import validate_fmu

        problems = validate_fmu(str(built))
        if problems:
            raise RuntimeError(f"{what} does not validate:\n" + "\n".join(problems))
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(built), str(out))
    return out
