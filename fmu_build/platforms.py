"""The platforms of the native FMU: cross-compilation by ``zig cc`` and checks of each binary.

The host's own binary is compiled by the system C compiler (the default build needs nothing
else); every other platform by ``zig cc`` from the ``ziglang`` package (``pip install
"tcp-muscle[platforms]"``), a clang that targets Linux, Windows and macOS from any host with
no SDK: it brings its own glibc stubs, mingw-w64 import libraries and macOS libSystem stubs.

Each binary is checked after it is compiled (:func:`check_binary`, reading the file with
LIEF): its format and architecture, that it exports exactly the FMI functions of its FMI
version, and that it needs only the platform's system C library: libc and libm on Linux, the
Universal C Runtime (``api-ms-win-crt-*.dll``) and ``KERNEL32.dll`` on Windows, libSystem on
macOS.
"""

from __future__ import annotations

import hashlib
import os
import platform as _platform
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .cache_dir import default_cache_dir

__all__ = ["PLATFORMS", "Platform", "check_binary", "compile_for", "exported_functions",
           "fmi_functions", "host_platform", "imported_libraries", "parse_platforms"]


@dataclass(frozen=True)
class Platform:
    """One binary platform of an FMU.

    Attributes
    ----------
    name : str
        FMI 3.0 platform tuple (the ``binaries/`` folder of an FMI 3.0 FMU).
    fmi2 : str
        The folder of an FMI 2.0 FMU (``linux64``, ``win64``, ``darwin64``; FMI 2.0.4 takes the
        FMI 3.0 tuple for platforms that have no FMI 2.0 name).
    zig_target : str
        ``zig cc -target`` (with the oldest C library version it links against).
    suffix : str
        File suffix of a shared library there.
    """

    name: str
    fmi2: str
    zig_target: str
    suffix: str

    def folder(self, fmi_version: int) -> str:
        """The ``binaries/`` sub-folder for FMI ``fmi_version``."""
        return self.name if fmi_version == 3 else self.fmi2


#: Every platform the native FMU is built for, in the order of ``--platforms all``.
PLATFORMS: dict[str, Platform] = {p.name: p for p in (
    Platform("x86_64-linux", "linux64", "x86_64-linux-gnu.2.17", ".so"),
    Platform("aarch64-linux", "aarch64-linux", "aarch64-linux-gnu.2.17", ".so"),
    Platform("x86_64-windows", "win64", "x86_64-windows-gnu", ".dll"),
    Platform("x86_64-darwin", "darwin64", "x86_64-macos.10.13", ".dylib"),
    Platform("aarch64-darwin", "aarch64-darwin", "aarch64-macos.11.0", ".dylib"),
)}

#: What each platform's binary may import: its system C library, nothing else.
_ALLOWED_IMPORTS = {
    "linux": re.compile(r"^(libc\.so\.6|libm\.so\.6|ld-linux[-\w.]*\.so\.\d)$"),
    "windows": re.compile(r"^(api-ms-win-crt-[a-z]+-l1-1-0\.dll|kernel32\.dll)$", re.I),
    "darwin": re.compile(r"^/usr/lib/libSystem\.B\.dylib$"),
}
#: symbols every Mach-O dylib defines (the linker's), not functions of the FMU
_MACHO_LINKER_SYMBOLS = {"__mh_dylib_header", "___dso_handle"}


def host_platform() -> str | None:
    """The FMI 3.0 platform tuple of this machine, or None if it is none of :data:`PLATFORMS`."""
    machine = _platform.machine().lower()
    arch = {"amd64": "x86_64", "x86_64": "x86_64", "arm64": "aarch64",
            "aarch64": "aarch64"}.get(machine)
    system = {"linux": "linux", "win32": "windows", "darwin": "darwin"}.get(sys.platform)
    name = f"{arch}-{system}"
    return name if name in PLATFORMS else None


