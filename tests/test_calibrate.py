"""Calibration: recovery of known parameters from synthetic data, the Fig. 16 preset, and the
one-line errors (exit code 2) for bad data."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tcp_muscle.cli import main
from tcp_muscle.identification import calibrate as C
from tcp_muscle.model import Params, coil_equilibrium, presets

NOISE = 1e-3
TRUE = dict(coil_radius=1.40e-3, thermal_torsion_efficiency=0.8)


def synthetic(true: dict, loads=(0.5, 0.981, 1.5), n=12, noise=NOISE) -> C.HeatingData:
    p = presets.paper_3x3(**true)
    T = np.tile(np.linspace(300.0, 393.15, n), len(loads))
    F = np.repeat(loads, n)
    clean = C.model_actuation_strain(p, C.make_data(T, F, np.zeros_like(T)))
    rng = np.random.default_rng(0)
    return C.make_data(T, F, clean + rng.normal(0.0, noise, T.size))


@pytest.fixture(scope="module")
def fit2():
    return C.calibrate(synthetic(TRUE), presets.paper_3x3())


def test_recovers_known_parameters_within_3_sigma_and_2_percent(fit2):
    assert fit2.success
    for name, v, s in zip(fit2.names, fit2.values, fit2.sigma, strict=True):
        assert abs(v - TRUE[name]) <= 3 * s, (name, v, s)
        assert abs(v / TRUE[name] - 1) <= 0.02, (name, v)
    # the start was 8 % / 25 % away: the fit really moved
    assert abs(fit2.start[0] / TRUE["coil_radius"] - 1) > 0.05


def test_statistics_are_consistent(fit2):
    # residual RMS ~ injected noise; s from the residuals; symmetric unit-diagonal correlation
    assert 0.5 * NOISE < fit2.rms < 1.5 * NOISE
    assert fit2.dof == fit2.n_points - 2
    assert np.allclose(np.diag(fit2.correlation), 1.0)
    assert np.allclose(fit2.correlation, fit2.correlation.T)
    assert -1.0 <= fit2.correlation[0, 1] <= 1.0
    assert np.all(fit2.sigma > 0)


def test_sigma_scales_with_noise():
    true = dict(coil_radius=1.40e-3)      # a well-specified one-parameter model
    a = C.calibrate(synthetic(true, noise=1e-3), fit=("coil_radius",))
    b = C.calibrate(synthetic(true, noise=4e-3), fit=("coil_radius",))
    assert 2.5 < b.sigma[0] / a.sigma[0] < 6.0


def test_optional_bias_angle_fit():
    true = dict(coil_radius=1.28286e-3, bias_angle=np.deg2rad(50.0))
    rep = C.calibrate(synthetic(true), fit=("bias_angle",))
    assert abs(rep.values[0] - true["bias_angle"]) <= 3 * rep.sigma[0]
    assert abs(rep.values[0] / true["bias_angle"] - 1) <= 0.02


def test_fig16_preset_hits_headline_and_differs_from_paper():
    p, rep = C.calibrated_fig16()
    T, F, c = C.FIG16_POINT
    assert coil_equilibrium(p, T, F).actuation_strain == pytest.approx(c, abs=1e-6)
    raw = C.uncalibrated_paper()
    assert raw == presets.paper_3x3()
    assert coil_equilibrium(raw, T, F).actuation_strain < 0.2
    assert rep.names == ("coil_radius",) and rep.sigma[0] > 0
    # only the coil radius differs
    diff = {k for k, v in p.to_dict().items() if raw.to_dict()[k] != v}
    assert diff == {"coil_radius"}
    assert len(C.side_by_side()) == 2


def test_cli_writes_params_readable_by_from_json(tmp_path, capsys):
    data = tmp_path / "d.csv"
    C.write_csv(str(data), synthetic(TRUE))
    out = tmp_path / "p.json"
    assert main(["calibrate", "--data", str(data), "--out", str(out)]) == 0
    q = Params.from_json(str(out))
    assert q.coil_radius == pytest.approx(TRUE["coil_radius"], rel=0.02)
    text = capsys.readouterr().out
    assert "+-" in text and "correlation" in text and "RMS" in text


BAD = {
    "missing": ("temperature,load\n300,1\n", "missing column"),
    "nonnumeric": ("temperature,load,actuation_strain\n300,abc,0.1\n310,1,0.1\n320,1,0\n",
                   "'abc' is not a number"),
    "nan": ("temperature,load,actuation_strain\n300,1,nan\n310,1,0.1\n320,1,0\n",
            "not a finite number"),
    "few": ("temperature,load,actuation_strain\n300,1,0.0\n", "need more points than parameters"),
    "negative": ("temperature,load,actuation_strain\n300,-1,0\n310,1,0.1\n320,1,0\n",
                 "negative"),
    "overload": ("temperature,load,actuation_strain\n300,50,0\n310,50,0.1\n320,50,0.1\n",
                 "beyond the muscle's capacity of"),
    "celsius": ("temperature,load,actuation_strain\n30,1,0\n60,1,0.1\n90,1,0.1\n", "kelvin"),
    "empty": ("temperature,load,actuation_strain\n", "no data rows"),
    "percent": ("temperature,load,actuation_strain\n300,1,0\n350,1,8.5\n390,1,19\n",
                "not percent (8.5 % is 0.085)"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_data_one_line_exit_2(tmp_path, case, capsys):
    """In this process (``main``, as the ``tcp-muscle`` script calls it: an exception it lets
    through fails the test); test_docs.py runs a bad argument as a separate process."""
    text, needle = BAD[case]
    f = tmp_path / f"{case}.csv"
    f.write_text(text)
    code = main(["calibrate", "--data", str(f)])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0]


def test_bad_fit_name_and_api_errors():
    d = synthetic(TRUE, n=3)
    with pytest.raises(ValueError, match="unknown"):
        C.calibrate(d, fit=("E1",))
    with pytest.raises(ValueError, match="sigma"):
        C.calibrate(d, sigma=-1.0)
    with pytest.raises(ValueError, match="different lengths"):
        C.make_data([300, 310], [1.0], [0.0, 0.0])


def test_fig16_preset_stores_the_fitted_coil_radius():
    """``paper_3x3_fig16`` runs no fit: its stored coil radius is the fit's result, re-fitted
    here (to 1e-6 relative, far inside the fit's own 4.6 % uncertainty), and the preset still
    hits the headline it was fitted to."""
    p, rep = C.calibrated_fig16()
    assert presets.FIG16_COIL_RADIUS == pytest.approx(p.coil_radius, rel=1e-6)
    assert rep.sigma[0] / p.coil_radius > 1e-3
    q = presets.paper_3x3_fig16()
    assert q == p.replace(coil_radius=presets.FIG16_COIL_RADIUS)
    T, F, c = C.FIG16_POINT
    assert coil_equilibrium(q, T, F).actuation_strain == pytest.approx(c, abs=1e-5)


# ---------------------------------------------------------------------------------------------
# what the column means, and the fit telling the truth about itself
# ---------------------------------------------------------------------------------------------


def test_old_column_name_is_read_as_actuation_strain_with_a_warning(tmp_path, capsys):
    d = synthetic(TRUE)
    new, old = tmp_path / "new.csv", tmp_path / "old.csv"
    C.write_csv(str(new), d)
    old.write_text(new.read_text().replace("actuation_strain", "contraction", 1))
    a, b = C.calibrate_file(str(new)), C.calibrate_file(str(old))
    np.testing.assert_allclose(a.values, b.values, rtol=1e-12)
    assert not any("rename" in n for n in a.notes)
    assert any("column 'contraction' is read as the actuation strain" in n
               and "rename it 'actuation_strain'" in n for n in b.notes)
    assert main(["calibrate", "--data", str(old)]) == 0
    assert "NOTE: data file" in capsys.readouterr().out


def test_implausibly_large_fraction_is_warned_about():
    d = C.make_data([300.0, 350.0, 390.0], [1.0] * 3, [0.0, 0.3, 0.62])
    assert any("implausible" in n and "not percent" in n for n in d.notes)
    assert C.make_data([300.0, 390.0], [1.0] * 2, [0.0, 0.2]).notes == ()


def test_single_load_warns_about_the_correlated_pair(tmp_path, capsys):
    d = synthetic(TRUE, loads=(0.981,))
    rep = C.calibrate(d)
    pair = [w.message for w in rep.warnings
            if "coil_radius and thermal_torsion_efficiency are correlated" in w.message]
    assert len(pair) == 1 and "different loads" in pair[0]
    # the single-load answer is far off, and the warnings say so
    assert abs(rep.values[0] / TRUE["coil_radius"] - 1) > 0.05
    assert any(w.kind == "excitation" and w.message.startswith("coil_radius")
               and "relative uncertainty" in w.message for w in rep.warnings)
    f, out = tmp_path / "one.csv", tmp_path / "one.json"
    C.write_csv(str(f), d)
    assert main(["calibrate", "--data", str(f), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert ("warning(s)" in text
            and "WARNING (correlation): coil_radius and thermal_torsion_efficiency" in text)
    doc = json.loads(out.read_text())
    assert any(w["kind"] == "correlation" and "correlated" in w["message"]
               and w["parameters"] == ["coil_radius", "thermal_torsion_efficiency"]
               for w in doc["calibration"]["warnings"])
    Params.from_json(str(out))                     # still loadable with --params


def test_parameter_on_its_bound_is_warned_about():
    # data of an efficiency of 0.01, outside the fit's bounds [0.05, 5]
    rep = C.calibrate(synthetic(dict(thermal_torsion_efficiency=0.01)),
                      fit=("thermal_torsion_efficiency",))
    assert rep.values[0] == pytest.approx(0.05)
    assert any(w.kind == "bound"
               and w.message.startswith("thermal_torsion_efficiency = 0.05 ended on its lower")
               for w in rep.warnings)


def test_well_posed_fit_has_no_warning():
    rep = C.calibrate(synthetic(dict(coil_radius=1.40e-3)), fit=("coil_radius",))
    assert rep.warnings == ()
    assert "warning" not in rep.text()


def test_column_names_are_read_regardless_of_case(tmp_path):
    d = synthetic(TRUE)
    f = tmp_path / "upper.csv"
    C.write_csv(str(f), d)
    f.write_text(f.read_text().replace("temperature,load,actuation_strain",
                                       "Temperature,LOAD,Actuation_Strain", 1))
    e = C.read_csv(str(f))
    np.testing.assert_array_equal(e.actuation_strain, d.actuation_strain)
