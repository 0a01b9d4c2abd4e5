"""identify on bad data: a one-line error naming the problem and exit code 2, as the other
commands; no traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tcp_muscle.cli import main
from tcp_muscle.identification.data import read_run
from tcp_muscle.identification.simulate import simulate
from tcp_muscle.model import presets

P = presets.paper_3x3()


def _table(n=40, length_scale=1.0, T_offset=0.0, **drop):
    """A consistent run (the preset's own response to a power step) as CSV columns."""
    from tcp_muscle.identification.data import make_run

    m = max(n, 40)
    t = np.arange(m) * 0.5
    Pw = np.where(t >= 2.0, 2.0, 0.0)
    r = make_run("x", t, Pw, np.full(m, 0.1), np.full(m, 0.5), np.full(m, 298.15))
    s = simulate(P, r, 298.15)
    cols = {"time": t, "P_heat": Pw, "length": s.length * length_scale, "F_load": r.F_load,
            "T_amb": r.T_amb, "T": s.T + T_offset}
    cols = {k: v[:n] for k, v in cols.items()}
    for k in drop:
        cols.pop(k)
    return cols


def _write(path, cols, header=None, edit=None):
    names = list(cols)
    rows = [[repr(float(v)) for v in row] for row in zip(*cols.values(), strict=True)]
    if edit:
        edit(rows)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(header or names) + "\n")
        for row in rows:
            fh.write(",".join(row) + "\n")
    return str(path)


def _swap_times(rows):
    rows[5][0], rows[6][0] = rows[6][0], rows[5][0]


def _inf_length(rows):
    rows[7][2] = "inf"


def _text_power(rows):
    rows[3][1] = "two"


