"""``calibrate`` and ``identify`` refuse data whose loads exceed the muscle's capacity with the
one-line overload error of ``equilibrium``, ``step`` and ``track``: the capacity named is the
library's (:func:`tcp_muscle.model.load_capacity`) at the point's temperature (calibrate: the
data point's; identify: the run's ambient), and a load just below it is not refused."""

from __future__ import annotations

import numpy as np
import pytest

from tcp_muscle.cli import main
from tcp_muscle.cli.common import check_data_loads
from tcp_muscle.model import load_capacity, presets

P = presets.paper_3x3()


def one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def test_calibrate_refuses_a_point_beyond_the_capacity_at_its_temperature(capsys, tmp_path):
    cap_hot = load_capacity(P, 393.15)
    assert cap_hot < 2.5 < load_capacity(P, 298.15)   # 2.5 N: carried cold, not at 393 K
    f = tmp_path / "curve.csv"
    f.write_text("temperature,load,actuation_strain\n298.15,2.5,0.0\n343.15,2.5,0.01\n"
                 "393.15,2.5,0.02\n", encoding="utf-8")
    err = one_line_error(capsys, ["calibrate", "--data", str(f)])
    assert err == (f"tcp-muscle calibrate: error: --data {f}, row 3: load 2.5 N: beyond the "
                   f"muscle's capacity of {cap_hot:.4g} N at 393.15 K (the overload limit: "
                   "rope surface strain above strain_limit 0.1, or the coil pulled straight)")


def _run_file(path, loads, ambient=298.15):
    t = np.arange(len(loads)) * 0.5
    rows = [f"{x:g},1.0,0.05,{F:g},{ambient:g}" for x, F in zip(t, loads, strict=True)]
    path.write_text("time_s,P_heat_W,length_m,F_load,T_amb\n" + "\n".join(rows) + "\n",
                    encoding="utf-8")
    return path


@pytest.mark.parametrize("flag", ["--data", "--validate"])
def test_identify_refuses_a_run_load_beyond_the_capacity_at_its_ambient(capsys, tmp_path, flag):
    cap = load_capacity(P, 298.15)
    good = _run_file(tmp_path / "good.csv", [1.0] * 40)
    bad = _run_file(tmp_path / "bad.csv", [1.0] * 20 + [1.01 * cap] * 20)
    argv = ["identify", "--data", str(bad if flag == "--data" else good)]
    if flag == "--validate":
        argv += ["--validate", str(bad)]
    err = one_line_error(capsys, argv)
    assert err.startswith(f"tcp-muscle identify: error: {flag} {bad}, t = 10 s: load ")
    assert f"beyond the muscle's capacity of {cap:.4g} N at 298.15 K" in err


def test_a_load_just_below_the_capacity_is_not_refused():
    for T in (298.15, 393.15):
        cap = load_capacity(P, T)
        check_data_loads(P, [("here", 0.999 * cap, T)])
        with pytest.raises(ValueError, match=f"here: load .* capacity of {cap:.4g} N"):
            check_data_loads(P, [("here", 0.5, T), ("here", 1.001 * cap, T)])
