"""scripts/collision_runs.py: runs of repeated blocked moves from the results' action strings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mapfbench.metrics import encode_actions
from tests.scripts import load_script

collision_runs_script = load_script("collision_runs")

U, D, L, R, W = 0, 1, 2, 3, 4


def test_runs_are_consecutive_rolled_back_moves() -> None:
    intended = np.array([R, R, R, R, U, U, W, R], dtype=np.int8)
    executed = np.array([R, W, W, W, U, W, W, R], dtype=np.int8)
    assert collision_runs_script.collision_runs(executed, intended) == [3, 1]


def test_trailing_idles_missing_from_executed_count_as_blocked() -> None:
    # the results drop trailing idle steps: a robot blocked to the end has a short string
    intended = np.array([R, U, U, U], dtype=np.int8)
    executed = np.array([R], dtype=np.int8)
    assert collision_runs_script.collision_runs(executed, intended) == [3]


def _agents(tmp_path: Path, collisions: int) -> Path:
    intended = np.array([R, R, R, R, R, R, W, U], dtype=np.int8)
    executed = np.array([R, W, W, W, W, R, W, U], dtype=np.int8)
    pd.DataFrame(
        {
            "solver": ["s", "s"],
            "scenario": ["a", "b"],
            "actions": [encode_actions(executed), encode_actions(intended)],
            "intended": [encode_actions(intended), encode_actions(intended)],
            "collisions": [collisions, 0],
        }
    ).to_parquet(tmp_path / "agents.parquet")
    return tmp_path


def test_summary_counts_idle_collisions_and_long_runs(tmp_path: Path) -> None:
    table = collision_runs_script.summarize_dir(_agents(tmp_path, 4), long=4)
    rows = {r.scenario: r for r in table.itertuples(index=False)}
    assert set(rows) == {"(all)", "a", "b"}
    a = table[table.scenario == "a"].iloc[0]
    assert a["steps"] == 8
    assert a["idle %"] == 12.5
    assert a["collisions %"] == 50.0
    assert a["in runs >= 4 %"] == 100.0
    whole = table[table.scenario == "(all)"].iloc[0]
    assert whole["steps"] == 16
    assert whole["collisions %"] == 25.0


def test_a_count_that_disagrees_with_the_collisions_column_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="3 in the 'collisions' column"):
        collision_runs_script.summarize_dir(_agents(tmp_path, 3), long=4)
