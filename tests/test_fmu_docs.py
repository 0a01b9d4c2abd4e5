"""docs/fmu.md's variable table is the generated one (same metadata as the FMU)."""

from __future__ import annotations

from pathlib import Path

from tcp_muscle.fmu_build.variables import markdown_table, markdown_variant_table

DOC = Path(__file__).resolve().parents[1] / "docs" / "fmu.md"


def test_docs_variable_table_is_generated():
    text = DOC.read_text(encoding="utf-8")
    begin = "<!-- BEGIN GENERATED VARIABLE TABLE -->\n"
    end = "<!-- END GENERATED VARIABLE TABLE -->"
    block = text.split(begin, 1)[1].split(end, 1)[0]
    assert block == markdown_table(), (
        "regenerate the table in docs/fmu.md from tcp_muscle.fmu_build.variables.markdown_table()")


def test_docs_variant_table_is_generated():
    """The variables of the voltage and current drives and of two thermal nodes."""
    text = DOC.read_text(encoding="utf-8")
    begin = "<!-- BEGIN GENERATED VARIANT TABLE -->\n"
    end = "<!-- END GENERATED VARIANT TABLE -->"
    block = text.split(begin, 1)[1].split(end, 1)[0]
    assert block == markdown_variant_table(), (
        "regenerate the variant table in docs/fmu.md from "
        "tcp_muscle.fmu_build.variables.markdown_variant_table()")
    for name in ("`V`", "`I`", "`R`", "`T_surface`", "`der(T_surface)`"):
        assert name in block
