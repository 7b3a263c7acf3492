"""Line numbers of the tables and keys of a TOML text, which ``tomllib`` does not report."""

from __future__ import annotations

import re
from typing import Any

__all__ = ["Locator"]

_KEY_PART = r'(?:[A-Za-z0-9_\-]+|"[^"]*"|\'[^\']*\')'
_DOTTED = rf"{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*"
_KEY_RE = re.compile(rf"^\s*({_DOTTED})\s*=")
_ARRAY_HEADER_RE = re.compile(rf"^\s*\[\[\s*({_DOTTED})\s*\]\]")
_TABLE_HEADER_RE = re.compile(rf"^\s*\[\s*({_DOTTED})\s*\]")
_PART_RE = re.compile(_KEY_PART)


def _key_parts(dotted: str) -> tuple[str, ...]:
    return tuple(p.strip("\"'") for p in _PART_RE.findall(dotted))


class Locator:
    """Line numbers of tables and keys in TOML text (``tomllib`` reports none).

    Paths are tuples as in the parsed data, with array-of-tables elements numbered:
    ``("scenario", 2, "map", "width")``. A path that was not written out (an inline table's
    key, a default) resolves to the nearest written ancestor. Limits: a line inside a
    multi-line string or array that looks like ``key =`` is taken for a key; literal
    keys containing dots or brackets are split naively.

    Examples
    --------
    >>> loc = Locator('[suite]\\nname = "x"\\n\\n[[scenario]]\\nagents = { count = 2 }\\n')
    >>> loc.line(("suite", "name")), loc.line(("scenario", 0, "agents", "count"))
    (2, 5)
    """

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.where: dict[tuple[Any, ...], int] = {}
        self.events: list[int] = []  # lines holding a header or a key
        counts: dict[tuple[str, ...], int] = {}
        table: tuple[Any, ...] = ()
        in_string: str | None = None
        for number, raw in enumerate(self.lines, start=1):
            if in_string is not None:  # skip the inside of a multi-line string
                if raw.count(in_string) % 2 == 1:
                    in_string = None
                continue
            m = _ARRAY_HEADER_RE.match(raw)
            if m:
                names = _key_parts(m.group(1))
                counts[names] = counts.get(names, 0) + 1
                table = self._resolve(names, counts)
                self._mark(table, number)
                continue
            m = _TABLE_HEADER_RE.match(raw)
            if m:
                table = self._resolve(_key_parts(m.group(1)), counts)
                self._mark(table, number)
                continue
            m = _KEY_RE.match(raw)
            if m:
                self._mark(table + _key_parts(m.group(1)), number)
                rest = raw[m.end() :]
                for quote in ('"""', "'''"):
                    if rest.count(quote) % 2 == 1:
                        in_string = quote

    @staticmethod
    def _resolve(names: tuple[str, ...], counts: dict[tuple[str, ...], int]) -> tuple[Any, ...]:
        # an array-of-tables name along the way stands for its latest element
        out: list[Any] = []
        for i, name in enumerate(names):
            out.append(name)
            n = counts.get(names[: i + 1])
            if n:
                out.append(n - 1)
        return tuple(out)

    def _mark(self, path: tuple[Any, ...], number: int) -> None:
        self.where.setdefault(path, number)
        self.events.append(number)

    def line(self, path: tuple[Any, ...]) -> int | None:
        """Line of ``path`` or of its nearest ancestor that appears in the text."""
        for n in range(len(path), 0, -1):
            found = self.where.get(path[:n])
            if found is not None:
                return found
        return None

    def value_line(self, path: tuple[Any, ...], literal: str) -> int | None:
        """Line where ``literal`` occurs in the value of key ``path`` (an array element on
        its own line), or the key's line."""
        start = self.line(path)
        if start is None:
            return None
        end = next((e for e in self.events if e > start), len(self.lines) + 1)
        quoted = (f'"{literal}', f"'{literal}")
        for number in range(start, end):
            if any(q in self.lines[number - 1] for q in quoted):
                return number
        return start
