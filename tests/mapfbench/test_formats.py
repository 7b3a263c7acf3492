"""Tests of the MovingAI .map and .scen readers, writers and checks (docs/formats.md)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from mapfbench.errors import FormatError
from mapfbench.formats import (
    ScenEntry,
    check_scen_against_map,
    format_map,
    format_scen,
    parse_map,
    parse_scen,
    read_map,
    read_scen,
    scen_entries,
    write_map,
    write_scen,
)
from mapfbench.grid import Grid
from mapfbench.search import four_connected_lengths

SMALL_MAP = """type octile
height 3
width 5
map
..@..
.T.GS
OW...
"""


def _map_text(rows: list[str], height: int | None = None, width: int | None = None) -> str:
    h = len(rows) if height is None else height
    w = len(rows[0]) if width is None else width
    return f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n"


def _error(text: str, parser: Callable[[str, str], object] = parse_map) -> FormatError:
    with pytest.raises(FormatError) as info:
        parser(text, "maps/bad.txt")
    return info.value


# -- maps ----------------------------------------------------------------------------------


def test_parse_map_reads_every_character_class_with_x_as_column() -> None:
    grid = parse_map(SMALL_MAP)
    expected = np.array(
        [
            [0, 0, 1, 0, 0],
            [0, 1, 0, 0, 0],
            [1, 1, 0, 0, 0],
        ],
        dtype=bool,
    )
    assert grid.shape == (3, 5)
    np.testing.assert_array_equal(grid.blocked, expected)


def test_parse_map_accepts_width_before_height_and_crlf() -> None:
    text = "type octile\r\nwidth 2\r\nheight 1\r\nmap\r\n.@\r\n"
    np.testing.assert_array_equal(parse_map(text).blocked, [[False, True]])


def test_map_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    grid = Grid(rng.random((7, 11)) < 0.3)
    assert parse_map(format_map(grid)) == grid
    write_map(grid, tmp_path / "r.map")
    assert read_map(tmp_path / "r.map") == grid
    assert (tmp_path / "r.map").read_text() == format_map(grid)


def test_format_map_writes_movingai_header() -> None:
    text = format_map(Grid(np.array([[False, True, False]])))
    assert text == "type octile\nheight 1\nwidth 3\nmap\n.@.\n"


def test_wrong_row_width_names_path_line_and_widths() -> None:
    err = _error(_map_text(["....", "...", "...."], width=4))
    assert str(err).startswith("maps/bad.txt:6: ")
    assert "row 1 has 3 cells, expected 4" in str(err)
    assert (err.path, err.line) == ("maps/bad.txt", 6)


def test_unknown_character_names_it_and_its_column() -> None:
    err = _error(_map_text(["....", "....", "..#."]))
    assert err.line == 7
    assert "'#'" in str(err)
    assert "x=2" in str(err)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("", 1, "type"),
        ("tpye octile\nheight 1\nwidth 1\nmap\n.\n", 1, "type"),
        ("type octile\nheigth 1\nwidth 1\nmap\n.\n", 2, "height"),
        ("type octile\nheight ten\nwidth 1\nmap\n.\n", 2, "positive integer"),
        ("type octile\nheight 1\nwidth 0\nmap\n.\n", 3, "positive integer"),
        ("type octile\nheight 1\nwidth 1\nmop\n.\n", 4, "'map'"),
        ("type octile\nheight 1\nwidth 1\n", 4, "'map'"),
    ],
)
def test_bad_header_names_the_line(text: str, line: int, words: str) -> None:
    err = _error(text)
    assert err.line == line
    assert str(err).startswith(f"maps/bad.txt:{line}: ")
    assert words in str(err)


def test_missing_rows_point_at_first_missing_line() -> None:
    err = _error(_map_text(["...", "..."], height=4))
    assert err.line == 7
    assert "2 rows, expected 4" in str(err)


def test_extra_rows_point_at_first_extra_line() -> None:
    err = _error(_map_text(["...", "...", "..."], height=2))
    assert err.line == 7
    assert "extra line" in str(err)


def test_trailing_blank_lines_are_ignored() -> None:
    assert parse_map(_map_text(["..", ".@"]) + "\n\n").shape == (2, 2)


def test_read_map_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.map"
    path.write_text(_map_text(["..", ".x"]))
    with pytest.raises(FormatError, match=r"broken\.map:6: "):
        read_map(path)


# -- scen ----------------------------------------------------------------------------------


def test_parse_scen_swaps_x_y_into_row_col() -> None:
    text = "version 1\n3\tm.map\t20\t10\t7\t2\t15\t9\t14.5\n"
    (entry,) = parse_scen(text)
    assert entry == ScenEntry(3, "m.map", 20, 10, (2, 7), (9, 15), 14.5, 2)


def test_parse_scen_line_numbers_skip_blank_lines() -> None:
    text = "version 1\n0\ta\t5\t5\t0\t0\t1\t1\t2\n\n0\ta\t5\t5\t1\t1\t2\t2\t2\n"
    assert [e.line for e in parse_scen(text)] == [2, 4]


def test_scen_round_trip_is_exact(tmp_path: Path) -> None:
    entries = [
        ScenEntry(0, "maps/den 101d.map", 30, 20, (1, 2), (3, 4), 3.4142135623730951, 2),
        ScenEntry(4, "maps/den 101d.map", 30, 20, (19, 29), (0, 0), 18.0, 3),
        ScenEntry(7, "x.map", 30, 20, (5, 5), (6, 7), 1e-7 + 2, 4),
    ]
    assert parse_scen(format_scen(entries)) == entries
    path = tmp_path / "r.scen"
    path.write_text(format_scen(entries))
    assert read_scen(path) == entries


def test_write_scen_round_trips_through_read_scen(tmp_path: Path) -> None:
    grid = Grid(np.zeros((6, 9), dtype=bool))
    starts = np.array([[0, 0], [5, 8]])
    goals = np.array([[5, 8], [2, 3]])
    written = write_scen(tmp_path / "a.scen", "a.map", grid, starts, goals)
    assert read_scen(tmp_path / "a.scen") == written
    assert [e.optimal_length for e in written] == [13.0, 8.0]
    assert [e.bucket for e in written] == [3, 2]  # length // 4


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ("0\tm\t5\t5\t0\t0\t1\t1", "9 tab-separated fields"),
        ("0\tm\t5\t5\t0\t0\t1\t1\t2\t9", "found 10"),
        ("0\tm\t5\t5\t0.5\t0\t1\t1\t2", "sx must be an integer"),
        ("0\tm\t5\t5\t0\t0\t1\tq\t2", "gy must be an integer"),
        ("0\tm\tfive\t5\t0\t0\t1\t1\t2", "width must be an integer"),
        ("0\tm\t5\t5\t0\t0\t1\t1\tlong", "optimal_length must be a number"),
    ],
)
def test_bad_scen_rows_name_the_line(body: str, words: str) -> None:
    text = "version 1\n0\tm\t5\t5\t0\t0\t1\t1\t2\n" + body + "\n"
    err = _error(text, parse_scen)
    assert err.line == 3
    assert str(err).startswith("maps/bad.txt:3: ")
    assert words in str(err)


def test_scen_without_version_line_is_rejected() -> None:
    err = _error("0\tm\t5\t5\t0\t0\t1\t1\t2\n", parse_scen)
    assert err.line == 1
    assert "version 1" in str(err)


# -- scen against map ----------------------------------------------------------------------

# 6 rows x 15 columns; a wall in column 7 from row 0 to 4 forces a detour through row 5.
DETOUR_MAP = _map_text(
    [
        ".......@.......",
        ".......@.......",
        ".......@.......",
        ".......@.......",
        ".......@.......",
        "...............",
    ]
)
# start (row 1, col 0), goal (row 4, col 13): dx = 13, dy = 3, octile 10 + 3 sqrt(2) = 14.24
OCTILE_SCEN = "version 1\n3\tdetour.map\t15\t6\t0\t1\t13\t4\t14.24264069\n"


def test_octile_length_column_is_not_used_as_shortest_length(tmp_path: Path) -> None:
    grid = parse_map(DETOUR_MAP)
    entries = parse_scen(OCTILE_SCEN, "detour.scen")
    check_scen_against_map(entries, grid, "detour.scen")  # 14.24 is not an error
    starts = np.array([e.start for e in entries])
    goals = np.array([e.goal for e in entries])
    assert four_connected_lengths(grid, starts, goals).tolist() == [18]
    written = write_scen(tmp_path / "d.scen", "detour.map", grid, starts, goals)
    assert written[0].optimal_length == 18.0
    assert read_scen(tmp_path / "d.scen")[0].optimal_length == 18.0
    assert "\t18\n" in (tmp_path / "d.scen").read_text()


def _check_error(row: str, grid_text: str = DETOUR_MAP) -> FormatError:
    # the first row is fine on both maps, so the error must name line 3
    text = "version 1\n0\tdetour.map\t15\t6\t0\t0\t1\t1\t2\n" + row + "\n"
    entries = parse_scen(text, "d.scen")
    with pytest.raises(FormatError) as info:
        check_scen_against_map(entries, parse_map(grid_text), "d.scen")
    return info.value


def test_check_rejects_start_inside_obstacle() -> None:
    err = _check_error("0\tdetour.map\t15\t6\t7\t2\t0\t0\t1")
    assert (err.line, str(err).startswith("d.scen:3: ")) == (3, True)
    assert "start (x=7, y=2) is inside an obstacle" in str(err)


def test_check_rejects_goal_inside_obstacle() -> None:
    err = _check_error("0\tdetour.map\t15\t6\t0\t0\t7\t0\t1")
    assert err.line == 3
    assert "goal (x=7, y=0)" in str(err)


def test_check_rejects_off_map_coordinates() -> None:
    err = _check_error("0\tdetour.map\t15\t6\t15\t0\t0\t0\t1")
    assert err.line == 3
    assert "off the 15x6 map" in str(err)
    err = _check_error("0\tdetour.map\t15\t6\t0\t0\t0\t-1\t1")
    assert "goal (x=0, y=-1) is off" in str(err)


def test_check_rejects_unreachable_goal() -> None:
    walled = DETOUR_MAP.replace("...............", ".......@.......")
    err = _check_error("0\tdetour.map\t15\t6\t0\t0\t14\t0\t1", walled)
    assert err.line == 3
    assert "unreachable" in str(err)


def test_check_rejects_size_that_disagrees_with_map() -> None:
    err = _check_error("0\tdetour.map\t16\t6\t0\t0\t1\t0\t1")
    assert err.line == 3
    assert "16x6" in str(err)


def test_scen_entries_rejects_unreachable_pairs() -> None:
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[:, 1] = True
    with pytest.raises(ValueError, match="agent 0"):
        scen_entries("m", Grid(blocked), np.array([[0, 0]]), np.array([[0, 2]]))