def parse_platforms(spec: str | Sequence[str] | None) -> tuple[str, ...]:
    """The platforms named by ``--platforms``: ``None`` (the host), ``"all"`` or a list.

    Raises
    ------
    ValueError
        Naming an unknown platform and the allowed ones, or an empty list.
    """
    allowed = ", ".join(PLATFORMS)
    if spec is None:
        host = host_platform()
        if host is None:
            raise ValueError(f"this machine ({_platform.machine()}, {sys.platform}) is none of "
                             f"the native FMU's platforms; pass --platforms from: {allowed}")
        return (host,)
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    names = [n.strip() for n in names if n.strip()]
    if names == ["all"]:
        return tuple(PLATFORMS)
    if not names:
        raise ValueError(f"--platforms {spec!r} names no platform; allowed: all, or a "
                         f"comma-separated list of {allowed}")
    for n in names:
        if n not in PLATFORMS:
            raise ValueError(f"--platforms: unknown platform {n!r}; allowed: all, or a "
                             f"comma-separated list of {allowed}")
    return tuple(dict.fromkeys(names))


def zig_cc() -> list[str]:
    """The command of ``zig cc`` from the ``ziglang`` package.

    Raises
    ------
    RuntimeError
        If ``ziglang`` is not installed (with the command that installs it).
    """
    try:
        import ziglang  # noqa: F401
    except ImportError:
        raise RuntimeError("cross-compiling the native FMU needs zig: pip install "
                           "\"tcp-muscle[platforms]\" (the 'ziglang' package)") from None
    return [sys.executable, "-m", "ziglang", "cc"]


def compile_for(name: str, sources: Sequence[Path], include_dirs: Sequence[Path], out: Path,
                libs: Sequence[str] = (), host_cc: bool = True) -> Path:
    """Compile C ``sources`` into the shared library ``out`` for platform ``name``.

    The host platform uses the system compiler (``$CC``, ``cc``) when ``host_cc``; every other
    platform, and the host's without ``host_cc``, ``zig cc`` for the platform's
    :attr:`Platform.zig_target` (on Linux glibc 2.17, whatever the host's glibc).
    ``libs``: extra flags at the end of the command (include and link flags of libraries).
    Returns ``out``.

    Raises
    ------
    RuntimeError
        If no compiler is available or compilation fails (with the compiler's messages).
    """
    p = PLATFORMS[name]
    # -fno-math-errno: sqrt compiles to the bare instruction (no errno branch on the critical
    # path of the heat loss); it changes no floating-point value, unlike -ffast-math or
    # -march, which are never used (the binaries must give the same results everywhere)
    # reproducible: the compiler runs in the sources' folder with their bare names, so no
    # temporary build path enters a binary (ELF file symbols); a Mach-O install name is the
    # binary's own file name, not the path it was linked at
    sources = [Path(s).resolve() for s in sources]
    cwd = sources[0].parent if len({s.parent for s in sources}) == 1 else None
    names = [s.name if cwd is not None else str(s) for s in sources]
    out = Path(out).resolve()
    common = ["-std=gnu11", "-O2", "-fno-math-errno", "-shared", "-fvisibility=hidden", "-Wall",
              "-Wno-unused-parameter", "-Wno-unused-variable", "-Wno-unused-but-set-variable",
              *(f"-I{Path(d).resolve()}" for d in include_dirs), *names, "-o", str(out)]
    if p.name.endswith("-darwin"):
        common.append(f"-Wl,-install_name,@rpath/{out.name}")
    if name == host_platform() and host_cc:
        cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        if not cc:
            raise RuntimeError("no C compiler found (install cc/gcc, or set CC): the native "
                               "backend compiles its binary at build time")
        cmd = [cc, "-fPIC", *common, *libs, "-lm"]
    else:
        cmd = [*zig_cc(), "-target", p.zig_target, "-s", *common, *libs]
        if p.name.endswith("-linux"):
            cmd += ["-fPIC", "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)
    cached = _cache_entry(cmd, sources, out)
    if cached is not None and cached.is_file():
        shutil.copyfile(cached, out)
        os.chmod(out, 0o755)
        return out
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=cwd)
    if r.returncode != 0:
        raise RuntimeError(f"compiling the native FMU for {name} failed ({' '.join(cmd)}):\n"
                           f"{r.stderr}")
    for extra in (".pdb", ".lib"):   # zig's debug database and import library: not shipped
        out.with_suffix(extra).unlink(missing_ok=True)
    if cached is not None:
        try:
            _store(out, cached)
        except OSError:     # a cache that cannot be written only costs the next compilation
            pass
    return out


