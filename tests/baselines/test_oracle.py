"""Tests of the planners' test helpers: the simulator check of a plan (`_oracle.execute`)."""

from __future__ import annotations

from tests.baselines._oracle import execute
from tests.baselines.instances import problem_of

POCKET = [".....", "@@.@@"]


def _swap(at_goal: str = "stay"):
    return problem_of(POCKET, [(0, 0), (0, 4)], [(0, 4), (0, 0)], at_goal=at_goal)


def test_execute_accepts_a_plan_that_uses_the_pocket():
    waits = [(0, 0), (0, 0), (0, 0), (0, 1), (0, 2), (0, 3), (0, 4)]
    ducks = [(0, 4), (0, 3), (0, 2), (1, 2), (1, 2), (0, 2), (0, 1), (0, 0)]
    assert execute(_swap(), [waits, ducks]) == (True, "")
    assert execute(_swap("disappear"), [waits, ducks]) == (True, "")


def test_execute_rejects_a_swap_a_jump_and_a_plan_that_stops_short():
    ok, msg = execute(
        _swap(),
        [[(0, 0), (0, 1), (0, 2), (0, 3), (0, 4)], [(0, 4), (0, 3), (0, 2), (0, 1), (0, 0)]],
    )
    assert not ok and msg.startswith("conflict")
    ok, msg = execute(_swap(), [[(0, 0), (0, 2), (0, 4)], [(0, 4), (1, 2)]])
    assert not ok and "off its path" in msg
    ok, msg = execute(_swap(), [[(0, 0), (0, 1)], [(0, 4), (0, 3)]])
    assert (ok, msg) == (False, "not all agents reached their goals")
