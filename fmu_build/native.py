"""Crash-safe, C-host-loadable rebuild of the pythonfmu3 export binary.

pythonfmu3 0.3.4 ships a Linux binary that is not linked against libpython (a non-Python host
cannot load it), that crashes the host when the slave's Python code raises, and that breaks
the FMI 3.0 contract in several places (see ``docs/fmu-native.md``). This module compiles the
C++ sources shipped inside the pythonfmu3 wheel with two patches applied by GNU ``patch``
(``--fuzz=0``, so a patch that does not match exactly fails):

* ``patches/0001-pythonfmu3-generic-fixes.patch``: fixes of pythonfmu3 itself, independent of
  this project (could be offered upstream);
* ``patches/0002-tcp-muscle-environment.patch``: the project-specific environment discovery
  for an embedded interpreter (``TCP_MUSCLE_PYTHONHOME`` / ``TCP_MUSCLE_PYTHONPATH``).

The result is linked against the running interpreter's shared libpython and installed into
built FMUs with a record of the Python environment (``resources/tcp_muscle_python.json``).
The patches apply to exactly :data:`PYTHONFMU3_VERSION` (pinned in ``pyproject.toml``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

__all__ = ["ENV_FILE", "PATCHES", "PYTHONFMU3_VERSION", "TOKEN_FILE", "apply_patches",
           "build_binary", "environment_record", "install_binary"]

#: Name of the environment file written into an FMU's ``resources/``.
ENV_FILE = "tcp_muscle_python.json"
#: The instantiationToken, copied into ``resources/`` for the binary's check (importers such as
#: fmpy extract only ``binaries/`` and ``resources/``, not ``modelDescription.xml``).
TOKEN_FILE = "instantiationToken.txt"

#: The pythonfmu3 release the patches apply to (pinned in pyproject.toml).
PYTHONFMU3_VERSION = "0.3.4"
#: Applied in this order: the generic pythonfmu3 fixes, then the project's environment code.
PATCHES = tuple(Path(__file__).with_name("patches") / name for name in (
    "0001-pythonfmu3-generic-fixes.patch", "0002-tcp-muscle-environment.patch"))
_SOURCES = ("cppfmu/cppfmu_cs.cpp", "cppfmu/fmi_functions.cpp", "pythonfmu/PySlaveInstance.cpp")
# Warnings on and fatal, except two kinds that belong to upstream's interface: unused parameters
# of the FMI functions pythonfmu3 does not implement (the signatures are the standard's) and
# Py_SetProgramName, deprecated since Python 3.11 (its PyConfig replacement is a larger change).
#: Compiler flags of the patched binary.
CXXFLAGS = ("-std=c++17", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror",
            "-Wno-unused-parameter", "-Wno-deprecated-declarations")
_BUILD_REVISION = "2"  # bump when the compile/link recipe below changes


def _upstream_src() -> Path:
    import importlib.metadata

    import pythonfmu3

    version = importlib.metadata.version("pythonfmu3")
    if version != PYTHONFMU3_VERSION:
        raise RuntimeError(f"pythonfmu3 {version} is installed, but the binary patches apply to "
                           f"pythonfmu3 {PYTHONFMU3_VERSION} only: pip install "
                           f"pythonfmu3=={PYTHONFMU3_VERSION}")
    src = Path(pythonfmu3.__file__).parent / "pythonfmu-export" / "src"
    if not src.is_dir():
        raise RuntimeError(f"pythonfmu3 export sources not found at {src}")
    return src


def _libpython() -> tuple[str, str]:
    """Return ``(libdir, link name)`` of the running interpreter's shared libpython.

    Raises
    ------
    RuntimeError
        If only a static libpython exists (Python built without ``--enable-shared``).
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ver = sysconfig.get_config_var("LDVERSION") or sysconfig.get_python_version()
    name = f"libpython{ver}.so"
    if not (Path(libdir) / name).exists():
        raise RuntimeError(
            f"no shared {name} in {libdir!r} (LDLIBRARY="
            f"{sysconfig.get_config_var('LDLIBRARY')!r}). A C host needs a shared libpython: "
            "use a Python built with --enable-shared (pyenv: "
            "PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install 3.11) or the distribution's "
            "libpython3.11 package."
        )
    return libdir, f"python{ver}"


def apply_patches(src_dir: Path, patches: tuple[Path, ...] = PATCHES) -> None:
    """Apply the unified diffs with GNU ``patch -p1 --fuzz=0`` in ``src_dir``, in order.

    Raises
    ------
    RuntimeError
        If ``patch`` is not installed or a hunk does not apply exactly.
    """
    tool = shutil.which("patch")
    if tool is None:
        raise RuntimeError("the GNU 'patch' tool is needed to build the FMU binary "
                           "(Debian/Ubuntu: apt-get install patch)")
    for patch in patches:
        res = subprocess.run([tool, "-p1", "--fuzz=0", "--forward", "--batch",
                              "--no-backup-if-mismatch", "-d", str(src_dir), "-i", str(patch)],
                             capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"{patch.name} does not apply to pythonfmu3 "
                               f"{PYTHONFMU3_VERSION}'s sources:\n{res.stdout}{res.stderr}")


