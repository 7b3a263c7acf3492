"""Plain-text and markdown tables and headings, as the compare and paired commands print them."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["MISSING", "format_heading", "format_table"]

MISSING = "—"
"""How a missing value (NaN) is shown in a table."""


def format_table(headers: Sequence[str], rows: Sequence[Sequence[str]], fmt: str) -> str:
    """A table of strings: a markdown pipe table for ``fmt == "markdown"``, else plain text
    with left-aligned columns two spaces apart, every line indented by two spaces.

    Examples
    --------
    >>> print(format_table(["a", "bb"], [["1", "2"]], "markdown"), end="")
    | a | bb |
    |---|---|
    | 1 | 2 |
    >>> print(format_table(["a", "bb"], [["100", "2"]], "text"), end="")
      a    bb
      100  2
    """
    if fmt == "markdown":
        out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
        out += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(out) + "\n"
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return "\n".join("  " + ln for ln in lines) + "\n"


def format_heading(text: str, fmt: str) -> str:
    """A section heading: ``### text`` in markdown, ``text:`` in plain text.

    Examples
    --------
    >>> format_heading("Runs that changed", "text")
    '\\nRuns that changed:\\n'
    """
    return f"\n### {text}\n\n" if fmt == "markdown" else f"\n{text}:\n"
