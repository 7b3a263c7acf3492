"""Bad command-line values: one clear line and a non-zero exit, before anything runs."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from mapfbench.cli import main

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "scenarios" / "smoke.toml"


def _invoke(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-1", "soon"])
def test_run_refuses_a_time_limit_that_is_not_a_finite_positive_number(tmp_path, value):
    out = tmp_path / "r"
    res = _invoke("run", "--scenario", str(SMOKE), "--out", str(out), "--time-limit", value)
    assert res.exit_code == 2, res.output
    assert "--time-limit" in res.output and "seconds" in res.output
    assert not out.exists()


@pytest.mark.parametrize("same", [("astar", "astar"), ("ecbs:w=1.1", "ecbs:w=1.10")])
def test_run_refuses_a_solver_given_twice(tmp_path, same):
    out = tmp_path / "r"
    args = ["run", "--scenario", str(SMOKE), "--out", str(out)]
    res = _invoke(*args, "--solver", same[0], "--solver", same[1])
    assert res.exit_code == 2, res.output
    assert "given twice" in res.output and not out.exists()


def test_run_refuses_a_negative_seed(tmp_path):
    res = _invoke("run", "--scenario", str(SMOKE), "--out", str(tmp_path / "r"), "--seed", "-1")
    assert res.exit_code == 2, res.output
    assert "--seed" in res.output


def test_run_into_a_directory_that_cannot_be_made_is_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    res = _invoke("run", "--scenario", str(SMOKE), "--out", str(tmp_path / "file" / "r"))
    assert res.exit_code == 2, res.output
    assert "is not a directory" in res.output
    res = _invoke("run", "--scenario", str(SMOKE), "--out", "/proc/mapfbench-nope", "-q")
    assert res.exit_code in (1, 2), res.output
    assert "Traceback" not in res.output and "/proc/mapfbench-nope" in res.output


def test_render_under_a_file_is_refused_before_loading(tmp_path):
    (tmp_path / "file").write_text("")
    res = _invoke(
        "render",
        str(tmp_path),
        "--scenario",
        "x",
        "--solver",
        "y",
        "--out",
        str(tmp_path / "file" / "x.svg"),
    )
    assert res.exit_code == 2, res.output
    assert "is not a directory" in res.output and "Traceback" not in res.output


def test_render_creates_a_missing_directory_then_reads_the_results(tmp_path):
    res = _invoke(
        "render",
        str(tmp_path),
        "--scenario",
        "x",
        "--solver",
        "y",
        "--out",
        str(tmp_path / "nodir" / "x.svg"),
    )
    assert res.exit_code == 1, res.output  # the directory holds no results: one line
    assert "no runs.parquet" in res.output and (tmp_path / "nodir").is_dir()


def test_generate_refuses_a_map_larger_than_memory_with_the_estimate(tmp_path):
    res = _invoke(
        "generate",
        "--family",
        "free",
        "--height",
        "1000000",
        "--width",
        "1000000",
        "--out-dir",
        str(tmp_path),
    )
    assert res.exit_code == 1, res.output
    assert "would need about" in res.output and "GiB" in res.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ""])
def test_generate_writes_nothing_outside_its_directory(tmp_path, name):
    out = tmp_path / "maps"
    res = _invoke("generate", "--family", "free", "--name", name, "--out-dir", str(out))
    assert res.exit_code == 2, res.output
    assert "plain file name" in res.output
    assert list(tmp_path.iterdir()) == []