#: ``TCPM_BUILD_CACHE=0`` compiles every binary afresh (the binary cache is on otherwise)
BUILD_CACHE_ENV = "TCPM_BUILD_CACHE"
_COMPILERS: dict[tuple[str, ...], str] = {}


def _compiler_identity(compiler: tuple[str, ...]) -> str:
    """The compiler's command and ``--version`` text (once per process)."""
    if compiler not in _COMPILERS:
        r = subprocess.run([*compiler, "--version"], capture_output=True, text=True,
                           timeout=120)
        _COMPILERS[compiler] = " ".join(compiler) + "\0" + r.stdout + r.stderr
    return _COMPILERS[compiler]


def _cache_entry(cmd: list[str], sources: Sequence[Path], out: Path) -> Path | None:
    """Where the binary of ``cmd`` is cached, or None when the cache is off.

    Content-addressed: the key hashes the compiler (its ``--version``), every argument of the
    command with the output by its name, each include folder's ``.h``/``.c`` files and each
    file named on the command line (sources, object files) by name and contents. Compilation
    is deterministic (the binaries are reproducible), so a cached binary is the one the
    command would write."""
    if os.environ.get(BUILD_CACHE_ENV, "1").strip().lower() in ("0", "no", "off", "false"):
        return None
    source_names = {str(s): s for s in sources} | {s.name: s for s in sources}
    n_compiler = 1 if cmd[0] != sys.executable else 4    # cc, or python -m ziglang cc
    h = hashlib.sha256(b"tcpm-binary-1\0")
    h.update(_compiler_identity(tuple(cmd[:n_compiler])).encode())
    for arg in cmd[n_compiler:]:
        if arg == str(out):
            h.update(b"\0out\0" + out.name.encode())
        elif arg.startswith("-I") and Path(arg[2:]).is_dir():
            h.update(b"\0inc\0" + Path(arg[2:]).name.encode())
            for f in sorted(Path(arg[2:]).iterdir()):
                if f.suffix in (".h", ".c") and f.is_file():
                    h.update(b"\0" + f.name.encode() + b"\0" + f.read_bytes())
        elif arg in source_names:
            f = source_names[arg]
            h.update(b"\0src\0" + f.name.encode() + b"\0" + f.read_bytes())
        elif not arg.startswith("-") and Path(arg).is_file():
            h.update(b"\0file\0" + Path(arg).name.encode() + b"\0" + Path(arg).read_bytes())
        else:
            h.update(b"\0arg\0" + arg.encode())
    return default_cache_dir() / "bin" / h.hexdigest()[:32] / out.name


def _store(built: Path, entry: Path) -> None:
    """Copy ``built`` into the cache at ``entry`` (atomically: concurrent builders of the same
    binary leave one complete file)."""
    entry.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=entry.parent, prefix=".bin_")
    os.close(fd)
    try:
        shutil.copyfile(built, tmp)
        os.replace(tmp, entry)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def fmi_functions(fmi_version: int, header_dir: Path) -> set[str]:
    """The names of the FMI functions an FMU exports, read from ``fmi{2,3}Functions.h``."""
    text = (Path(header_dir) / f"fmi{fmi_version}Functions.h").read_text(encoding="utf-8")
    names = set(re.findall(rf"FMI{fmi_version}_Export\s+fmi{fmi_version}\w+TYPE\s+"
                           rf"(fmi{fmi_version}\w+)\s*;", text))
    if not names:
        raise RuntimeError(f"no FMI {fmi_version} functions found in {header_dir}")
    return names


