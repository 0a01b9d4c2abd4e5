"""Reproducible, portable FMUs: two builds of the same sources and parameters are the same bytes
(fixed member time stamps, order and permissions; no temporary build path inside a binary), and
the Linux binary targets glibc 2.17 (the macOS install names: tests/test_native_platforms.py)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from tcp_muscle.fmu_build.build import build_fmu
from tcp_muscle.fmu_build.bundle import ZIP_EPOCH
from tcp_muscle.fmu_build.core_build import build_native_fmu


def _two(backend: str, tmp_path: Path) -> tuple[bytes, bytes, Path]:
    """The run's shared build (built earlier, or now) and a fresh one, seconds apart at least
    (a build takes longer than the 2 s resolution of a zip time stamp)."""
    from tests.fixtures.fmu_builds import built

    a = built(backend)
    b = (build_fmu(tmp_path / "M.fmu") if backend == "python"
         else build_native_fmu(tmp_path / "M.fmu"))
    return a.read_bytes(), Path(b).read_bytes(), a


def _members_are_normalised(fmu: Path) -> None:
    with zipfile.ZipFile(fmu) as z:
        infos = z.infolist()
    names = [i.filename for i in infos]
    assert names[0] == "modelDescription.xml" and names[1:] == sorted(names[1:])
    assert {i.date_time for i in infos} == {ZIP_EPOCH}
    assert {(i.external_attr >> 16) & 0o777 for i in infos} <= {0o644, 0o755}


@pytest.mark.parametrize("backend", ["python", "native"])
def test_two_builds_are_byte_identical(tmp_path, backend, monkeypatch):
    # the second build compiles afresh (not a copy from the binary cache)
    monkeypatch.setenv("TCPM_BUILD_CACHE", "0")
    a, b, fmu = _two(backend, tmp_path)
    assert a == b
    _members_are_normalised(fmu)
    with zipfile.ZipFile(fmu) as z:
        binaries = [z.read(n) for n in z.namelist() if n.startswith("binaries/")]
    # no temporary folder of a build (tcpm_python_*, tcpm_native_*) inside a binary
    assert binaries and not any(b"tcpm_python_" in x or b"tcpm_native_" in x
                                for x in binaries)


def _glibc_versions(so: bytes) -> set[tuple[int, ...]]:
    import lief

    binary = lief.parse(list(so))
    return {tuple(int(x) for x in a.name.removeprefix("GLIBC_").split("."))
            for r in binary.symbols_version_requirement for a in r.get_auxiliary_symbols()
            if a.name.startswith("GLIBC_")}


def test_linux_binary_targets_glibc_2_17_unless_host_cc_is_asked(tmp_path):
    from tests.fixtures.fmu_builds import built

    default = built("native")                    # the build every native test runs
    with zipfile.ZipFile(default) as z:
        so = z.read("binaries/x86_64-linux/TCPMuscle.so")
    versions = _glibc_versions(so)
    assert versions and max(versions) <= (2, 17), sorted(versions)
    # --host-cc: this machine's compiler, linked against this machine's C library
    host = build_native_fmu(tmp_path / "H.fmu", validate=False, host_cc=True)
    with zipfile.ZipFile(host) as z:
        assert z.read("binaries/x86_64-linux/TCPMuscle.so") != so
