"""docs/controllers.md's results tables and settling times come from the headline run
(:func:`tcp_muscle.experiments.headline.tables`): the quick tests check that every table is
marked, that a drifted figure is found and rewritten as a table; the long test runs the
standard scenario and fails when a marked table differs from what the code computes."""

from __future__ import annotations

from pathlib import Path

import pytest

from tcp_muscle.experiments import headline

ROOT = Path(__file__).resolve().parents[1]


def _summary(rmse: float, settled: float, T: float, energy: float, settle: list) -> dict:
    kinds = ["reference"] * 4 + ["load", "reference"]
    times = [5.0, 35.0, 65.0, 95.0, 120.0, 225.0]
    return {"rmse": rmse, "max_abs_error_settled": settled, "max_temperature": T,
            "limit_violations": 0, "energy_J": energy,
            "settling_times": [{"time": t, "kind": k, "settling_time": s}
                               for t, k, s in zip(times, kinds, settle, strict=True)]}


SUMMARIES = {
    "mpc": _summary(0.0099561, 0.00029, 385.81, 492.62, [2.0, 1.8, 8.4, 1.2, 3.6, 5.6])
    | {"rmse_replanning": 0.0099474, "rmse_bound": 0.0093859},
    "pid": _summary(0.0172913, 0.01422, 385.89, 497.60, [5.2, 4.2, 12.4, 2.8, 3.6, 9.6]),
}


def _copy(tmp_path: Path) -> None:
    for doc in headline.DOCUMENTS:
        (tmp_path / doc).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / doc).write_text((ROOT / doc).read_text(encoding="utf-8"), encoding="utf-8")


def test_every_table_is_marked_and_none_stale_ones_remain():
    text = (ROOT / "docs/controllers.md").read_text(encoding="utf-8")
    assert set(headline.marked(text, tables=True)) == set(headline.tables(SUMMARIES))
    assert "The table above is older" not in text


def test_tables_are_computed_from_the_summaries():
    t = headline.tables(SUMMARIES)
    rows = t["results"].splitlines()
    assert rows[2].split("|")[2].strip() == "0.017291"     # the PID's RMSE
    assert rows[3].split("|")[2].strip() == "0.009956"     # the MPC's
    ratio = float(t["bound"].splitlines()[3].split("|")[3])
    assert ratio == pytest.approx(0.0099561 / 0.0172913, abs=5e-4)
    assert "load step at 120 s 3.6 / 3.6" in " ".join(t["settling"].split())


def test_a_drifted_table_is_found_and_rewritten(tmp_path):
    _copy(tmp_path)
    drifted = {"mpc": SUMMARIES["mpc"] | {"rmse": 0.0101}, "pid": SUMMARIES["pid"]}
    new = headline.tables(drifted)
    diff = headline.differences(tmp_path, new, tables=True)
    assert len(diff) == 2 and all("0.010100" in d for d in diff)   # results and bound
    p = tmp_path / "docs/controllers.md"
    p.write_text(headline.rewrite_tables(p.read_text(encoding="utf-8"), new), encoding="utf-8")
    assert headline.differences(tmp_path, new, tables=True) == []
    # a table stays a markdown table: a blank line between it and each marker
    lines = p.read_text(encoding="utf-8").splitlines()
    for i, ln in enumerate(lines):
        if ln.startswith("<!-- headline-table:"):
            assert lines[i + 1] == "" and lines[i + 2]
        if ln == "<!-- /headline-table -->":
            assert lines[i - 1] == ""


@pytest.mark.long
def test_documents_hold_the_tables_of_a_run():
    s = headline.runs()
    assert headline.differences(ROOT, headline.tables(s), tables=True) == []
    assert headline.differences(ROOT, headline.texts(headline.figures(s))) == []
