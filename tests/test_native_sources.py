"""The native FMU as a source-code FMU: an importer on another platform compiles ``sources/``
itself. The build description (FMI 3.0 ``sources/buildDescription.xml``, FMI 2.0
``<SourceFiles>``), read and schema-checked by fmpy, is all this test uses: it compiles those
files alone with the system C compiler as C99, puts the result in place of the shipped binary
and runs it against the shipped one.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from tcp_muscle.fmu_build.core_build import fmi_headers
from tests.fixtures.fmu_builds import built

pytestmark = pytest.mark.slow


def _compile_from_description(x: Path) -> Path:
    """Compile the extracted FMU ``x`` from its build description; return the library."""
    md = read_model_description(str(x))   # validates buildDescription.xml against its schema
    (bc,) = md.buildConfigurations
    (fs,) = bc.sourceFileSets
    assert fs.language in (None, "C99")
    src = x / "sources"
    defs = [f"-D{d.name}" + (f"={d.value}" if d.value else "")
            for d in fs.preprocessorDefinitions]
    inc = [f"-I{src / d}" for d in fs.includeDirectories] or [f"-I{src}"]
    folder = "x86_64-linux" if md.fmiVersion.startswith("3") else "linux64"
    lib = x / "binaries" / folder / f"{bc.modelIdentifier}.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    # the importer brings the FMI headers of the standard
    cmd = ["cc", "-std=c99", "-O2", "-fPIC", "-shared", *defs, *inc, f"-I{fmi_headers()}",
           *[str(src / f) for f in fs.sourceFiles], "-o", str(lib), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return lib


@pytest.mark.parametrize("v", [3, 2])
def test_source_fmu_compiles_from_its_build_description_and_runs(tmp_path, v):
    fmu = built("native", fmi_version=v)   # the run's shared build (only read here)
    x = tmp_path / "x"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(x)
    md = read_model_description(str(fmu))
    units = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert units == ["tcpm_gen.c", "tcpm_model.c", "tcpm_core.c", "tcpm_common.c", f"fmi{v}.c"]
    shutil.rmtree(x / "binaries")   # the sources alone
    _compile_from_description(x)
    sig = np.array([(0.0, 2.0), (20.0, 2.0), (20.0, 0.0), (40.0, 0.0)],
                   dtype=[("time", float), ("P_heat", float)])
    for kind in ("CoSimulation", "ModelExchange"):
        kw = dict(fmi_type=kind, stop_time=40.0, output_interval=0.5, input=sig,
                  output=["T", "length", "stiffness"])
        a = simulate_fmu(str(fmu), **kw)
        b = simulate_fmu(str(x), **kw)
        for name in ("T", "length", "stiffness"):
            err = np.max(np.abs(a[name] - b[name]) / np.abs(a[name]))
            assert err <= 1e-12, (kind, name, err)
        assert a["T"].max() > 305.0   # heated, then cooled
