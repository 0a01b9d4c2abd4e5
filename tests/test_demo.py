"""The main job end to end (shortened), and the README commands CI runs."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from tcp_muscle.experiments.demo import run_demo

    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(out, quick=True)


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
    assert s["model"]["actuation_strain_393K"] > 0.0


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
