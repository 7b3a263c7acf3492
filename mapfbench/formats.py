"""MovingAI ``.map`` and ``.scen`` files (``docs/formats.md``): read, write, check against a map."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapfbench.errors import FormatError
from mapfbench.footprint import FootprintError, check_fits, grid_bytes
from mapfbench.grid import Grid, Position
from mapfbench.search import four_connected_lengths

__all__ = [
    "BLOCKED_CHARS",
    "PASSABLE_CHARS",
    "ScenEntry",
    "check_scen_against_map",
    "format_map",
    "format_scen",
    "parse_map",
    "parse_scen",
    "read_map",
    "read_scen",
    "scen_entries",
    "write_map",
    "write_scen",
]

PASSABLE_CHARS = frozenset(".GS")
"""Map characters of passable cells (ground, swamp)."""
BLOCKED_CHARS = frozenset("@OTW")
"""Map characters of blocked cells (out of bounds, trees, water)."""

_SCEN_FIELDS = "bucket map width height sx sy gx gy optimal_length"
_PathLike = str | os.PathLike[str]


# -- reading files ---------------------------------------------------------------------
def _read_text(path: _PathLike, kind: str) -> str:
    """The text of a ``kind`` (``map`` / ``scen``) file: UTF-8 without NUL bytes.

    Raises
    ------
    FormatError
        ``path: not a text map file`` (or ``scen``) for anything else, without its content.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        if b"\0" not in data:
            return data.decode("utf-8")
    except UnicodeDecodeError:
        pass
    raise FormatError(os.fspath(path), None, f"not a text {kind} file")


# -- maps --------------------------------------------------------------------------------


def _header_value(path: str, lineno: int, line: str | None, key: str) -> str:
    """Value of a ``key value`` header line, or FormatError."""
    if line is None:
        raise FormatError(path, lineno, f"file ends before the '{key}' header line")
    parts = line.split()
    if len(parts) != 2 or parts[0].lower() != key:
        raise FormatError(path, lineno, f"expected '{key} <value>' header, got {line.strip()!r}")
    return parts[1]