CASES = {
    "missing column": (dict(length=1), None, None, [], "missing column(s) ['length']"),
    "time not increasing": ({}, None, _swap_times, [], "time must be increasing"),
    "infinite length": ({}, None, _inf_length, [], "line 9, column 'length' [m]"),
    "non-numeric power": ({}, None, _text_power, [], "'two' is not a number"),
    "unknown unit in header": ({}, ["time", "P_heat", "length [in]", "F_load", "T_amb", "T"],
                               None, [], "length must be in one of ['m', 'mm'"),
    "load in grams": ({}, ["time", "P_heat", "length", "F_load [g]", "T_amb", "T"], None, [],
                      "a load is a force: give it in N"),
    "no load": (dict(F_load=1), None, None, [], "no column 'F_load' [N]"),
    "load twice": ({}, None, None, ["--load", "0.5"], "use one of them"),
    "unknown fit name": ({}, None, None, ["--fit", "E1"], "fit parameter 'E1' is unknown"),
    "bad sigma": ({}, None, None, ["--sigma-length", "-1"], "--sigma-length -1.0"),
    "fmu suffix": ({}, None, None, ["--fmu", "out.zip"], "must end in .fmu"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_data_one_line_exit_2(case, tmp_path, capsys):
    drop, header, edit, extra, expect = CASES[case]
    f = _write(tmp_path / "run.csv", _table(**drop), header, edit)
    rc = main(["identify", "--data", f, *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert err.startswith("tcp-muscle identify: error:") and expect in err, err


def test_celsius_and_millimetres_are_refused_with_the_unit(tmp_path, capsys):
    f = _write(tmp_path / "c.csv", _table(T_offset=-273.15))
    assert main(["identify", "--data", f]) == 2
    assert "temperatures are in kelvin" in capsys.readouterr().err
    f = _write(tmp_path / "mm.csv", _table(length_scale=1e3))
    assert main(["identify", "--data", f]) == 2
    err = capsys.readouterr().err
    assert "lengths are in metres" in err and "coil_length = 0.1 m" in err


def test_too_few_samples_and_missing_file(tmp_path, capsys):
    f = _write(tmp_path / "short.csv", _table(n=5))
    assert main(["identify", "--data", f]) == 2
    assert "at least 10" in capsys.readouterr().err
    assert main(["identify", "--data", str(tmp_path / "none.csv")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_subprocess_no_traceback(tmp_path):
    f = _write(tmp_path / "run.csv", _table(), edit=_swap_times)
    r = subprocess.run([sys.executable, "-m", "tcp_muscle.cli", "identify", "--data", f],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "line 8" in r.stderr          # the header is line 1: row 7 is line 8


def test_units_in_headers_are_read(tmp_path):
    cols = _table()
    f = _write(tmp_path / "u.csv", cols, header=["time [s]", "P_heat [W]", "length [m]",
                                                 "F_load [N]", "T_amb [K]", "T [K]"])
    r = read_run(f)
    np.testing.assert_array_equal(r.length, cols["length"])
    assert r.T is not None and r.power_changes == 1


def test_voltage_and_current_give_the_power(tmp_path):
    cols = _table()
    P = cols.pop("P_heat")
    V = np.where(P > 0, 4.0, 0.0)
    cols = {"voltage": V, "current": np.where(V > 0, P / 4.0, 0.0), **cols}
    f = _write(tmp_path / "vi.csv", cols, header=["voltage [V]", "current [A]", "time",
                                                  "length", "F_load", "T_amb", "T"])
    np.testing.assert_allclose(read_run(f).P_heat, P, rtol=1e-15)


def test_case_insensitive_names_and_units_converted_with_a_note(tmp_path):
    cols = _table()
    conv = dict(cols, time=cols["time"] * 1e3, P_heat=cols["P_heat"] * 1e3,
                length=cols["length"] * 1e3, T_amb=cols["T_amb"] - 273.15,
                T=cols["T"] - 273.15)
    f = _write(tmp_path / "c.csv", conv, header=["Time [ms]", "p_heat [mW]", "LENGTH [mm]",
                                                 "F_Load", "t_amb [degC]", "T [°C]"])
    r = read_run(f)
    np.testing.assert_allclose(r.length, cols["length"], rtol=1e-12)
    np.testing.assert_allclose(r.time, cols["time"], rtol=1e-12)
    np.testing.assert_allclose(r.T, cols["T"], rtol=1e-12)
    np.testing.assert_allclose(r.P_heat, cols["P_heat"], rtol=1e-12)
    assert any("'LENGTH [mm]' converted from mm to m" in n for n in r.notes)
    assert any("converted from °C to K (+ 273.15)" in n for n in r.notes)


def test_repeated_time_stamps_are_a_step(tmp_path):
    cols = _table()
    t, Pw = cols["time"], cols["P_heat"]
    k = int(np.argmax(Pw > 0))                     # first sample with power
    rows = {c: np.insert(v, k, v[k]) for c, v in cols.items()}
    rows["time"][k] = rows["time"][k + 1] = 0.5 * (t[k - 1] + t[k])   # two rows at the switch
    rows["P_heat"][k] = 0.0
    r = read_run(_write(tmp_path / "s.csv", rows))
    assert len(r) == len(t) + 1 - 1 and r.P_heat[k] == Pw[k]
    assert r.time[k] == 0.5 * (t[k - 1] + t[k]) and r.P_heat[k - 1] == 0.0
    assert any("1 repeated time stamp(s) read as power steps" in n for n in r.notes)


def _json_file(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text, expect", [
    ("{'h_conv': 3}", "not valid JSON"),
    ("[1, 2, 3]", "holds a JSON list, not an object"),
])
def test_params_file_errors_name_the_file(tmp_path, capsys, text, expect):
    f = _json_file(tmp_path / "p.json", text)
    data = _write(tmp_path / "run.csv", _table())
    for argv in (["identify", "--data", data], ["calibrate", "--data", data]):
        assert main([*argv, "--params", f]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"parameter file {f}" in err and expect in err


def test_calibrate_missing_file_is_one_line_naming_it(tmp_path, capsys):
    missing = str(tmp_path / "nope.csv")
    assert main(["calibrate", "--data", missing]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--data {missing!r}: no such file" in err
    assert main(["identify", "--data", missing, "--params", str(tmp_path / "no.json")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.slow
def test_validate_scores_held_out_runs_in_json(tmp_path, capsys):
    good = _write(tmp_path / "fit.csv", _table(n=80))
    held = _write(tmp_path / "held.csv", _table(n=60))
    off = _write(tmp_path / "off.csv", _table(n=60, T_offset=5.0))
    rc = main(["identify", "--data", good, "--validate", held, "--validate", off,
               "--fit", "h_conv", "--sigma-length", "1e-6", "--sigma-T", "0.05", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    val = doc["validation"]
    assert [(v["run"].endswith(n), v["output"]) for v, n in
            zip(val, ["held.csv", "held.csv", "off.csv", "off.csv"], strict=True)] == [
        (True, "length"), (True, "T"), (True, "length"), (True, "T")]
    assert all(v["fitted"] is False for v in val)
    # the thermocouple of the third run reads 5 K high: only that run fails validation
    assert {(w["kind"], tuple(w["runs"])) for w in doc["warnings"]} == {("validation", (off,))}
    assert any("T residual RMS" in w["message"] for w in doc["warnings"])
    # the thermal structure compared and written, the LTI model at the runs' mean input
    assert doc["structures"]["chosen"] in ("one-linear", "one-natural", "two-linear")
    lti = doc["lti"]
    assert lti["thermal"]["gain"] > 0 > lti["length"]["gain"]      # heating shortens
    assert lti["operating_point"]["F_load"] == pytest.approx(0.5)
