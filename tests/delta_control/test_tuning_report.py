"""Report section 7 regenerates alone: replace_section swaps only the text between its markers."""

from __future__ import annotations

from delta_control.sweep.tuning_report import BEGIN, END, replace_section


def test_section_is_inserted_before_the_footer_then_replaced_in_place() -> None:
    doc = "# Report\n\n## 6. Targets\n\ntext\n\n_Report generated in 50 s._\n"
    first = replace_section(doc, f"{BEGIN}\n## 7. old\n{END}\n")
    assert first.index("## 6. Targets") < first.index(BEGIN) < first.index(END) < first.index("_Report generated")
    second = replace_section(first, f"{BEGIN}\n## 7. new\n{END}\n")
    assert "## 7. old" not in second and second.count(BEGIN) == 1 and "## 7. new" in second
    assert second.replace("## 7. new", "## 7. old") == first  # nothing else moved
    assert replace_section("# no footer\n", f"{BEGIN}\nx\n{END}\n").endswith(f"{END}\n")
