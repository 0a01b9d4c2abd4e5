"""Shared test fixtures: the tcp-muscle FMU, built once per session.

Helper modules live in ``tests/fixtures/`` and are imported as ``tests.fixtures.<name>``.
"""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tcp_fmu(tmp_path_factory) -> Path:
    """The isotonic FMU of ``presets.paper_3x3()`` (the build's defaults), built once."""
    from tcp_muscle.fmu_build.build import build_fmu

    return Path(build_fmu(tmp_path_factory.mktemp("tcp_fmu") / "TCPMuscle.fmu"))
