"""Shared test fixtures: the tcp-muscle FMU, built once per test run.

Helper modules live in ``tests/fixtures/`` and are imported as ``tests.fixtures.<name>``;
``tests.fixtures.fmu_builds.built`` builds each FMU variant once per run, shared by the
pytest-xdist workers through the folder this file names in ``$TCPM_TEST_FMUS``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from tests.fixtures import fmu_builds

#: the suite runs one process per core (pytest-xdist): BLAS threads of its own in each would
#: only compete for the same cores (OpenBLAS's wake-up of its threads made a 4x4
#: scipy.linalg.solve 2.5 ms instead of 0.03 ms on two busy cores). Set before NumPy loads
#: OpenBLAS: here for a plain run, inherited by the xdist workers and subprocesses.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def pytest_configure(config) -> None:
    # the controller (or a plain run) owns the shared build folder; xdist workers inherit it
    if os.environ.get("PYTEST_XDIST_WORKER") is None and not os.environ.get(fmu_builds.ENV):
        os.environ[fmu_builds.ENV] = tempfile.mkdtemp(prefix="tcpm_test_fmus_")
        config._tcpm_fmu_dir = os.environ[fmu_builds.ENV]


def pytest_unconfigure(config) -> None:
    d = getattr(config, "_tcpm_fmu_dir", None)
    if d:
        shutil.rmtree(d, ignore_errors=True)
        os.environ.pop(fmu_builds.ENV, None)


@pytest.fixture(scope="session")
def tcp_fmu() -> Path:
    """The isotonic FMU of ``presets.paper_3x3()`` (the build's defaults), built once."""
    return fmu_builds.built("python")
