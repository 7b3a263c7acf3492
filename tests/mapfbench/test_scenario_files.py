"""Map and scen files a suite names: binary, absurdly large or not maps at all, in one line each."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from mapfbench import formats
from mapfbench import scenario as scn
from mapfbench.errors import FormatError
from mapfbench.scenario import check_suite
from tests.mapfbench.test_scenario import only_error

MAP = "type octile\nheight 4\nwidth 6\nmap\n......\n.@@...\n......\n......\n"
SCEN = "version 1\n0\tm.map\t6\t4\t0\t0\t5\t0\t5\n0\tm.map\t6\t4\t0\t3\t5\t3\t5\n"
SECRET = "AWS_SECRET_ACCESS_KEY=hunter2-do-not-print"


@pytest.fixture(autouse=True)
def fresh_cache():
    scn.clear_cache()
    yield
    scn.clear_cache()


def _suite(tmp_path: Path, map_bytes: bytes, scen_bytes: bytes | None = None) -> Path:
    (tmp_path / "m.map").write_bytes(map_bytes)
    agents = "count = 2"
    if scen_bytes is not None:
        (tmp_path / "s.scen").write_bytes(scen_bytes)
        agents = 'scen = "s.scen"'
    path = tmp_path / "suite.toml"
    body = f"""\
        [suite]
        name = "t"
        solvers = []

        [[scenario]]
        name = "a"
        max_steps = 30
        solvers = ["astar"]
        [scenario.map]
        file = "m.map"
        [scenario.agents]
        {agents}
        """
    path.write_text(textwrap.dedent(body))
    return path


def _one_problem(path: Path) -> str:
    problem = only_error(path)
    assert "\n" not in problem
    return problem


# -- binary files ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "data",
    [bytes(range(256)) * 4, b"type octile\nheight 1\nwidth 1\nmap\n.\x00\n"],
    ids=["bytes", "nul"],
)
def test_a_binary_map_is_not_a_text_map_file(tmp_path, data):
    path = _suite(tmp_path, data)
    assert _one_problem(path) == f"{tmp_path / 'm.map'}: not a text map file (used by {path}:10)"


def test_a_binary_scen_is_not_a_text_scen_file(tmp_path):
    path = _suite(tmp_path, MAP.encode(), b"version 1\n\xff\xfe\x00garbage\n")
    assert _one_problem(path) == f"{tmp_path / 's.scen'}: not a text scen file (used by {path}:12)"


def test_the_readers_refuse_binary_files_directly(tmp_path):
    (tmp_path / "b.map").write_bytes(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "b.scen").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(FormatError, match=r"b\.map: not a text map file$"):
        formats.read_map(tmp_path / "b.map")
    with pytest.raises(FormatError, match=r"b\.scen: not a text scen file$"):
        formats.read_scen(tmp_path / "b.scen")


# -- sizes ---------------------------------------------------------------------------------
def test_a_huge_header_is_refused_with_the_estimate_before_allocating(tmp_path):
    path = _suite(tmp_path, b"type octile\nheight 1000000\nwidth 1000000\nmap\n..........\n")
    problem = _one_problem(path)
    assert problem.startswith(
        f"{tmp_path / 'm.map'}:3: a 1000000 x 1000000 map would need about"
    ), problem
    assert "of memory; this machine has" in problem


# -- never echo a file that is not a map -------------------------------------------------
@pytest.mark.parametrize(
    "text", [SECRET + "\n", SECRET, "type\n" + SECRET, f"type {SECRET} more\n"]
)
def test_a_file_that_is_not_a_map_is_not_quoted(tmp_path, text):
    path = _suite(tmp_path, text.encode())
    problem = _one_problem(path)
    assert "hunter2" not in problem and "AWS" not in problem
    assert problem.startswith(f"{tmp_path / 'm.map'}:1: not a MovingAI map")


@pytest.mark.parametrize("text", [SECRET + "\n", f"version {SECRET}\n", "version\n" + SECRET])
def test_a_file_that_is_not_a_scen_is_not_quoted(tmp_path, text):
    path = _suite(tmp_path, MAP.encode(), text.encode())
    problem = _one_problem(path)
    assert "hunter2" not in problem and "AWS" not in problem
    assert problem.startswith(f"{tmp_path / 's.scen'}:1: not a MovingAI scen file")


def test_a_map_that_looks_like_one_still_quotes_its_lines(tmp_path):
    path = _suite(tmp_path, b"type octile\nheight 1\nwidth 1\nmop\n.\n")
    assert "got 'mop'" in _one_problem(path)


def test_a_valid_map_and_scen_still_read(tmp_path):
    path = _suite(tmp_path, MAP.encode(), SCEN.encode())
    assert check_suite(path) == []
