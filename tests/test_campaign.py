"""Campaigns (``tcp-muscle campaign``): the spec is checked before anything runs, ids are the
settings' hash, results do not depend on the number of workers, nothing is lost when the
command or a worker is killed, and a run that fails twice is recorded with its error."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tcp_muscle.experiments.campaign import (
    TIMING_COLUMNS,
    SpecError,
    load_spec,
    run_campaign,
    run_one,
)
from tcp_muscle.model import presets

ROOT = Path(__file__).resolve().parents[1]

SPEC = """
[campaign]
name = "tiny"
seeds = [3]
worst = 2

[plant]
kind = "{kind}"
{fmu}
[plant.monte_carlo]
samples = {samples}
seed = 5
h_conv = {{ dist = "uniform", low = 0.7, high = 1.3 }}
specific_heat = {{ dist = "normal", mean = 1.0, std = 0.1 }}

[[controller]]
name = "mpc"
type = "mpc"

[[controller]]
name = "pid"
type = "pid"

[[scenario]]
name = "step"
duration = {duration}

[[scenario]]
name = "from_csv"
reference = "ref.csv"
duration = {duration}
load_steps = [[1.6, 1.3]]
"""


def write_spec(d: Path, kind: str = "library", fmu: Path | None = None,
               duration: float = 3.0, extra: str = "", samples: int = 2) -> Path:
    """A spec of very short runs in ``d``: (1 + ``samples``) plants x 2 controllers x 2
    scenarios (12 runs by default). The Monte Carlo draws are sequential, so a spec with fewer
    samples holds a subset of the runs (same ids) of one with more."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "ref.csv").write_text("time,contraction\n0,-0.09\n1,-0.09\n1,-0.05\n3,-0.05\n")
    text = SPEC.format(kind=kind, fmu=f'fmu = "{fmu}"' if fmu else "", duration=duration,
                       samples=samples)
    p = d / "tiny.toml"
    p.write_text(text + extra)
    return p


def table(out: Path) -> list[dict]:
    """The stored rows (the Parquet dataset), sorted by id."""
    return sorted(pq.read_table(out / "results").to_pylist(), key=lambda r: r["run_id"])


