"""scripts/stalled_robots.py: what robots that did not arrive did at the end."""

from __future__ import annotations

import numpy as np

from tests.scripts import load_script

stalled_script = load_script("stalled_robots")

U, D, L, R, W = 0, 1, 2, 3, 4


def test_an_up_wait_down_cycle_is_stalled() -> None:
    acts = np.array([R] * 10 + [U, W, D] * 12, dtype=np.int8)
    assert stalled_script.classify((5, 0), acts, acts) == "stalled"


def test_rolled_back_moves_are_pushing() -> None:
    chosen = np.array([R] * 10 + [D, W] * 15, dtype=np.int8)
    executed = np.array([R] * 10, dtype=np.int8)  # trailing idles are not stored
    assert stalled_script.classify((5, 0), executed, chosen) == "pushing"


def test_a_robot_still_on_its_way_is_moving() -> None:
    acts = np.array([R] * 40, dtype=np.int8)
    assert stalled_script.classify((5, 0), acts, acts) == "moving"


def test_distance_left_is_from_where_the_executed_actions_end() -> None:
    acts = np.array([R, R, D, W, W], dtype=np.int8)
    assert stalled_script.distance_left((5, 0), acts, (6, 2)) == 0
    assert stalled_script.distance_left((5, 0), acts, (9, 9)) == 3 + 7
