"""The package data declared in pyproject.toml exists: every glob names at least one file."""

from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def _package_dir(name: str, dirs: dict[str, str]) -> Path:
    best = max((p for p in dirs if name == p or name.startswith(p + ".")), key=len)
    return ROOT / dirs[best] / Path(*name[len(best):].lstrip(".").split(".") if name != best
                                    else ())


def test_every_package_data_glob_matches_a_file():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = cfg["package-dir"]
    unused = [f"{pkg}: {glob}" for pkg, globs in cfg.get("package-data", {}).items()
              for glob in globs
              if not any(f.is_file() for f in _package_dir(pkg, dirs).glob(glob))]
    assert not unused, "package-data globs that match no file:\n" + "\n".join(unused)


def test_package_dir_lookup():
    dirs = {"tcp_muscle": "tcp_muscle", "tcp_muscle.fmu_build": "fmu_build"}
    assert _package_dir("tcp_muscle.fmu_build", dirs) == ROOT / "fmu_build"
    assert _package_dir("tcp_muscle.fmu_build.x", dirs) == ROOT / "fmu_build" / "x"
    assert _package_dir("tcp_muscle.runtime", dirs) == ROOT / "tcp_muscle" / "runtime"
