"""scripts/time_budget.py: where a robot's steps go."""

from __future__ import annotations

import numpy as np

from tests.scripts import load_script

budget = load_script("time_budget")

U, D, L, R, W = 0, 1, 2, 3, 4


def test_every_step_is_counted_once_by_kind() -> None:
    # goal two cells east: R closer, L away, R R closer again, a wait, a move rolled back
    chosen = np.array([R, L, R, R, W, U], dtype=np.int8)
    executed = np.array([R, L, R, R], dtype=np.int8)  # trailing idles are not stored
    kinds = budget.step_kinds((5, 0), (5, 2), executed, chosen)
    assert kinds == {"toward": 3, "away": 1, "waited": 1, "rolled_back": 1}
    assert sum(kinds.values()) == len(chosen)


def test_a_move_along_the_goal_row_past_it_is_away() -> None:
    acts = np.array([R, R, R], dtype=np.int8)
    kinds = budget.step_kinds((0, 0), (0, 1), acts, acts)
    assert kinds["toward"] == 1 and kinds["away"] == 2