def same(a, b) -> bool:
    """Bitwise equality of two cells (NaN equals NaN)."""
    if isinstance(a, float) and isinstance(b, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return a == b


def assert_rows_equal(rows_a: list[dict], rows_b: list[dict]) -> None:
    assert [r["run_id"] for r in rows_a] == [r["run_id"] for r in rows_b]
    for a, b in zip(rows_a, rows_b, strict=True):
        diff = [k for k in a if k not in TIMING_COLUMNS and not same(a[k], b[k])]
        assert not diff, (a["run_id"], {k: (a[k], b[k]) for k in diff})


# ------------------------------------------------------------------------------ the spec
def test_spec_expands_to_its_runs_with_ids_from_the_settings(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert len(spec.runs) == 12 and spec.duplicates == 0
    assert {(r.plant, r.controller, r.scenario) for r in spec.runs} == {
        (p, c, s) for p in ("nominal", "mc0000", "mc0001") for c in ("mpc", "pid")
        for s in ("step", "from_csv")}
    # the same file gives the same ids; a renamed label keeps them; a changed setting does not
    again = load_spec(write_spec(tmp_path / "again"))
    assert [r.run_id for r in again.runs] == [r.run_id for r in spec.runs]
    text = (tmp_path / "tiny.toml").read_text()
    (tmp_path / "renamed.toml").write_text(text.replace('name = "mpc"', 'name = "nmpc"'))
    renamed = load_spec(tmp_path / "renamed.toml")
    assert {r.run_id for r in renamed.runs} == {r.run_id for r in spec.runs}
    (tmp_path / "t.toml").write_text(text.replace("[plant]", "[limits]\nt_max = 390.0\n\n"
                                                  "[plant]"))
    changed = load_spec(tmp_path / "t.toml")
    assert not {r.run_id for r in changed.runs} & {r.run_id for r in spec.runs}


@pytest.mark.slow
def test_monte_carlo_draws_are_seeded_and_within_their_distribution(tmp_path):
    text = write_spec(tmp_path).read_text().replace("samples = 2", "samples = 200")
    (tmp_path / "mc.toml").write_text(text)
    spec = load_spec(tmp_path / "mc.toml")
    base = spec.model
    h = np.array([r.settings["plant"]["params"]["h_conv"] / base.h_conv for r in spec.runs
                  if r.plant != "nominal" and r.controller == "mpc" and r.scenario == "step"])
    c = np.array([r.settings["plant"]["params"]["specific_heat"] / base.specific_heat
                  for r in spec.runs if r.plant != "nominal" and r.controller == "mpc"
                  and r.scenario == "step"])
    assert h.size == 200
    assert h.min() >= 0.7 and h.max() <= 1.3                 # uniform on [0.7, 1.3]
    assert abs(h.mean() - 1.0) < 4 * 0.6 / math.sqrt(12 * 200)
    assert abs(c.std(ddof=1) - 0.1) < 0.02                   # normal, std 0.1
    assert abs(c.mean() - 1.0) < 4 * 0.1 / math.sqrt(200)
    again = load_spec(tmp_path / "mc.toml")
    assert [r.settings for r in again.runs] == [r.settings for r in spec.runs]
    (tmp_path / "mc2.toml").write_text(text.replace("seed = 5", "seed = 6"))
    other = load_spec(tmp_path / "mc2.toml")
    assert other.runs[4].plant == "mc0000"
    assert other.runs[4].settings["plant"] != spec.runs[4].settings["plant"]


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace("[campaign]", "[campaign]\nworkerz = 2"), "campaign.workerz"),
    (lambda t: t.replace("[plant]", "[limits]\np_max = -1.0\n\n[plant]"), "limits.p_max"),
    (lambda t: t.replace('kind = "library"', 'kind = "fmu"\nfmu = "missing.fmu"'),
     "plant.fmu"),
    (lambda t: t.replace("h_conv = {", "h_konv = {"), "plant.monte_carlo.h_konv"),
    (lambda t: t.replace("std = 0.1", "std = -0.1"), "plant.monte_carlo.specific_heat.std"),
    (lambda t: t.replace('type = "pid"', 'type = "lqr"'), "controller[1].type"),
    (lambda t: t.replace('name = "step"', 'name = "stepp"'), "scenario[0].name"),
    (lambda t: t.replace('"ref.csv"', '"nope.csv"'), "scenario[1].reference"),
    (lambda t: t + '\n[[plant.case]]\nname = "hot"\nset = { h_conv = -5.0 }\n',
     "plant.case[0]"),
    (lambda t: t.replace("[plant]", "[limits]\nt_max = 500.0\n\n[plant]"), "limits.t_max"),
    # the controllers' own checks, before any run
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nmpc = { T_margin = true }'),
     "controller[0].mpc.T_margin"),
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nmpc = { T_margin = -50 }'),
     "controller[0].mpc.T_margin"),
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nmpc = { T_margin = [1, 2] }'),
     "controller[0].mpc.T_margin"),
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nmpc = { max_iter = 0 }'),
     "controller[0].mpc.max_iter"),
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nmpc = { max_iter = 2.5 }'),
     "controller[0].mpc.max_iter"),
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nmpc = { grid = [] }'),
     "controller[0].mpc.grid"),
    (lambda t: t.replace('type = "mpc"', 'type = "mpc"\nestimator = { q_d = -1 }'),
     "controller[0].estimator.q_d"),
    (lambda t: t + "\n[plant.grid]\n", "plant.grid"),
])
def test_bad_specs_are_refused_before_any_run_with_one_line(tmp_path, capsys, edit, key):
    from tcp_muscle.cli import main

    p = write_spec(tmp_path)
    p.write_text(edit(p.read_text()))
    with pytest.raises(SpecError) as e:
        load_spec(p)
    msg = str(e.value)
    assert "\n" not in msg and key in msg and msg.startswith("tiny.toml: ")
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and key in err and "Traceback" not in err
    assert not out.exists()                                   # nothing ran, nothing written


