"""The README's and docs/controllers.md's headline figures come from a run
(:mod:`tcp_muscle.experiments.headline`): the long test runs the standard scenario and fails
when a marked figure drifts from what the code computes; the quick ones check the comparison."""

from __future__ import annotations

from pathlib import Path

import pytest

from tcp_muscle.experiments import headline

ROOT = Path(__file__).resolve().parents[1]
FIGURES = {"mpc": 0.0099560, "pid": 0.0172913, "replanning": 0.0099474,
           "bound": 0.0093860}


def test_every_headline_text_is_marked_in_the_documents():
    names = set()
    for doc in headline.DOCUMENTS:
        names |= set(headline.marked((ROOT / doc).read_text(encoding="utf-8")))
    assert names == set(headline.texts(FIGURES))


def test_a_drifted_figure_is_found_and_rewritten(tmp_path):
    for doc in headline.DOCUMENTS:
        (tmp_path / doc).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / doc).write_text((ROOT / doc).read_text(encoding="utf-8"), encoding="utf-8")
    drifted = dict(FIGURES, mpc=FIGURES["replanning"] * 1.011)   # 1.1 % above re-planning
    new = headline.texts(drifted)
    diff = headline.differences(tmp_path, new)
    assert len(diff) == 2 and "1.1 %" in diff[0]
    for doc in headline.DOCUMENTS:
        p = tmp_path / doc
        p.write_text(headline.rewrite(p.read_text(encoding="utf-8"), new), encoding="utf-8")
    assert headline.differences(tmp_path, new) == []
    # the rewritten paragraph is still one paragraph: no line starts with a marker
    text = (tmp_path / "README.md").read_text(encoding="utf-8")
    assert not any(ln.startswith(("<!-- headline", "<!-- /headline")) for ln in
                   text.splitlines())


def test_agree_allows_one_unit_of_the_last_digit_only():
    assert headline.agree("RMSE 0.0100 (0.58x)", "RMSE 0.0101 (0.58x)")
    assert not headline.agree("RMSE 0.0100 (0.58x)", "RMSE 0.0102 (0.58x)")
    assert not headline.agree("RMSE 0.0100 for the PID", "RMSE 0.0100 for the MPC")


@pytest.mark.long
def test_documents_hold_the_figures_of_a_run():
    f = headline.figures()
    assert headline.differences(ROOT, headline.texts(f)) == []