def _parse(path: Path):
    import lief

    lief.logging.disable()
    b = lief.parse(str(path))
    if b is None:
        raise RuntimeError(f"{path}: not an ELF, PE or Mach-O file")
    return b


def _text(name: str | bytes) -> str:
    return name.decode("utf-8", "replace") if isinstance(name, bytes) else name


def exported_functions(path: Path) -> set[str]:
    """The names a shared library exports (Mach-O's leading underscore removed)."""
    import lief

    b = _parse(path)
    if isinstance(b, lief.PE.Binary):
        exp = b.get_export()
        return {_text(e.name) for e in exp.entries} if exp else set()
    if isinstance(b, lief.MachO.Binary):
        names = {_text(s.name) for s in b.exported_symbols} - _MACHO_LINKER_SYMBOLS
        return {n[1:] if n.startswith("_") else n for n in names}
    return {_text(s.name) for s in b.dynamic_symbols if s.exported}


def imported_libraries(path: Path) -> list[str]:
    """The shared libraries (DLLs, dylibs) a binary needs, in the order it names them."""
    import lief

    b = _parse(path)
    if isinstance(b, lief.PE.Binary):
        return [_text(i.name) for i in b.imports]
    if isinstance(b, lief.MachO.Binary):
        return [_text(lib.name) for lib in b.libraries
                if lib.command != lief.MachO.LoadCommand.TYPE.ID_DYLIB]
    return [_text(n) for n in b.libraries]


def binary_kind(path: Path) -> tuple[str, str]:
    """``(format, architecture)`` of a binary: ELF, PE or MachO; x86_64 or aarch64."""
    import lief

    b = _parse(path)
    if isinstance(b, lief.PE.Binary):
        arch = {lief.PE.Header.MACHINE_TYPES.AMD64: "x86_64",
                lief.PE.Header.MACHINE_TYPES.ARM64: "aarch64"}.get(b.header.machine, "other")
        return "PE", arch
    if isinstance(b, lief.MachO.Binary):
        arch = {lief.MachO.Header.CPU_TYPE.X86_64: "x86_64",
                lief.MachO.Header.CPU_TYPE.ARM64: "aarch64"}.get(b.header.cpu_type, "other")
        return "MachO", arch
    arch = {lief.ELF.ARCH.X86_64: "x86_64",
            lief.ELF.ARCH.AARCH64: "aarch64"}.get(b.header.machine_type, "other")
    return "ELF", arch


def check_binary(path: Path, name: str, fmi_version: int, header_dir: Path) -> list[str]:
    """Problems of the binary ``path`` built for platform ``name`` (empty when it is right).

    Checks the file format and architecture, that the exports are exactly the FMI
    ``fmi_version`` functions, and that it imports only the platform's system C library.
    """
    arch, system = name.split("-")
    fmt_expected = {"linux": "ELF", "windows": "PE", "darwin": "MachO"}[system]
    problems = []
    fmt, got_arch = binary_kind(path)
    if (fmt, got_arch) != (fmt_expected, arch):
        problems.append(f"{path.name}: a {fmt} {got_arch} binary, expected {fmt_expected} "
                        f"{arch} for {name}")
    want = fmi_functions(fmi_version, header_dir)
    got = exported_functions(path)
    if got != want:
        extra, missing = sorted(got - want), sorted(want - got)
        problems.append(f"{path.name} ({name}): exports differ from the FMI {fmi_version} "
                        f"functions: extra {extra[:8]}, missing {missing[:8]}")
    bad = [lib for lib in imported_libraries(path) if not _ALLOWED_IMPORTS[system].match(lib)]
    if bad:
        problems.append(f"{path.name} ({name}): imports {bad}, beyond the system C library")
    return problems
