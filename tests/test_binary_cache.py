"""The cache of compiled binaries (``fmu_build.platforms.compile_for``): a second compilation of
the same command, sources and headers copies the cached binary; any change of a source, a
header of an include folder, a flag or an object file compiles afresh; ``TCPM_BUILD_CACHE=0``
turns it off."""

from __future__ import annotations

from pathlib import Path

import pytest

from tcp_muscle.fmu_build import platforms
from tcp_muscle.fmu_build.platforms import compile_for, host_platform


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "cache"
    monkeypatch.setenv("TCP_MUSCLE_CACHE", str(d))
    monkeypatch.delenv(platforms.BUILD_CACHE_ENV, raising=False)
    return d


def _sources(root: Path, value: str = "2.0", header: str = "1.0") -> tuple[Path, Path]:
    src = root / "src"
    inc = root / "inc"
    src.mkdir(parents=True, exist_ok=True)
    inc.mkdir(parents=True, exist_ok=True)
    (inc / "k.h").write_text(f"#define K {header}\n")
    (src / "f.c").write_text(f'#include "k.h"\n__attribute__((visibility("default"))) '
                             f"double f(double x) {{ return K * x * {value}; }}\n")
    return src / "f.c", inc


def _entries(cache: Path) -> list[Path]:
    return sorted((cache / "bin").glob("*/*")) if (cache / "bin").is_dir() else []


def test_the_same_compilation_is_taken_from_the_cache(cache, tmp_path):
    src, inc = _sources(tmp_path)
    a = compile_for(host_platform(), [src], [inc], tmp_path / "a" / "f.so")
    (entry,) = _entries(cache)
    assert entry.read_bytes() == a.read_bytes()
    # a marked entry proves the second compilation reads the cache, not the compiler
    entry.write_bytes(b"cached")
    b = compile_for(host_platform(), [src], [inc], tmp_path / "b" / "f.so")
    assert b.read_bytes() == b"cached"
    assert b.stat().st_mode & 0o777 == 0o755


@pytest.mark.parametrize("change", ["source", "header", "flag"])
def test_any_change_compiles_afresh(cache, tmp_path, change):
    src, inc = _sources(tmp_path / "one")
    compile_for(host_platform(), [src], [inc], tmp_path / "a" / "f.so")
    flags: list[str] = []
    if change == "source":
        src, inc = _sources(tmp_path / "two", value="3.0")
    elif change == "header":
        src, inc = _sources(tmp_path / "two", header="5.0")
    else:
        flags = ["-DUNUSED_FLAG=1"]
    compile_for(host_platform(), [src], [inc], tmp_path / "b" / "f.so", libs=flags)
    assert len(_entries(cache)) == 2


def test_the_same_sources_elsewhere_share_one_entry(cache, tmp_path):
    """Temporary build folders differ from build to build: the key holds names and contents,
    not paths."""
    for k in ("one", "two"):
        src, inc = _sources(tmp_path / k)
        compile_for(host_platform(), [src], [inc], tmp_path / k / "out" / "f.so")
    assert len(_entries(cache)) == 1


def test_the_cache_can_be_turned_off(cache, tmp_path, monkeypatch):
    monkeypatch.setenv(platforms.BUILD_CACHE_ENV, "0")
    src, inc = _sources(tmp_path)
    out = compile_for(host_platform(), [src], [inc], tmp_path / "a" / "f.so")
    assert out.is_file() and _entries(cache) == []


def test_a_cache_that_cannot_be_written_does_not_stop_a_build(tmp_path, monkeypatch):
    """The cache folder's parent is a file: the binary is compiled and written all the same."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("TCP_MUSCLE_CACHE", str(blocker / "cache"))
    monkeypatch.delenv(platforms.BUILD_CACHE_ENV, raising=False)
    src, inc = _sources(tmp_path)
    out = compile_for(host_platform(), [src], [inc], tmp_path / "a" / "f.so")
    assert out.is_file() and out.read_bytes()[:4] == b"\x7fELF"
