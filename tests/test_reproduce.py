"""The reproduction command on the reduced grid: every claim row has a value and a verdict,
the figures exist, and the verdict rule behaves as documented."""

from __future__ import annotations

import math
import os

import pytest

from tcp_muscle.cli import main
from tcp_muscle.paper import reproduce as R

REQUIRED = ("12e", "12f", "12g", "13a", "13b", "13c", "13d", "14d", "15a", "15b", "15c", "16",
            "17a", "17b", "17c", "17d", "18c", "18d", "19a", "19b", "20a", "20b", "21a", "21b",
            "22", "22a", "22b", "23a", "23b", "24a", "24b", "concl.")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "--out", str(out), "--quick", "--no-progress"]) == 0
    return out


def _table(out):
    text = (out / "reproduction.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and ln.count("|") == 9
            and not ln.startswith("| fig") and not ln.startswith("|---")]
    return text, [[c.strip() for c in ln.strip("|").split("|")] for ln in rows]


@pytest.mark.slow
def test_every_row_has_value_and_verdict(quick_run):
    text, rows = _table(quick_run)
    assert len(rows) >= 50
    figs = {r[0] for r in rows}
    assert set(REQUIRED) <= figs, set(REQUIRED) - figs
    for fig, claim, paper, model, _unit, _ratio, verdict, reason in rows:
        assert verdict in R.VERDICTS, (fig, claim, verdict)
        assert paper and model and reason, (fig, claim)
        if model == "n/a":          # not evaluable: must say why and not be called reproduced
            assert verdict == "not reproduced"
            assert "Error" in reason or "NOT" in reason, (fig, claim, reason)
        else:
            float(model)


@pytest.mark.slow
def test_figures_exist_and_are_small(quick_run):
    pngs = sorted(f for f in os.listdir(quick_run) if f.endswith(".png"))
    assert len(pngs) >= 11
    for f in pngs:
        size = os.path.getsize(quick_run / f)
        assert 5_000 < size < 400_000, (f, size)
        assert (quick_run / f).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_report_documents_rule_inputs_and_sensitivity(quick_run):
    text, _ = _table(quick_run)
    for needle in ("Verdict rule", "+-25 %", "100 g", "spring index", "wire_rope",
                   "rope_coupling", "R_c0 -20%", "R_c0 +20%", "Sensitivity"):
        assert needle in text, needle


@pytest.mark.slow
def test_known_results_on_reduced_grid(quick_run):
    _, rows = _table(quick_run)
    by = {(r[0], r[1][:30]): r for r in rows}
    fig16 = next(r for r in rows if r[0] == "16" and r[1].startswith("contraction"))
    assert 0.10 < float(fig16[3]) / 100 < 0.20          # 15.6 % with the documented defaults
    bias = next(r for r in rows if r[0] == "15c" and "peaks" in r[1])
    assert abs(float(bias[3]) - 53) < 10 and bias[6] == "reproduced"
    eta = next(r for r in rows if r[0] == "13d")
    assert abs(float(eta[3]) - 1) < 0.1
    assert by  # table parsed


@pytest.mark.parametrize("paper,model,trend,expected", [
    (22.0, 21.0, None, "reproduced"),
    (22.0, 27.4, None, "reproduced"),
    (22.0, 28.0, None, "qualitative trend only"),
    (22.0, 5.0, None, "qualitative trend only"),
    (-0.1, 5.0, None, "not reproduced"),
    (22.0, 22.0, False, "not reproduced"),
    (None, 1.3, True, "reproduced"),
    (None, 1.3, False, "not reproduced"),
    (22.0, None, None, "not reproduced"),
    (22.0, math.nan, None, "not reproduced"),
])
def test_verdict_rule(paper, model, trend, expected):
    assert R.judge(paper, model, trend) == expected


def test_sweep_records_physical_failures_instead_of_crashing():
    # 2 x 2 coil under 100 g at 120 degC exceeds the strain limit: recorded, not raised
    pt = R.evaluate(R.hier_2ply(), R.LOAD, R.T_HOT, R.T_CYCLE_LO)
    assert pt.strain is None and pt.errors and "OverloadError" in pt.errors[0]
    assert pt.stiffness is not None           # the cold state solved


def test_build_keeps_spring_index():
    from tcp_muscle.model.parameters import rope_envelope_radius

    for ch in (dict(filament_radius=0.25e-3), dict(n_bundles=15, m_filaments=15)):
        p = R.build(R.BASE, **ch)
        assert p.coil_radius / rope_envelope_radius(p) == pytest.approx(
            R.presets.FEM_SPRING_INDEX)