@pytest.mark.parametrize("dist, message", [
    # a sample outside the parameter's own range
    ('h_conv = { dist = "uniform", low = 1e4, high = 2e4 }',
     r"parameter 'h_conv' = (\S+) is out of range; allowed: \(0, 100000\) W/\(m2\.K\)"),
    # a sample that breaks a check across fields (the coil's turns would cross its axis)
    ('coil_radius = { dist = "uniform", low = 0.05, high = 0.1 }',
     r"parameter 'coil_radius' = (\S+) is out of range; allowed: > rope envelope radius"),
])
def test_monte_carlo_sample_out_of_range_names_sample_parameter_and_range(tmp_path, dist,
                                                                          message):
    p = write_spec(tmp_path)
    text = p.read_text().replace('h_conv = { dist = "uniform", low = 0.7, high = 1.3 }', dist)
    assert dist in text
    p.write_text(text)
    with pytest.raises(SpecError) as e:
        load_spec(p)
    msg = str(e.value)
    assert msg.startswith("tiny.toml: plant.monte_carlo sample 0: ") and "\n" not in msg
    m = re.search(message, msg)
    assert m, msg
    name = message.split("'")[1]
    base = getattr(presets.get("paper_3x3"), name)            # the spec's model
    low, high = (float(x) for x in re.findall(r"(?:low|high) = ([\d.e]+)", dist))
    assert low * base <= float(m.group(1)) <= high * base       # the drawn value, as drawn


def test_not_toml_and_negative_power_name_the_problem(tmp_path):
    p = write_spec(tmp_path)
    p.write_text("[campaign\n")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec(p)
    p = write_spec(tmp_path)
    p.write_text(p.read_text().replace("[plant]", "[limits]\np_max = -2.5\n\n[plant]"))
    with pytest.raises(SpecError, match=r"limits\.p_max: -2\.5 W is out of range; allowed: > 0"):
        load_spec(p)


# ------------------------------------------------------------------------------ running
#: Monte Carlo samples of the campaigns that run: 2 plants x 2 controllers x 2 scenarios = 8
#: runs (a run costs about a second, nearly all of it setting the run up, whatever its length)
RUN_SAMPLES = 1


def step_only_spec(d: Path, **kw) -> Path:
    """The serial campaign's spec without its second scenario: 4 of its runs (the failing one
    among them), with the same ids (``kw``: more of :func:`write_spec`'s arguments), and no
    worst runs' traces in its report (``worst = 0``: for the tests about the table)."""
    p = write_spec(d, samples=RUN_SAMPLES, **kw)
    text = p.read_text().split('[[scenario]]\nname = "from_csv"')[0]
    assert "worst = 2\n" in text
    p.write_text(text.replace("worst = 2\n", "worst = 0\n"))
    return p


