"""Typed reads from a parsed suite file that record each problem as a located SuiteError."""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from mapfbench import movingai
from mapfbench.errors import FormatError, SolverError, SuiteError, UnknownSolverError
from mapfbench.scenario.locate import Locator
from mapfbench.solvers import SolverSpec, parse_spec

__all__ = ["BAD", "REQUIRED", "Checker", "show", "type_name"]


class _Bad:
    """Marker of a value that failed validation (its error is already recorded)."""


BAD: Any = _Bad()
"""What a read returns for a value that failed validation (its error is already recorded)."""
REQUIRED: Any = object()
"""The ``default`` of a read whose key must be present."""


def type_name(value: Any) -> str:
    """``"an integer"`` for ``3``: the TOML kind of a parsed value, for messages."""
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), type(value).__name__)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)  # TOML true is no 1


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_string(value: Any) -> bool:
    return isinstance(value, str)


def _is_boolean(value: Any) -> bool:
    return isinstance(value, bool)


def show(value: Any) -> str:
    """A value as a message quotes it: its repr (cut to 40 characters), or ``a table``."""
    text = repr(value) if not isinstance(value, dict) else "a table"
    return text if len(text) <= 40 else text[:37] + "..."


class Checker:
    """Walks the parsed suite, recording every problem as a :class:`SuiteError`.

    Each read takes the table, the key and ``where``, the path of the table in the parsed
    data (``("scenario", 2, "map")``), which the :class:`Locator` turns into a line. A read
    returns the value, its ``default`` when the key is absent, or :data:`BAD` after recording
    the problem, so one pass reports every problem of a file.

    Examples
    --------
    >>> ck = Checker(Path("s.toml"), "[suite]\\nseed = -1\\n")
    >>> ck.integer({"seed": -1}, "seed", ("suite",), minimum=0) is BAD
    True
    >>> str(ck.errors[0])
    's.toml:2: suite.seed must be an integer >= 0, got -1'
    """

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.loc = Locator(text)
        self.errors: list[SuiteError] = []

    # -- recording ---------------------------------------------------------------------
    def error(self, where: tuple[Any, ...], message: str, line: int | None = None) -> None:
        """Record ``message`` at ``line``, or at the line of ``where``."""
        self.errors.append(SuiteError(self.path, line or self.loc.line(where), message))

    def file_error(self, exc: FormatError, where: tuple[Any, ...]) -> None:
        """A problem inside a referenced map/scen file: name that file and line."""
        used = self.loc.line(where)
        suffix = f" (used by {self.path}:{used})" if used else f" (used by {self.path})"
        self.errors.append(SuiteError(exc.path, exc.line, exc.message + suffix))

    @staticmethod
    def label(where: tuple[Any, ...]) -> str:
        """``scenario.map.width`` for ``("scenario", 3, "map", "width")``."""
        return ".".join(str(p) for p in where if not isinstance(p, int))

    def table_label(self, where: tuple[Any, ...]) -> str:
        """``[scenario.map]`` for ``("scenario", 3, "map")``; ``[[scenario]]`` for a scenario."""
        name = self.label(where)
        return "[[scenario]]" if name == "scenario" else f"[{name}]"

    # -- shapes --------------------------------------------------------------------------
    def table(self, parent: Mapping[str, Any], key: str, where: tuple[Any, ...]) -> Any:
        """``parent[key]`` if it is a table, None if absent, BAD otherwise."""
        if key not in parent:
            return None
        value = parent[key]
        if not isinstance(value, dict):
            self.error(where, f"{self.label(where)} must be a table, got {type_name(value)}")
            return BAD
        return value

    def subtable(
        self,
        parent: Mapping[str, Any],
        key: str,
        where: tuple[Any, ...],
        allowed: tuple[str, ...],
        required: bool = False,
    ) -> Any:
        """The table ``parent[key]`` (``where`` is the parent's path), its keys checked
        against ``allowed``; None if absent and not ``required``, BAD otherwise."""
        table = self.table(parent, key, (*where, key))
        if table is None and required:
            self.missing(where, key)
            return BAD
        if table is not None and table is not BAD:
            self.keys(table, allowed, (*where, key))
        return table

    def keys(
        self, table: Mapping[str, Any], allowed: tuple[str, ...], where: tuple[Any, ...]
    ) -> None:
        """Record each key of ``table`` not in ``allowed``, with the close valid names."""
        for key in table:
            if key in allowed:
                continue
            close = difflib.get_close_matches(key, allowed, n=3, cutoff=0.6)
            hint = (
                f"; did you mean {', '.join(close)}?"
                if close
                else f" (valid: {', '.join(allowed)})"
            )
            self.error((*where, key), f"unknown key {key!r} in {self.table_label(where)}{hint}")

    def missing(self, where: tuple[Any, ...], key: str) -> None:
        """Record that the table at ``where`` lacks the required ``key``."""
        self.error(where, f"missing required key {key!r} in {self.table_label(where)}")

    # -- scalars -------------------------------------------------------------------------
    def _typed(
        self,
        table: Mapping[str, Any],
        key: str,
        where: tuple[Any, ...],
        default: Any,
        accept: Callable[[Any], bool],
        expected: str,
    ) -> tuple[bool, Any]:
        """``(True, table[key])`` when present and ``accept``-ed; else ``(False, default)``
        when absent, or ``(False, BAD)`` with the problem recorded (a missing REQUIRED key,
        a value that is not ``expected``)."""
        if key not in table:
            if default is REQUIRED:
                self.missing(where, key)
                return False, BAD
            return False, default
        value = table[key]
        if not accept(value):
            at = (*where, key)
            self.error(at, f"{self.label(at)} must be {expected}, got {show(value)}")
            return False, BAD
        return True, value

    def integer(
        self,
        table: Mapping[str, Any],
        key: str,
        where: tuple[Any, ...],
        default: Any = REQUIRED,
        minimum: int | None = None,
    ) -> Any:
        """``table[key]`` as an integer (not a boolean), at least ``minimum`` if given."""
        bound = f" >= {minimum}" if minimum is not None else ""
        ok, value = self._typed(table, key, where, default, _is_integer, f"an integer{bound}")
        if ok and minimum is not None and value < minimum:
            at = (*where, key)
            self.error(at, f"{self.label(at)} must be an integer{bound}, got {value}")
            return BAD
        return value

    def number(
        self,
        table: Mapping[str, Any],
        key: str,
        where: tuple[Any, ...],
        default: Any = REQUIRED,
        positive: bool = False,
        fraction: bool = False,
    ) -> Any:
        """``table[key]`` as a float: in ``[0, 1)`` if ``fraction``, finite and > 0 if
        ``positive``."""
        ok, value = self._typed(table, key, where, default, _is_number, "a number")
        if not ok:
            return value
        value = float(value)
        at = (*where, key)
        if fraction and not 0.0 <= value < 1.0:
            self.error(at, f"{self.label(at)} must be in [0, 1), got {value:g}")
            return BAD
        if positive and not (value > 0.0 and math.isfinite(value)):
            self.error(at, f"{self.label(at)} must be a positive number, got {value:g}")
            return BAD
        return value

    def string(
        self,
        table: Mapping[str, Any],
        key: str,
        where: tuple[Any, ...],
        default: Any = REQUIRED,
        choices: tuple[str, ...] | None = None,
    ) -> Any:
        """``table[key]`` as a string, one of ``choices`` if given."""
        ok, value = self._typed(table, key, where, default, _is_string, "a string")
        if ok and choices is not None and value not in choices:
            at = (*where, key)
            close = difflib.get_close_matches(value, choices, n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            options = " | ".join(repr(c) for c in choices)
            self.error(at, f"{self.label(at)} must be {options}, got {value!r}{hint}")
            return BAD
        return value

    def boolean(
        self, table: Mapping[str, Any], key: str, where: tuple[Any, ...], default: bool
    ) -> Any:
        """``table[key]`` as a boolean."""
        return self._typed(table, key, where, default, _is_boolean, "true or false")[1]

    def file(
        self,
        table: Mapping[str, Any],
        key: str,
        where: tuple[Any, ...],
        kind: movingai.Kind | None = None,
    ) -> Any:
        """A path relative to the suite file that must exist, or (with ``kind``) a shipped
        benchmark file ``movingai:NAME``; returns it absolute."""
        text = self.string(table, key, where)
        if text is BAD:
            return BAD
        return self.path_of(text, (*where, key), kind)

    def path_of(
        self,
        text: str,
        at: tuple[Any, ...],
        kind: movingai.Kind | None = None,
        line: int | None = None,
    ) -> Any:
        """The existing file ``text`` names (see :meth:`file`) for the key at ``at``, or BAD
        with the problem recorded at ``line`` (default: the key's line)."""
        if kind is not None and movingai.is_benchmark_name(text):
            try:
                return movingai.resolve(text, kind)
            except movingai.MovingAINameError as exc:
                self.error(at, f"{self.label(at)}: {exc}", line=line)
                return BAD
        path = (self.path.parent / text).absolute()
        if not path.is_file():
            self.error(at, f"{self.label(at)}: file {text!r} not found (looked for {path})", line)
            return BAD
        return path

    def solvers(self, table: Mapping[str, Any], where: tuple[Any, ...], default: Any) -> Any:
        """``table["solvers"]`` as a tuple of :class:`SolverSpec`, each checked against the
        registry and listed once."""
        if "solvers" not in table:
            return default
        value = table["solvers"]
        at = (*where, "solvers")
        if not isinstance(value, list):
            self.error(at, f"{self.label(at)} must be an array of solver specs, got {show(value)}")
            return BAD
        out: list[SolverSpec] = []
        ok = True
        for item in value:
            spec = self._solver(item, at, out)
            if spec is BAD:
                ok = False
            else:
                out.append(spec)
        return tuple(out) if ok else BAD

    def _solver(self, item: Any, at: tuple[Any, ...], seen: list[SolverSpec]) -> Any:
        """One element of a ``solvers`` array, located on its own line where it has one."""
        if isinstance(item, str):
            literal = item
        elif isinstance(item, dict):
            literal = str(item.get("name", ""))
            extra = sorted(set(item) - {"name", "params"})
            if extra:
                self.error(
                    at,
                    f"{self.label(at)}: a solver table has keys name and params, "
                    f"got {', '.join(map(repr, extra))}",
                    line=self.loc.value_line(at, literal) if literal else None,
                )
                return BAD
        else:
            self.error(
                at, f"{self.label(at)}: a solver spec is a string or a table, got {show(item)}"
            )
            return BAD
        line = self.loc.value_line(at, literal) if literal else None
        try:
            spec = parse_spec(item)
        except (UnknownSolverError, SolverError) as exc:
            self.error(at, str(exc), line=line)
            return BAD
        if any(s.label == spec.label for s in seen):
            self.error(at, f"solver {spec.label!r} is listed twice", line=line)
            return BAD
        return spec
