"""The C sources of DAQP, the dense QP solver of the MPC's C core.

DAQP (Arnstrom, Bemporad & Axehill, "A dual active-set solver for embedded quadratic
programming using recursive LDL' updates", IEEE TAC 67 (2022) 4362-4369; MIT licence) is taken
from its source distribution on PyPI, pinned by version and sha256 (:data:`SDIST_SHA256`), never
copied into this repository: :func:`daqp_sdist` fetches it once with ``pip download`` into the
build cache (``<cache>/daqp/``), or takes the file named by ``$TCPM_DAQP_SDIST`` (offline
builds); :func:`daqp_sources` unpacks the C files (``csrc/src``, ``csrc/include``) and DAQP's
LICENSE next to them. The controller FMU's ``sources/`` carry those files.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .cache_dir import default_cache_dir

__all__ = ["DAQP_VERSION", "ENV_VAR", "SDIST_SHA256", "DaqpSources", "daqp_sdist",
           "daqp_sources"]

DAQP_VERSION = "0.11.0"
SDIST_SHA256 = "2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920"
SDIST_NAME = f"daqp-{DAQP_VERSION}.tar.gz"
#: the environment variable naming a local copy of the sdist
ENV_VAR = "TCPM_DAQP_SDIST"
#: the C files the MPC core compiles (the others: branch and bound, hierarchical and
#: proximal-point variants, presolve, AVI; not used)
SOURCES = ("daqp.c", "auxiliary.c", "factorization.c", "api.c", "utils.c", "daqp_prox.c",
           "bnb.c", "hierarchical.c", "eq_elim.c", "presolve.c", "avi.c")


@dataclass(frozen=True)
class DaqpSources:
    """The unpacked DAQP sources: ``sources`` (the C files), ``include_dir`` (its headers),
    ``license`` (DAQP's LICENSE file)."""

    sources: tuple[Path, ...]
    include_dir: Path
    license: Path


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fail(why: str) -> RuntimeError:
    return RuntimeError(
        f"DAQP {DAQP_VERSION} sources not available ({why}); set {ENV_VAR} to a local "
        f"{SDIST_NAME} (sha256 {SDIST_SHA256[:12]}...), or allow 'pip download "
        f"daqp=={DAQP_VERSION} --no-binary :all: --no-deps'")


def daqp_sdist(cache_dir: Path | None = None) -> Path:
    """The checked DAQP sdist: ``$TCPM_DAQP_SDIST``, else the cached copy, else downloaded
    into the cache by pip.

    Raises
    ------
    RuntimeError
        One line naming :data:`ENV_VAR` when no copy with the pinned sha256 is available
        (a wrong file, no network).
    """
    env = os.environ.get(ENV_VAR)
    if env:
        p = Path(env)
        if not p.is_file():
            raise _fail(f"{ENV_VAR} = {env!r} is not a file")
        if _sha256(p) != SDIST_SHA256:
            raise _fail(f"{ENV_VAR} = {env!r} has sha256 {_sha256(p)[:12]}..., not the pinned "
                        "one")
        return p
    cache = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / "daqp"
    target = cache / SDIST_NAME
    if target.is_file() and _sha256(target) == SDIST_SHA256:
        return target
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache, prefix=".dl_") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", f"daqp=={DAQP_VERSION}",
               "--no-binary", ":all:", "--no-deps", "--disable-pip-version-check", "-q",
               "-d", tmp]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as e:
            raise _fail(f"pip download failed: {e}") from None
        got = Path(tmp) / SDIST_NAME
        if r.returncode != 0 or not got.is_file():
            last = (r.stderr.strip().splitlines() or ["no output"])[-1]
            raise _fail(f"pip download failed: {last}")
        if _sha256(got) != SDIST_SHA256:
            raise _fail(f"the downloaded {SDIST_NAME} has sha256 {_sha256(got)[:12]}..., not "
                        "the pinned one")
        os.replace(got, target)
    return target


def daqp_sources(cache_dir: Path | None = None) -> DaqpSources:
    """DAQP's C sources and headers, unpacked once into ``<cache>/daqp/daqp-<version>-<sha>/``
    from :func:`daqp_sdist`."""
    sdist = daqp_sdist(cache_dir)
    cache = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / "daqp"
    root = cache / f"daqp-{DAQP_VERSION}-{SDIST_SHA256[:12]}"
    src, inc, lic = root / "src", root / "include", root / "LICENSE"
    if not (lic.is_file() and all((src / n).is_file() for n in SOURCES)):
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache, prefix=".unpack_") as tmp:
            out = Path(tmp) / "tree"
            (out / "src").mkdir(parents=True)
            (out / "include").mkdir()
            top = f"daqp-{DAQP_VERSION}/"
            with tarfile.open(sdist, "r:gz") as tf:
                for m in tf.getmembers():
                    if not m.isfile():
                        continue
                    rel = m.name[len(top):] if m.name.startswith(top) else None
                    if rel == "LICENSE":
                        dst = out / "LICENSE"
                    elif rel is not None and rel.startswith("csrc/src/") and rel.endswith(".c"):
                        dst = out / "src" / Path(rel).name
                    elif rel is not None and rel.startswith("csrc/include/") and \
                            rel.endswith(".h"):
                        dst = out / "include" / Path(rel).name
                    else:
                        continue
                    f = tf.extractfile(m)
                    assert f is not None
                    dst.write_bytes(f.read())
            if root.exists():                  # a concurrent unpack finished first
                pass
            else:
                try:
                    os.replace(out, root)
                except OSError:
                    if not root.exists():
                        raise
    missing = [n for n in SOURCES if not (src / n).is_file()]
    if missing:
        raise _fail(f"{sdist} lacks {missing}")
    return DaqpSources(tuple(src / n for n in SOURCES), inc, lic)