def serial_rows_of(out: Path, spec) -> list[dict]:
    """The serial campaign's rows of the runs of ``spec`` (all of them among the serial ones)."""
    ids = spec.by_id()
    rows = [r for r in table(out) if r["run_id"] in ids]
    assert len(rows) == len(ids)
    return rows


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The 8-run campaign on one worker, with the always-failing run injected."""
    d = tmp_path_factory.mktemp("serial")
    attempts = d / "attempts"
    attempts.mkdir()
    from tests.fixtures.campaign_task import flaky

    old = os.environ.get("TCP_MUSCLE_TEST_ATTEMPTS")
    os.environ["TCP_MUSCLE_TEST_ATTEMPTS"] = str(attempts)
    try:
        spec = load_spec(write_spec(d, samples=RUN_SAMPLES))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = run_campaign(spec, d / "out", workers=1, progress=False, task=flaky)
        # the local cluster's HTTP server on a free port: no "port in use" warning
        assert not [w for w in caught if "already in use" in str(w.message)]
    finally:
        if old is None:
            os.environ.pop("TCP_MUSCLE_TEST_ATTEMPTS")
        else:
            os.environ["TCP_MUSCLE_TEST_ATTEMPTS"] = old
    return spec, res, d / "out", attempts


@pytest.mark.slow
def test_serial_campaign_records_every_run_and_the_failed_one_with_its_error(serial):
    from tests.fixtures.campaign_task import failing_run

    spec, res, out, attempts = serial
    rows = table(out)
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in spec.runs)
    bad = [r for r in spec.runs if failing_run(r.settings)]
    assert len(bad) == 1
    by = {r["run_id"]: r for r in rows}
    row = by[bad[0].run_id]
    assert row["status"] == "failed" and "injected failure" in row["error"]
    assert "\n" not in row["error"]
    # Dask ran it twice (one retry), every other run once
    assert len((attempts / bad[0].run_id).read_text().split()) == 2
    assert all(len((attempts / r.run_id).read_text().split()) == 1
               for r in spec.runs if r is not bad[0])
    assert res.failed == 1 and all(r["status"] == "ok" for r in rows if r is not row)
    # the CSV beside holds the same ids, once each
    import csv

    with (out / "results.csv").open() as fh:
        ids = [r["run_id"] for r in csv.DictReader(fh)]
    assert sorted(ids) == sorted(by)


@pytest.mark.slow
def test_ratio_to_pid_and_report_worst_runs(serial):
    spec, _, out, _ = serial
    rows = {r["run_id"]: r for r in table(out)}
    runs = spec.by_id()
    for rid, r in rows.items():
        if r["controller"] != "mpc":
            continue
        pid = [q for q in rows.values() if q["controller"] == "pid"
               and q["plant"] == r["plant"] and q["scenario"] == r["scenario"]]
        assert len(pid) == 1
        if pid[0]["status"] == "ok":
            assert r["rmse_over_pid"] == r["rmse"] / pid[0]["rmse"]
        else:
            assert r["rmse_over_pid"] is None
        assert runs[rid].settings["controller"]["type"] == "mpc"
    # per controller, its worst RMSE runs, found here from the table, are in the report with
    # their traces, their perturbed values and a command to rerun each from anywhere
    report = (out / "report.md").read_text()
    expected = set()
    for c in ("mpc", "pid"):
        ok = [r for r in rows.values() if r["status"] == "ok" and r["controller"] == c]
        ranked = sorted(ok, key=lambda r: (-r["rmse"], r["run_id"]))[:spec.worst]
        section = report.split(f"### RMSE [1]: {c}\n")[1].split("###")[0]
        assert [r["run_id"] for r in ranked] == [
            line.split("`")[1] for line in section.splitlines() if line.startswith("| `")]
        for w in ranked:
            expected.add(w["run_id"])
            line = next(x for x in section.splitlines() if w["run_id"] in x)
            assert f"h_conv = {w['plant.h_conv']:.4g}" in line
            assert f"{spec.path.resolve()} --run {w['run_id']} --out {out.resolve()}/" in line
            trace = np.genfromtxt(out / "traces" / f"{w['run_id']}.csv", delimiter=",",
                                  names=True)
            e = trace["contraction"] - trace["reference"]
            assert math.isclose(float(np.sqrt(np.mean(e ** 2))), w["rmse"], rel_tol=1e-8)
            assert (out / "traces" / f"{w['run_id']}.png").stat().st_size > 0
    assert (out / "rmse.png").stat().st_size > 0
    assert (out / "temperature_margin.png").stat().st_size > 0
    kept = {f.stem for f in (out / "traces").glob("*.csv")}
    assert expected <= kept and len(kept) <= 2 * 2 * spec.worst    # 2 metrics x 2 controllers


@pytest.mark.slow
def test_a_run_alone_from_the_report_reproduces_its_row_from_anywhere(serial, tmp_path,
                                                                     monkeypatch, capsys):
    """The report's rerun command, run from another folder, simulates the run once and
    writes strict JSON with the row's numbers."""
    import json
    import shlex

    import tcp_muscle.experiments.loop as loop
    from tcp_muscle.cli import main

    spec, _, out, _ = serial
    rows = {r["run_id"]: r for r in table(out)}
    line = next(x for x in (out / "report.md").read_text().splitlines()
                if "tcp-muscle campaign" in x)
    cmd = shlex.split(line.split("`tcp-muscle campaign ")[1].split("`")[0])
    rid = cmd[cmd.index("--run") + 1]
    dest = tmp_path / "alone"
    cmd[cmd.index("--out") + 1] = str(dest)
    assert Path(cmd[0]).is_absolute()
    calls = []
    real = loop.run_experiment
    monkeypatch.setattr(loop, "run_experiment", lambda *a, **k: calls.append(1) or real(*a, **k))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["campaign", *cmd]) == 0
    assert len(calls) == 1                                        # simulated once

    def no_nan(x):
        raise AssertionError(f"{x} in strict JSON")

    printed = json.loads(capsys.readouterr().out, parse_constant=no_nan)
    summary = json.loads((dest / "summary.json").read_text(), parse_constant=no_nan)
    row = rows[rid]
    for k in ("rmse", "max_temperature", "limit_violations", "energy_J"):
        assert same(printed[k], row[k]) and same(summary[k], row[k]), k
    assert (dest / "track.csv").is_file() and (dest / "track.png").is_file()
    alone = run_one(spec, row["run_id"], tmp_path / "again")
    for k in ("max_hold_offset", "rmse", "temperature_margin"):     # NaN in the table: null
        v = row[k]
        assert alone[k] is None if not math.isfinite(v) else same(alone[k], v), k


