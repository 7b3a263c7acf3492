"""Tests of mapfbench.texttable: the tables and headings of compare and paired."""

from __future__ import annotations

from mapfbench.texttable import format_heading, format_table


def test_markdown_table_is_a_pipe_table():
    text = format_table(["scenario", "n"], [["s1", "10"], ["s22", "3"]], "markdown")
    assert text == "| scenario | n |\n|---|---|\n| s1 | 10 |\n| s22 | 3 |\n"


def test_text_table_aligns_columns_to_the_widest_cell():
    text = format_table(["a", "metric"], [["long-name", "x"], ["b", "yy"]], "text")
    assert text.splitlines() == [
        "  a          metric",
        "  long-name  x",
        "  b          yy",
    ]
    # trailing blanks of the last column are cut
    assert format_table(["a", "b"], [["1", ""]], "text") == "  a  b\n  1\n"


def test_headings_per_format():
    assert format_heading("Unchanged", "markdown") == "\n### Unchanged\n\n"
    assert format_heading("Unchanged", "text") == "\nUnchanged:\n"
