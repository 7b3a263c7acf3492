"""Reading results directories: what is read, and one clear line for files that are not results."""

from __future__ import annotations

import pandas as pd
import pytest

from mapfbench.results import (
    AGENTS_FILE,
    RUNS_FILE,
    ResultsError,
    done_keys,
    read_metadata,
    read_results,
)


def _write(tmp_path, runs: pd.DataFrame, agents: pd.DataFrame | None = None) -> None:
    runs.to_parquet(tmp_path / RUNS_FILE)
    if agents is not None:
        agents.to_parquet(tmp_path / AGENTS_FILE)


RUNS = pd.DataFrame(
    {"scenario": ["a", "a"], "instance": [1, 0], "solver": ["x", "x"], "status": ["ok", "ok"]}
)
AGENTS = pd.DataFrame({"scenario": ["a"], "instance": [0], "solver": ["x"], "agent": [0]})


def test_runs_are_read_sorted_by_their_key(tmp_path):
    _write(tmp_path, RUNS, AGENTS)
    runs, agents = read_results(tmp_path)
    assert runs["instance"].tolist() == [0, 1] and len(agents) == 1
    assert done_keys(tmp_path) == {("a", 0, "x"), ("a", 1, "x")}


def test_a_truncated_file_is_one_line_naming_it(tmp_path):
    _write(tmp_path, RUNS, AGENTS)
    data = (tmp_path / RUNS_FILE).read_bytes()
    (tmp_path / RUNS_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultsError, match=r"runs\.parquet: not a readable Parquet file") as e:
        read_results(tmp_path)
    assert "\n" not in str(e.value)
    with pytest.raises(ResultsError, match="not a readable Parquet file"):
        read_metadata(tmp_path / RUNS_FILE)


def test_a_file_that_is_not_parquet_is_refused(tmp_path):
    (tmp_path / RUNS_FILE).write_text("scenario,instance\n")
    with pytest.raises(ResultsError, match="not a readable Parquet file"):
        read_results(tmp_path)


@pytest.mark.parametrize("missing", ["scenario", "status"])
def test_a_foreign_schema_names_the_missing_column(tmp_path, missing):
    _write(tmp_path, RUNS.drop(columns=[missing]))
    with pytest.raises(ResultsError, match=f"not mapfbench results \\(no column '{missing}'\\)"):
        read_results(tmp_path)


def test_agents_without_their_key_are_refused(tmp_path):
    _write(tmp_path, RUNS, AGENTS.drop(columns=["agent"]))
    with pytest.raises(ResultsError, match=r"agents\.parquet: not mapfbench results"):
        read_results(tmp_path)


def test_no_results_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no runs\.parquet"):
        read_results(tmp_path)