def _cache_key(src: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in src.rglob("*") if p.is_file()):
        h.update(f.relative_to(src).as_posix().encode() + b"\0" + f.read_bytes())
    for patch in PATCHES:
        h.update(patch.read_bytes())
    h.update(f"{sys.version}|{sys.base_prefix}|{CXXFLAGS}|{_BUILD_REVISION}".encode())
    return h.hexdigest()[:16]


def build_binary(build_dir: Path | None = None) -> Path:
    """Compile the patched pythonfmu3 binary, or return the cached one.

    Parameters
    ----------
    build_dir : Path, optional
        Cache directory; default ``$XDG_CACHE_HOME/tcp_muscle/native`` (``~/.cache/...``).
        A build is reused when the hash of the upstream sources, the patch and the
        Python version is unchanged.

    Returns
    -------
    Path
        The patched shared library, linked against this interpreter's libpython.

    Raises
    ------
    RuntimeError
        If libpython is not available as a shared library or compilation fails.
    """
    src = _upstream_src()
    if build_dir is None:
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        build_dir = cache / "tcp_muscle" / "native"
    build_dir = Path(build_dir)
    out = build_dir / f"pythonfmu3-tcp-{_cache_key(src)}.so"
    if out.exists():
        return out
    libdir, libname = _libpython()
    build_dir.mkdir(parents=True, exist_ok=True)
    cxx = os.environ.get("CXX", "c++")
    include = sysconfig.get_paths()["include"]
    with tempfile.TemporaryDirectory(dir=build_dir) as tmp:
        work = Path(tmp) / "src"
        shutil.copytree(src, work)
        apply_patches(work)

        def compile_one(rel: str) -> Path:
            obj = Path(tmp) / (Path(rel).stem + ".o")
            _run(
                [
                    cxx,
                    *CXXFLAGS,
                    f"-I{work}",
                    f"-I{include}",
                    "-c",
                    str(work / rel),
                    "-o",
                    str(obj),
                ]
            )
            return obj

        with ThreadPoolExecutor(len(_SOURCES)) as pool:
            objs = list(pool.map(compile_one, _SOURCES))
        lib = Path(tmp) / "out.so"
        _run(
            [
                cxx,
                "-shared",
                "-o",
                str(lib),
                *map(str, objs),
                f"-L{libdir}",
                f"-l{libname}",
                f"-Wl,-rpath,{libdir}",
                "-ldl",
                "-lpthread",
                "-Wl,--no-undefined",
            ]
        )
        os.replace(lib, out)  # atomic: concurrent builders never see a partial file
    return out


def _run(cmd: list[str]) -> None:
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"command failed ({res.returncode}): {' '.join(cmd)}\n{res.stderr}")


def environment_record() -> dict:
    """Describe the running Python environment for an embedded interpreter.

    Returns
    -------
    dict
        ``executable`` (its directory locates a venv's ``pyvenv.cfg``), ``prefix``,
        ``base_prefix``, ``python_version``, ``site_packages`` and ``libpython``.
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    paths = [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]
    return {
        "format": 1,
        "python_version": sys.version.split()[0],
        "executable": sys.executable,
        "prefix": sys.prefix,
        "base_prefix": sys.base_prefix,
        "site_packages": list(dict.fromkeys(paths)),
        "libpython": str(Path(libdir) / (sysconfig.get_config_var("INSTSONAME") or "")),
    }


def install_binary(fmu_path: Path, model_identifier: str) -> None:
    """Put the patched binary and the environment file into a built FMU.

    Replaces ``binaries/x86_64-linux/<model_identifier>.so``, removes the binaries of every
    other platform (pythonfmu3's unpatched ones: the FMU claims only the platform it carries the
    patched binary for), writes ``resources/tcp_muscle_python.json`` (see
    :func:`environment_record`) and ``resources/instantiationToken.txt`` (the token the binary
    checks at instantiation).

    Parameters
    ----------
    fmu_path : Path
        An FMU zip built by pythonfmu3; rewritten in place.
    model_identifier : str
        The FMU's ``modelIdentifier``.
    """
    fmu_path = Path(fmu_path)
    binary = build_binary()
    so_name = f"binaries/x86_64-linux/{model_identifier}.so"
    env_name = f"resources/{ENV_FILE}"
    token_name = f"resources/{TOKEN_FILE}"
    tmp = fmu_path.with_name(fmu_path.name + ".tmp")
    with zipfile.ZipFile(fmu_path) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        md = zin.read("modelDescription.xml").decode("utf-8")
        token = re.search(r'instantiationToken\s*=\s*"([^"]*)"', md)
        if token is None:
            raise RuntimeError(f"{fmu_path}: modelDescription.xml has no instantiationToken")
        for item in zin.infolist():
            if item.filename in (so_name, env_name, token_name):
                continue
            if item.filename.startswith(("binaries/", "sources/")):
                # other platforms carry pythonfmu3's unpatched binary, and sources/ holds the
                # unpatched sources: both dropped (the FMU carries what it was tested with)
                continue
            zout.writestr(item, zin.read(item.filename))
        zout.write(binary, so_name)
        zout.writestr(env_name, json.dumps(environment_record(), indent=2) + "\n")
        zout.writestr(token_name, token.group(1) + "\n")
    os.replace(tmp, fmu_path)
