"""The main job end to end (shortened), and the README commands CI runs."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.model import presets

ROOT = Path(__file__).resolve().parents[1]
#: ``tcp-muscle`` as a subprocess of this interpreter
CLI = [sys.executable, "-c", "import sys; from tcp_muscle.cli import main; sys.exit(main())"]


#: the preset whose demo runs as the README's main command does, a process of its own; the
#: other presets' demos run in this process (``main``, as the script calls it), which checks
#: the same code for one interpreter start-up less each
MAIN_PRESET = "paper_3x3"


class Done:
    """What a command run in this process gave: exit code, stdout, stderr."""

    def __init__(self, returncode: int, stdout: str, stderr: str):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


@pytest.fixture(scope="module")
def demo_cli(tmp_path_factory):
    """``tcp-muscle demo --quick --preset NAME`` run once per preset for this module: (the
    finished process, or for presets other than :data:`MAIN_PRESET` the in-process run, and
    its output folder)."""
    import contextlib
    import io
    import os

    from tcp_muscle.cli import main

    runs: dict = {}

    def run(name: str):
        if name not in runs:
            d = tmp_path_factory.mktemp(f"demo_{name}")
            args = ["demo", "--quick", "--preset", name, "--out", str(d / "out")]
            if name == MAIN_PRESET:
                r = subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=d)
            else:
                out, err = io.StringIO(), io.StringIO()
                here = os.getcwd()
                os.chdir(d)
                try:
                    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                        code = main(args)     # an exception it lets through fails the test
                finally:
                    os.chdir(here)
                r = Done(code, out.getvalue(), err.getvalue())
            runs[name] = r, d / "out"
        return runs[name]
    return run


@pytest.fixture(scope="module")
def demo(demo_cli):
    """The paper's muscle through the README's main command (shortened): the output folder and
    its summary.json."""
    r, out = demo_cli(MAIN_PRESET)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_demo_summary_has_every_section(demo):
    out, s = demo
    md = (out / "summary.md").read_text()
    for head in ("## 1. Library model", "## 2. FMU", "## 3. Step response",
                 "## 4. Tracking", "## Files"):
        assert head in md, head
    # every image the summary shows exists
    for img in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (out / img).is_file(), img
    assert (out / "TCPMuscle.fmu").is_file()
    assert s["fmu"]["validation_problems"] == []
    assert "no problems" in md


@pytest.mark.slow
def test_demo_numbers_are_consistent(demo):
    out, s = demo
    mpc, pid = s["mpc"]["summary"], s["pid"]["summary"]
    for k in ("rmse", "max_temperature", "limit_violations", "energy_J", "solve_p50_ms"):
        assert k in mpc and k in pid, k
    assert mpc["limit_violations"] == 0
    assert mpc["max_temperature"] <= 393.15 + 1e-6
    # the summary table shows the same numbers as summary.json
    md = (out / "summary.md").read_text()
    assert f"{mpc['rmse']:.4g}" in md and f"{pid['rmse']:.4g}" in md
    # the tracking bound: computed, shown, and never above what the MPC reached (+ 2 %)
    assert 0 < mpc["rmse_bound"] <= 1.02 * mpc["rmse"]
    assert f"{mpc['rmse_bound']:.4g}" in md
    # the library stage: heating contracts the homochiral muscle
    assert s["model"]["actuation_strain_hot"] > 0.0


def test_demo_step_table_shows_absolute_contraction_and_the_change(demo):
    """The step table gives the contraction after heating and, separately, the change the
    heating caused; the change is the absolute value minus the loaded starting contraction."""
    out, s = demo
    st = s["step"]["summary"]
    c0 = st["operating_point"]["contraction"]
    assert c0 < -0.05                      # 100 g stretches paper_3x3 beyond its length
    md = (out / "summary.md").read_text()
    assert "change by heating" in md and "contraction after heating" in md
    for r in st["responses"]:
        after = r["steady_state_contraction"]
        change = r["step_info"]["contraction"]["SteadyStateChange"]
        assert change == pytest.approx(after - c0, abs=1e-12)
        assert f"{after:.2%}" in md and f"{change:+.2%}" in md
    assert "Preview" in md                 # the MPC caption says why it moves early


def test_demo_plan_is_the_standard_scenario_for_paper_3x3():
    """For the paper's muscle the plan is the standard scenario: 100 g, 1 W and 3 W,
    393.15 K, and the reference mapping is the identity."""
    from tcp_muscle.experiments.demo import demo_plan, demo_scenario
    from tcp_muscle.experiments.scenarios import scenario
    from tcp_muscle.model import presets

    plan = demo_plan(presets.paper_3x3())
    assert plan.load == pytest.approx(0.981) and plan.T_max == 393.15
    assert plan.powers == [1.0, 3.0]
    ref, duration = demo_scenario(plan)
    std = scenario("standard")
    t = np.linspace(0.0, std.duration, 1201)
    assert duration == std.duration
    assert np.allclose(ref(t), std.reference(t), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_demo_plan_stays_inside_the_model_for_every_preset(name):
    """The plan of every preset: the step powers do not heat past T_max in steady state, and
    the mapped reference is reachable (between the contraction at ambient and at T_max) under
    the load hanging at each time, checked with the library."""
    from tcp_muscle.experiments.demo import demo_plan, demo_scenario
    from tcp_muscle.model import coil_equilibrium, thermal

    p = presets.get(name)
    plan = demo_plan(p)
    assert plan.T_amb + 20.0 <= plan.T_max <= 393.15
    for w in plan.powers:
        assert thermal.steady_temperature(p, w, plan.T_amb) <= plan.T_max + 1e-9
    ref, duration = demo_scenario(plan)
    t = np.linspace(0.0, duration, 2401)
    loads = np.where(t >= plan.load_steps[0][0] - 1e-9, plan.load_steps[0][1], plan.load)
    for F in np.unique(loads):
        lo = coil_equilibrium(p, plan.T_amb, float(F)).contraction
        hi = coil_equilibrium(p, plan.T_max, float(F)).contraction
        r = ref(t[loads == F])
        assert lo - 1e-9 <= r.min() and r.max() <= hi + 1e-9, (F, lo, hi, r.min(), r.max())
        # the reference uses most of that range, as the standard one does on paper_3x3
        assert r.max() - r.min() > 0.5 * (hi - lo)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_demo_runs_for_every_preset(name, demo_cli):
    """``tcp-muscle demo --preset NAME --quick`` ends with its summary for every preset it
    offers: exit 0, no traceback, tracking within the preset's temperature limit."""
    r, out = demo_cli(name)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr + r.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["params"] == f"preset {name}"
    for c in ("mpc", "pid"):
        assert s[c]["summary"]["max_temperature"] <= s["plan"]["T_max_K"] + 1.0, c
        assert np.isfinite(s[c]["summary"]["rmse"])
    assert (out / "summary.md").is_file()


def _readme_command(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- {marker} -->\s*```\s*\n(.*?)\n```\s*<!-- /{marker} -->", text, re.S)
    assert m, marker
    return m.group(1).strip()


def test_ci_runs_the_readme_test_command():
    cmd = _readme_command("test-command")
    # .ci/run extracts the block between the markers: run its extraction and compare
    script = (ROOT / ".ci" / "run").read_text()
    extract = re.search(r"cmd=\$\((.*?)\)\n", script, re.S).group(1)
    got = subprocess.run(["bash", "-c", extract], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert got == cmd
    assert "pytest" in cmd and 'pip install -e ".[test]"' in cmd


def test_readme_main_command_is_the_demo():
    cmd = _readme_command("main-command")
    assert "pip install -e ." in cmd and "tcp-muscle demo" in cmd