def _positive_int(path: str, lineno: int, key: str, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise FormatError(path, lineno, f"{key} must be a positive integer, got {text!r}") from None
    if value < 1:
        raise FormatError(path, lineno, f"{key} must be a positive integer, got {value}")
    return value


def parse_map(text: str, path: str = "<string>") -> Grid:
    """Parse the text of a MovingAI ``.map`` file.

    Parameters
    ----------
    text : str
        ``type octile``, ``height H``, ``width W`` (either order), ``map``, then H rows of
        W characters. Passable: ``. G S``; blocked: ``@ O T W``. Column x, row y.
    path : str
        Name used in error messages.

    Returns
    -------
    Grid

    Raises
    ------
    FormatError
        ``path:line: message`` for a missing or garbled header, a non-integer size, a map
        larger than this machine's memory (refused before anything of its size is
        allocated, :func:`mapfbench.footprint.check_fits`), a row of the wrong width, an
        unknown character, or too few / too many rows. Trailing blank lines and trailing
        whitespace on a line are ignored.

    Notes
    -----
    What an error may quote: nothing of a file whose first line is not a ``type <word>``
    header, since such a file is not a map at all and may be anything a suite names
    (``/etc/passwd``); once that line is there, a message may quote the offending part of
    a later line (a header value, the ``map`` line, a character), which helps to fix a
    map that is nearly right.
    """
    path = str(path)
    lines = [ln.rstrip() for ln in text.splitlines()]

    def line_at(i: int) -> str | None:
        return lines[i] if i < len(lines) else None

    first_line = line_at(0)
    if first_line is None:
        raise FormatError(path, 1, "file ends before the 'type' header line")
    words = first_line.split()
    if len(words) != 2 or words[0].lower() != "type":
        raise FormatError(path, 1, "not a MovingAI map: line 1 is not a 'type <value>' header")
    sizes: dict[str, int] = {}
    for i in (1, 2):
        line = line_at(i)
        words = line.split() if line else []
        key = words[0].lower() if words else ""
        if key not in ("height", "width") or key in sizes:
            key = "height" if "height" not in sizes else "width"  # name the one still missing
        sizes[key] = _positive_int(path, i + 1, key, _header_value(path, i + 1, line, key))
    height, width = sizes["height"], sizes["width"]
    try:
        check_fits(f"a {height} x {width} map", grid_bytes(height, width))
    except FootprintError as exc:
        raise FormatError(path, 3, str(exc)) from None
    map_line = line_at(3)
    if map_line is None or map_line.strip().lower() != "map":
        got = "end of file" if map_line is None else repr(map_line.strip())
        raise FormatError(path, 4, f"expected the 'map' line, got {got}")

    first = 4  # index of the first map row in `lines`
    rows = lines[first : first + height]
    blocked = np.zeros((height, width), dtype=bool)
    for y, row in enumerate(rows):
        lineno = first + y + 1
        if len(row) != width:
            raise FormatError(
                path, lineno, f"row {y} has {len(row)} cells, expected {width} (width {width})"
            )
        for x, ch in enumerate(row):
            if ch in BLOCKED_CHARS:
                blocked[y, x] = True
            elif ch not in PASSABLE_CHARS:
                raise FormatError(
                    path,
                    lineno,
                    f"unknown map character {ch!r} at column x={x} of row y={y} "
                    "(passable: . G S; blocked: @ O T W)",
                )
    if len(rows) < height:
        raise FormatError(
            path,
            first + len(rows) + 1,
            f"map has {len(rows)} rows, expected {height} (height {height})",
        )
    for i in range(first + height, len(lines)):
        if lines[i]:
            raise FormatError(
                path, i + 1, f"extra line after the {height} map rows (height {height})"
            )
    return Grid(blocked)


def read_map(path: _PathLike) -> Grid:
    """Read a MovingAI ``.map`` file; see :func:`parse_map`.

    Raises
    ------
    FormatError
        Also ``path: not a text map file`` for a file that is not UTF-8 text or holds a NUL
        byte (without its content).
    """
    return parse_map(_read_text(path, "map"), os.fspath(path))


def format_map(grid: Grid) -> str:
    """The MovingAI text of ``grid`` (``.`` free, ``@`` blocked), newline-terminated."""
    chars = np.where(grid.blocked, "@", ".")
    rows = ["".join(r) for r in chars]
    header = ["type octile", f"height {grid.height}", f"width {grid.width}", "map"]
    return "\n".join(header + rows) + "\n"


def write_map(grid: Grid, path: _PathLike) -> None:
    """Write ``grid`` as a MovingAI ``.map`` file."""
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(format_map(grid))


# -- scenarios ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenEntry:
    """One row of a MovingAI ``.scen`` file, with positions as ``(row, col)``.

    ``optimal_length`` is whatever the file says. In MovingAI's own files it is the
    8-connected (octile) length, so it must never be used as the shortest length L of the
    4-connected world; use :func:`mapfbench.search.four_connected_lengths`. Files that
    mapfbench writes hold the 4-connected length.
    """

    bucket: int
    map_name: str
    width: int
    height: int
    start: Position
    """``(row, col)`` = ``(sy, sx)`` of the file."""
    goal: Position
    """``(row, col)`` = ``(gy, gx)`` of the file."""
    optimal_length: float
    line: int
    """1-based line number in the file (for error messages)."""


def _scen_int(path: str, lineno: int, name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise FormatError(path, lineno, f"{name} must be an integer, got {text!r}") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_scen(text: str, path: str = "<string>") -> list[ScenEntry]:
    """Parse the text of a MovingAI ``.scen`` file.

    Parameters
    ----------
    text : str
        ``version 1``, then one tab-separated line per problem:
        ``bucket map width height sx sy gx gy optimal_length`` where ``sx``/``gx`` are
        columns and ``sy``/``gy`` rows. Blank lines are skipped. Lines that do not split
        into 9 fields on tabs are split on any whitespace (hand-written files).
    path : str
        Name used in error messages.

    Returns
    -------
    list of ScenEntry
        In file order; the first k make a k-agent instance.

    Raises
    ------
    FormatError
        ``path:line: message`` for a missing version line, a wrong field count, a
        non-integer bucket, size or coordinate, or a non-numeric length.

    Notes
    -----
    What an error may quote: nothing of a file whose first line is not ``version
    <number>`` (it is not a scen file, and may be anything a suite names); after that
    line, the offending field of a row.
    """
    path = str(path)
    lines = text.splitlines()
    head = lines[0].split() if lines else []
    if not lines:
        raise FormatError(path, 1, "expected 'version 1' header, got an empty file")
    if len(head) != 2 or head[0].lower() != "version" or not _is_number(head[1]):
        raise FormatError(path, 1, "not a MovingAI scen file: line 1 is not a 'version 1' header")

    entries: list[ScenEntry] = []
    for i, raw in enumerate(lines[1:], start=2):
        line = raw.strip("\r\n")
        if not line.strip():
            continue
        fields = line.split("\t")
        if len(fields) != 9:
            fields = line.split()
        if len(fields) != 9:
            raise FormatError(
                path, i, f"expected 9 tab-separated fields ({_SCEN_FIELDS}), found {len(fields)}"
            )
        fields = [f.strip() for f in fields]
        bucket = _scen_int(path, i, "bucket", fields[0])
        width = _scen_int(path, i, "width", fields[2])
        height = _scen_int(path, i, "height", fields[3])
        sx, sy, gx, gy = (
            _scen_int(path, i, name, f)
            for name, f in zip(("sx", "sy", "gx", "gy"), fields[4:8], strict=True)
        )
        try:
            length = float(fields[8])
        except ValueError:
            raise FormatError(
                path, i, f"optimal_length must be a number, got {fields[8]!r}"
            ) from None
        entries.append(ScenEntry(bucket, fields[1], width, height, (sy, sx), (gy, gx), length, i))
    return entries


def read_scen(path: _PathLike) -> list[ScenEntry]:
    """Read a MovingAI ``.scen`` file; see :func:`parse_scen`.

    Raises
    ------
    FormatError
        Also ``path: not a text scen file`` for a file that is not UTF-8 text or holds a
        NUL byte (without its content).
    """
    return parse_scen(_read_text(path, "scen"), os.fspath(path))


def _format_length(value: float) -> str:
    # Integers as "18"; anything else in repr form, which float() reads back exactly.
    if math.isfinite(value) and float(value).is_integer():
        return str(int(value))
    return repr(float(value))


def format_scen(entries: Sequence[ScenEntry]) -> str:
    """The ``.scen`` text of ``entries`` (``version 1`` then one line each).

    ``parse_scen(format_scen(e))`` gives back ``e`` exactly, line numbers included when
    ``e`` came from a file without blank lines.
    """
    out = ["version 1"]
    for e in entries:
        if "\t" in e.map_name or "\n" in e.map_name:
            raise ValueError(f"map name {e.map_name!r} cannot hold a tab or newline")
        (sy, sx), (gy, gx) = e.start, e.goal
        fields = (e.bucket, e.map_name, e.width, e.height, sx, sy, gx, gy)
        out.append("\t".join(str(f) for f in fields) + "\t" + _format_length(e.optimal_length))
    return "\n".join(out) + "\n"


def scen_entries(
    map_name: str,
    grid: Grid,
    starts: np.ndarray,
    goals: np.ndarray,
    bucket_size: int = 4,
) -> list[ScenEntry]:
    """Scen rows for start-goal pairs, with their 4-connected shortest lengths.

    Parameters
    ----------
    map_name : str
        The map column (conventionally the ``.map`` file name).
    grid : Grid
    starts, goals : array_like of int, shape (n, 2)
        Free cells as ``(row, col)``.
    bucket_size : int
        ``bucket = length // bucket_size``, MovingAI's grouping of problems by length.

    Raises
    ------
    ValueError
        If a cell is not free, a goal is unreachable, or ``bucket_size < 1``.
    """
    if bucket_size < 1:
        raise ValueError(f"bucket_size must be positive, got {bucket_size}")
    s = np.asarray(starts, dtype=np.int64).reshape(-1, 2)
    g = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
    for i, (a, b) in enumerate(zip(s, g, strict=False)):
        for name, p in (("start", a), ("goal", b)):
            if not grid.is_free((int(p[0]), int(p[1]))):
                raise ValueError(f"agent {i}: {name} {tuple(int(v) for v in p)} is not free")
    lengths = four_connected_lengths(grid, s, g)
    entries = []
    for i, length in enumerate(lengths.tolist()):
        if length < 0:
            raise ValueError(
                f"agent {i}: goal {tuple(g[i].tolist())} unreachable from {tuple(s[i].tolist())}"
            )
        entries.append(
            ScenEntry(
                bucket=length // bucket_size,
                map_name=map_name,
                width=grid.width,
                height=grid.height,
                start=(int(s[i, 0]), int(s[i, 1])),
                goal=(int(g[i, 0]), int(g[i, 1])),
                optimal_length=float(length),
                line=i + 2,
            )
        )
    return entries


def write_scen(
    path: _PathLike,
    map_name: str,
    grid: Grid,
    starts: np.ndarray,
    goals: np.ndarray,
    bucket_size: int = 4,
) -> list[ScenEntry]:
    """Write start-goal pairs as a MovingAI ``.scen`` file.

    Unlike MovingAI's own files, the ``optimal_length`` column holds the **4-connected**
    shortest length (the L of ``docs/semantics.md``), computed here on ``grid``; MovingAI's
    column is 8-connected (octile) and is never used as L. See :func:`scen_entries` for the
    parameters.

    Returns
    -------
    list of ScenEntry
        The rows written.
    """
    entries = scen_entries(map_name, grid, starts, goals, bucket_size)
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(format_scen(entries))
    return entries


def check_scen_against_map(entries: Sequence[ScenEntry], grid: Grid, path: str) -> None:
    """Check that scen rows fit ``grid``.

    The ``optimal_length`` column is not checked: in MovingAI files it is 8-connected.

    Raises
    ------
    FormatError
        ``path:line: message`` naming the first offending row: a width/height that
        disagrees with the map, a start or goal off the map or inside an obstacle, or a
        goal unreachable from its start.
    """
    path = str(path)
    comp = grid.components
    for e in entries:
        if (e.width, e.height) != (grid.width, grid.height):
            raise FormatError(
                path,
                e.line,
                f"scen says {e.width}x{e.height} (width x height) but the map is "
                f"{grid.width}x{grid.height}",
            )
        for name, (r, c) in (("start", e.start), ("goal", e.goal)):
            xy = f"x={c}, y={r}"
            if not grid.in_bounds((r, c)):
                raise FormatError(
                    path, e.line, f"{name} ({xy}) is off the {grid.width}x{grid.height} map"
                )
            if grid.blocked[r, c]:
                raise FormatError(path, e.line, f"{name} ({xy}) is inside an obstacle")
        if comp[e.start] != comp[e.goal]:
            raise FormatError(
                path,
                e.line,
                f"goal (x={e.goal[1]}, y={e.goal[0]}) is unreachable from start "
                f"(x={e.start[1]}, y={e.start[0]})",
            )
