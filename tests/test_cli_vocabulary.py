"""What a newcomer meets on the command line: one error vocabulary for file arguments in every
command, a closed pipe that stays silent, one overload behaviour (refused up front, the capacity
named), FMU kind checks in ``step`` and ``track``, ``params --table``, help texts naming both
FMI versions, and calibrate's advice reading its data."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle.cli import main
from tcp_muscle.model import (
    OverloadError,
    coil_equilibrium,
    load_capacity,
    parameter_table,
    presets,
    thermal,
)

P = presets.paper_3x3()
CLI = [sys.executable, "-m", "tcp_muscle.cli"]


def one_line_error(capsys, argv, code=2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and "Errno" not in err
    return err


@pytest.fixture
def random_bytes(tmp_path) -> Path:
    f = tmp_path / "noise.csv"
    f.write_bytes(bytes([0xFF, 0xFE]) + np.random.default_rng(0).bytes(200))
    return f


# ----------------------------------------------------------------------------- input files


@pytest.mark.parametrize("argv", [
    ["identify", "--data"], ["calibrate", "--data"], ["track", "--reference"],
    ["params", "--params"], ["equilibrium", "--temperature", "300", "--load", "1", "--params"],
])
def test_undecodable_file_is_named(capsys, random_bytes, argv):
    err = one_line_error(capsys, [*argv, str(random_bytes)])
    assert f"{argv[-1]} {str(random_bytes)!r}: not a UTF-8 text file (byte 0xff at position 0)" \
        in err


@pytest.mark.parametrize("argv", [
    ["identify", "--data"], ["calibrate", "--data"], ["track", "--reference"],
    ["params", "--params"], ["step", "--power", "1", "--load", "1", "--fmu"],
    ["track", "--fmu"],
])
def test_folder_and_missing_file_have_one_wording(capsys, tmp_path, argv):
    err = one_line_error(capsys, [*argv, str(tmp_path)])
    assert err.endswith(f"{argv[-1]} {str(tmp_path)!r}: is a folder, not a file")
    missing = tmp_path / "none" / "x.csv"
    err = one_line_error(capsys, [*argv, str(missing)])
    assert f"{argv[-1]} {str(missing)!r}: no such file (the folder " in err


def test_unreadable_file_is_named(capsys, tmp_path, monkeypatch):
    f = tmp_path / "p.json"
    assert main(["params", "--out", str(f)]) == 0
    f.chmod(0)
    if os.access(f, os.R_OK):       # root reads every file whatever its mode: deny it as the OS
        import tcp_muscle.cli.common as common  # would for any other user

        real = os.access
        monkeypatch.setattr(common.os, "access",
                            lambda q, mode: False if Path(q) == f else real(q, mode))
    err = one_line_error(capsys, ["params", "--params", str(f)])
    assert f"--params {str(f)!r}: permission denied" in err


# ---------------------------------------------------------------------------- output paths


def test_missing_parent_folder_refused_alike_and_not_created(capsys, tmp_path):
    parent = tmp_path / "nonexistent" / "dir"
    for argv in (["params", "--out", str(parent / "p.json")],
                 ["build-fmu", "--out", str(parent / "a.fmu")],
                 ["build-fmu", "--backend", "native", "--out", str(parent / "a.fmu")],
                 ["build-controller-fmu", "--out", str(parent / "c.fmu")],
                 ["build-ssp", "--out", str(parent / "loop.ssp")],
                 ["calibrate", "--data", __file__, "--out", str(parent / "c.json")]):
        err = one_line_error(capsys, argv)
        assert f"the folder {str(parent)!r} does not exist (create it first)" in err
    assert not (tmp_path / "nonexistent").exists()
    # an output folder is made, but not its missing parents
    err = one_line_error(capsys, ["step", "--power", "1", "--load", "1", "--out",
                                  str(parent / "out")])
    assert f"the folder {str(parent)!r} does not exist" in err


def test_existing_file_where_a_folder_is_needed(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for argv in (["step", "--power", "1", "--load", "1"], ["track"], ["demo"],
                 ["reproduce"], ["identify", "--data", __file__, "--report"]):
        err = one_line_error(capsys, [*argv, "--out", str(afile)] if argv[-1] != "--report"
                             else [*argv, str(afile)])
        assert f"{str(afile)!r}: is a file, not a folder" in err
    err = one_line_error(capsys, ["params", "--out", str(tmp_path)])
    assert f"--out {str(tmp_path)!r}: is a folder; give a file name" in err


def test_closed_pipe_is_silent():
    r = subprocess.run(["bash", "-c", " ".join(CLI) + " params | head -1"],
                       capture_output=True, text=True, timeout=120)
    assert r.stdout == "{\n" and r.stderr == ""


# -------------------------------------------------------------------------------- overload


def test_load_capacity_is_the_overload_limit():
    for T in (253.15, 298.15, 393.15):
        cap = load_capacity(P, T)
        coil_equilibrium(P, T, cap * (1 - 1e-5))
        with pytest.raises(OverloadError):
            coil_equilibrium(P, T, cap * (1 + 1e-5))
    # a hotter coil carries less (its softer rope strains further under the same load)
    assert load_capacity(P, 393.15) < load_capacity(P, 298.15)


@pytest.mark.parametrize("argv", [
    ["equilibrium", "--temperature", "298.15", "--load"],
    ["step", "--power", "1", "--load"],
    ["track", "--load"],
])
def test_overload_refused_up_front_naming_the_capacity(capsys, tmp_path, argv):
    cap = load_capacity(P, 298.15)
    out = [] if argv[0] == "equilibrium" else ["--out", str(tmp_path / "o")]
    err = one_line_error(capsys, [*argv, "1e9", *out])
    assert f"beyond the muscle's capacity of {cap:.4g} N at 298.15 K" in err
    assert "overload" in err and "()" not in err
    assert not (tmp_path / "o").exists()        # refused before anything ran


def test_track_load_step_beyond_capacity_refused(capsys, tmp_path):
    err = one_line_error(capsys, ["track", "--load-step", "60:20", "--out", str(tmp_path)])
    assert err.startswith("tcp-muscle track: error: --load-step 20.0: beyond the muscle's "
                          "capacity")


# -------------------------------------------------------------------------------- FMU kinds


@pytest.fixture(scope="module")
def isometric_fmu():
    from tests.fixtures.fmu_builds import built

    return built("native", causality="isometric")


@pytest.mark.parametrize("command", [["step", "--power", "1", "--load", "1"], ["track"]])
def test_isometric_fmu_refused_by_step_and_track(capsys, tmp_path, isometric_fmu, command):
    err = one_line_error(capsys, [*command, "--fmu", str(isometric_fmu), "--out",
                                  str(tmp_path / "o")])
    assert "an isometric FMU" in err and "length_set" in err
    assert f"{command[0]} needs an isotonic FMU" in err
    assert "tcp-muscle build-fmu --causality isotonic" in err


def test_track_refuses_an_fmu_of_another_drive(capsys, tmp_path, tcp_fmu):
    err = one_line_error(capsys, ["track", "--drive", "voltage", "--fmu", str(tcp_fmu),
                                  "--out", str(tmp_path / "o")])
    assert "an FMU driven by power" in err and "build-fmu --drive voltage" in err


def test_step_fmu_compares_with_the_fmus_own_parameters(capsys, tmp_path):
    from tcp_muscle.fmu_build.build import build_fmu

    q = P.replace(h_conv=2.0 * P.h_conv)      # another model than the preset
    fmu = build_fmu(tmp_path / "Q.fmu", q, validate=False)
    out = tmp_path / "step"
    assert main(["step", "--power", "1", "--load", "0.981", "--duration", "20", "--fmu",
                 str(fmu), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["library_time_constant_s"] == pytest.approx(float(thermal.time_constant(q)))
    assert float(thermal.time_constant(q)) < 0.6 * float(thermal.time_constant(P))
    assert "start values of the FMU" in s["params"]


# ---------------------------------------------------------------------------- texts, advice


def test_params_table_lists_every_unit_and_range(capsys):
    assert main(["params", "--table"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {ln.split()[0]: ln for ln in lines[1:]}
    table = parameter_table()
    assert set(rows) == {r["name"] for r in table}
    for r in table:
        cells = rows[r["name"]].split()
        if r["unit"]:
            assert cells[2] == r["unit"], rows[r["name"]]
        if r["hi"] is not None:
            assert f"{r['hi']:g}" in rows[r["name"]]
    assert "(0, 0.05)" in rows["filament_radius"]


def test_help_names_both_fmi_versions(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "FMI 3.0 or 2.0" in text


def test_calibrate_advice_reads_the_loads_of_its_data(tmp_path, capsys):
    from tcp_muscle.identification import calibrate as C
    from tests.test_calibrate import TRUE, synthetic

    d = synthetic(TRUE, loads=(0.97, 0.981, 0.99))     # three loads, too close together
    f = tmp_path / "three.csv"
    C.write_csv(str(f), d)
    assert main(["calibrate", "--data", str(f)]) == 0
    text = capsys.readouterr().out
    assert "correlated" in text and "3 load(s) (0.97 to 0.99 N)" in text
    assert "two or more different loads" not in text
    one = C.calibrate(synthetic(TRUE, loads=(0.981,)))
    assert any("1 load(s)" in w.message and "two or more different loads" in w.message
               for w in one.warnings)


def test_campaign_cluster_dashboard_takes_a_free_port_without_a_warning():
    import logging
    import socket
    import warnings

    from distributed import LocalCluster

    from tcp_muscle.experiments.campaign.engine import DASHBOARD

    with socket.socket() as busy:
        busy.bind(("", 0))
        port = busy.getsockname()[1]
        busy.listen()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                              dashboard_address=DASHBOARD, silence_logs=logging.ERROR) as c:
                assert c.dashboard_link and f":{port}/" not in c.dashboard_link
        assert not [w for w in caught if "already in use" in str(w.message)]
        # the Dask default it replaces warns when its port is taken (what the user saw)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                              dashboard_address=f":{port}", silence_logs=logging.ERROR):
                pass
        assert [w for w in caught if "already in use" in str(w.message)]


def test_the_command_uses_one_blas_thread_unless_told_otherwise():
    """``tcp_muscle.cli`` sets the BLAS thread counts to 1 before NumPy loads, and keeps a
    number the user's environment gives."""
    probe = ("import os, sys; import tcp_muscle.cli; "
             "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                       check=True)
    assert r.stdout.split() == ["1", "1"]
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       env={**env, "OPENBLAS_NUM_THREADS": "4"}, check=True)
    assert r.stdout.split() == ["4", "1"]