@pytest.mark.slow
def test_an_old_out_with_a_changed_spec_is_refused_naming_the_keys(serial, tmp_path, capsys):
    from tcp_muscle.cli import main

    spec, _, out, _ = serial
    before = sorted(p.name for p in (out / "results").iterdir())
    text = spec.path.read_text().replace(f"samples = {RUN_SAMPLES}",
                                         f"samples = {RUN_SAMPLES + 1}").replace(
        "worst = 2", "worst = 1")
    p = spec.path.parent / "changed.toml"
    p.write_text(text)
    with pytest.raises(SpecError, match=r"differing keys: campaign\.worst, "
                       r"plant\.monte_carlo\.samples; give a new --out"):
        run_campaign(load_spec(p), out, workers=1, progress=False)
    assert main(["campaign", str(p), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "plant.monte_carlo.samples" in err
    assert sorted(p.name for p in (out / "results").iterdir()) == before


@pytest.mark.slow
def test_two_workers_give_the_serial_rows_even_when_a_worker_is_killed(serial, tmp_path,
                                                                       monkeypatch):
    """2 workers, one SIGKILLed while it runs a task: the task is retried, the campaign
    completes, and the rows (sorted by id) are bitwise those of the serial run."""
    from tests.fixtures.campaign_task import flaky

    spec, _, out1, _ = serial
    attempts = tmp_path / "attempts"
    attempts.mkdir()
    monkeypatch.setenv("TCP_MUSCLE_TEST_ATTEMPTS", str(attempts))
    killed: list[int] = []

    def kill_one(row, client):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys]
        if not busy:
            return
        pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    spec2 = load_spec(step_only_spec(tmp_path / "spec"))       # 4 of the serial runs
    res = run_campaign(spec2, tmp_path / "out", workers=2, progress=False, task=flaky,
                       on_result=kill_one)
    assert killed, "no worker was busy after the first result"
    with pytest.raises(ProcessLookupError):
        os.kill(killed[0], 0)                      # the killed worker is gone
    rows2 = table(tmp_path / "out")
    assert len(rows2) == len(spec2.runs) == res.rows.__len__() == len(spec.runs) // 2
    assert_rows_equal(serial_rows_of(out1, spec2), rows2)
    # some run was started by the killed worker and finished by another
    retried = [f for f in attempts.iterdir() if len(set(f.read_text().split())) > 1]
    assert retried


@pytest.mark.slow
def test_resume_after_sigkill_of_the_command_gives_every_id_once(tmp_path, tcp_fmu,
                                                                 capsys):
    """The command SIGKILLed halfway (its whole process group: driver and worker), then run
    again into the same folder: the stored runs are skipped, every id is stored once, and the
    rows equal those of an uninterrupted campaign."""
    from tcp_muscle.cli import main

    spec_path = step_only_spec(tmp_path, kind="fmu", fmu=tcp_fmu)      # 4 runs
    spec = load_spec(spec_path)
    out = tmp_path / "out"
    args = ["campaign", str(spec_path), "--out", str(out), "--no-progress", "--batch-rows",
            "1"]
    # one worker: the process group is the driver and its worker process
    cmd = [sys.executable, "-m", "tcp_muscle.cli", *args, "--workers", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, env=env)
    parts = out / "results"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if parts.is_dir() and len(list(parts.glob("part-*.parquet"))) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = {r["run_id"] for f in parts.glob("part-*.parquet")
              for r in pq.read_table(f).to_pylist()}
    assert 2 <= len(stored) < len(spec.runs)
    # run again (in this process: what is tested is the folder the killed one left, not the
    # process boundary; one worker does the rest)
    capsys.readouterr()
    code = main([*args, "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 0, err[-2000:]
    assert f"{len(stored)} already stored" in err
    rows = table(out)
    ids = [x["run_id"] for x in rows]
    assert sorted(ids) == sorted(x.run_id for x in spec.runs) and len(set(ids)) == len(ids)
    with (out / "results.csv").open() as fh:
        csv_ids = [line.split(",")[0] for line in fh.read().splitlines()[1:]]
    assert sorted(csv_ids) == sorted(ids)
    # the same campaign again: nothing to run, nothing changes
    again = run_campaign(spec, out, workers=2, progress=False)
    assert again.ran == 0 and again.skipped == len(ids)
    assert_rows_equal(rows, table(out))


@pytest.mark.slow
def test_fmu_with_parameters_set_equals_the_fmu_built_with_them(tcp_fmu):
    """A campaign's perturbed FMU plant (the one FMU, parameters set at instantiation) runs
    exactly as an FMU built from the perturbed parameters."""
    from tcp_muscle.experiments.loop import fmu_for, make_plant
    from tcp_muscle.model import presets

    p = presets.paper_3x3()
    q = p.replace(h_conv=p.h_conv * 0.7, specific_heat=p.specific_heat * 1.2,
                  coil_radius=p.coil_radius * 1.1, E1=p.E1 * 0.9)
    out = []
    for fmu, plant_params in ((tcp_fmu, q), (fmu_for(q), None)):
        pl = make_plant("fmu", p, 300.0, 298.15, 0.981, 0.0, 0, fmu, plant_params)
        try:
            pl.set_inputs(P_heat=2.0)
            out.append([pl.step(0.5)["length"] for _ in range(6)])
        finally:
            pl.close()
    assert out[0] == out[1]
    assert out[0][-1] != pytest.approx(out[0][0], rel=1e-6)        # it moved


@pytest.mark.slow
def test_an_existing_scheduler_by_address_gives_the_same_rows(serial, tmp_path, monkeypatch):
    """``scheduler=ADDRESS`` runs on a cluster started elsewhere (here: a local one with its
    own scheduler), with the FMU-less library plant; the rows equal the serial ones. (A
    cluster of separate processes started the way docs/campaigns.md does is
    tests/test_campaign_cluster.py's.)"""
    from distributed import LocalCluster

    from tests.fixtures.campaign_task import flaky

    spec, _, out1, _ = serial
    monkeypatch.delenv("TCP_MUSCLE_TEST_ATTEMPTS", raising=False)
    small = load_spec(step_only_spec(tmp_path / "spec"))       # 4 of the serial runs
    assert len(small.runs) == len(spec.runs) // 2
    # the cluster's worker a thread of this process (no worker process to start: what is
    # tested is the client reaching a scheduler by its TCP address)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      dashboard_address=":0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        res = run_campaign(small, tmp_path / "out", scheduler=cluster.scheduler_address,
                           progress=False, task=flaky)
    assert res.workers == 1 and res.ran == len(small.runs) and res.failed == 1
    assert_rows_equal(serial_rows_of(out1, small), table(tmp_path / "out"))


STRUCTURED = """
[limits]
noise = 0.0

[plant]
kind = "library"

[plant.structure]
length_delay = 0.4
T_lag = 1.5
T_sensor = "surface"
two_node = { conductance_ratio = 8.0 }

[[controller]]
name = "pid"
type = "pid"
sensor_delay = 0.4

[[scenario]]
name = "step"
duration = 4.0
"""


@pytest.mark.slow
def test_structural_plant_delays_the_measurement_and_is_two_node(tmp_path):
    """``[plant.structure]``: the two-node variant enters the plant's parameters, and the
    controller sees the length ``length_delay`` late (noise-free: the measured contraction at
    t is the plant's at t - 0.4 s)."""
    from tcp_muscle.experiments.campaign import execute

    p = tmp_path / "s.toml"
    p.write_text(STRUCTURED)
    spec = load_spec(p)
    (run,) = spec.runs
    pp = run.settings["plant"]["params"]
    assert pp["thermal_nodes"] == "two" and run.settings["model"]["thermal_nodes"] == "one"
    assert run.settings["plant"]["structure"]["length_delay"] == 0.4
    tr = execute(run.settings, None, trace=True)["trace"]
    lag = 2                                              # 0.4 s / 0.2 s
    np.testing.assert_allclose(tr["measured"][lag:], tr["contraction"][:-lag], rtol=0,
                               atol=1e-12)
    assert np.ptp(tr["contraction"]) > 1e-3                   # the muscle moved
    # a structure the plant cannot have is refused before any run
    for edit, key in ((lambda t: t.replace('kind = "library"', 'kind = "fmu"'),
                       "plant.structure.two_node"),
                      (lambda t: t.replace("two_node = { conductance_ratio = 8.0 }", ""),
                       "plant.structure.T_sensor"),
                      (lambda t: t.replace("T_lag = 1.5", "T_lag = -1.5"),
                       "plant.structure.T_lag"),
                      (lambda t: t.replace("length_delay", "lenght_delay"),
                       "plant.structure.lenght_delay")):
        p.write_text(edit(STRUCTURED))
        with pytest.raises(SpecError, match=key.replace(".", r"\.")):
            load_spec(p)


def test_default_solver_is_c_and_gives_the_gn_rows(tmp_path):
    """An MPC that leaves the solver out runs the C core ("c", no solver key in its settings,
    so its id is not a "gn" run's); one naming "gn" keeps the key; a PID keeps the "gn" it
    always had. The C core's rows equal the Python solve's within 1e-6 relative."""
    from tcp_muscle.experiments.campaign.run import METRICS

    extra = '\n[[controller]]\nname = "mpc_gn"\ntype = "mpc"\nsolver = "gn"\n'
    spec = load_spec(write_spec(tmp_path, extra=extra))
    runs = {(r.plant, r.controller, r.scenario): r for r in spec.runs}
    assert "solver" not in runs["nominal", "mpc", "step"].settings["controller"]
    assert runs["nominal", "mpc_gn", "step"].settings["controller"]["solver"] == "gn"
    assert runs["nominal", "pid", "step"].settings["controller"]["solver"] == "gn"
    numeric = [k for k in METRICS if k not in TIMING_COLUMNS]
    for sc in ("step", "from_csv"):
        c, gn = runs["nominal", "mpc", sc], runs["nominal", "mpc_gn", sc]
        assert c.run_id != gn.run_id
        rc = run_one(spec, c.run_id, tmp_path / f"c_{sc}")
        rg = run_one(spec, gn.run_id, tmp_path / f"gn_{sc}")
        assert rc["status"] == rg["status"] == "ok"
        for k in numeric:
            a, b = rc[k], rg[k]
            if isinstance(a, float) and isinstance(b, float):
                assert math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12), (sc, k, a, b)
            else:
                assert a == b, (sc, k, a, b)
