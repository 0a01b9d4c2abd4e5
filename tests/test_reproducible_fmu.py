"""Reproducible FMUs: two builds of the same sources and parameters are the same bytes (fixed
member time stamps, order and permissions; no temporary build path inside a binary), and the
macOS binaries' install names are their own file names."""

from __future__ import annotations

import time
import zipfile
from pathlib import Path

import pytest

from tcp_muscle.fmu_build.build import build_fmu
from tcp_muscle.fmu_build.bundle import ZIP_EPOCH
from tcp_muscle.fmu_build.core_build import build_native_fmu


def _two(build, tmp_path: Path) -> tuple[bytes, bytes, Path]:
    a = build(tmp_path / "a" / "M.fmu")
    time.sleep(2.1)          # a zip time stamp has a resolution of 2 s
    b = build(tmp_path / "b" / "M.fmu")
    return Path(a).read_bytes(), Path(b).read_bytes(), Path(a)


def _members_are_normalised(fmu: Path) -> None:
    with zipfile.ZipFile(fmu) as z:
        infos = z.infolist()
    names = [i.filename for i in infos]
    assert names[0] == "modelDescription.xml" and names[1:] == sorted(names[1:])
    assert {i.date_time for i in infos} == {ZIP_EPOCH}
    assert {(i.external_attr >> 16) & 0o777 for i in infos} <= {0o644, 0o755}


@pytest.mark.parametrize("backend", ["python", "native"])
def test_two_builds_are_byte_identical(tmp_path, backend):
    build = ((lambda out: build_fmu(out, validate=False)) if backend == "python"
             else (lambda out: build_native_fmu(out, validate=False)))
    a, b, fmu = _two(build, tmp_path)
    assert a == b
    _members_are_normalised(fmu)
    with zipfile.ZipFile(fmu) as z:
        binaries = [z.read(n) for n in z.namelist() if n.startswith("binaries/")]
    assert binaries and not any(str(tmp_path).encode() in x or b"tcpm_" in x for x in binaries)


def test_macos_install_names_are_the_binaries_own(tmp_path):
    import lief

    fmu = build_native_fmu(tmp_path / "M.fmu", validate=False,
                           platforms="x86_64-darwin,aarch64-darwin")
    with zipfile.ZipFile(fmu) as z:
        dylibs = {n: z.read(n) for n in z.namelist() if n.endswith(".dylib")}
    assert len(dylibs) == 2
    for name, data in dylibs.items():
        binary = lief.parse(list(data))
        lib = binary.get(lief.MachO.LoadCommand.TYPE.ID_DYLIB)
        assert lib.name == f"@rpath/{Path(name).name}", (name, lib.name)
        assert b"/tmp" not in data and b"tcpm_native_" not in data
