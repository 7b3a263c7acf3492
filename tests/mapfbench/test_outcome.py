"""The simulator's record of a finished run, and the one trimming of trailing Idle steps."""

from __future__ import annotations

import numpy as np
import pytest

from mapfbench.actions import IDLE, Action
from mapfbench.outcome import Outcome, trim_idle


def _outcome(
    reached: list[bool], collisions: list[int], executed: list[list[int]], intended: list[list[int]]
) -> Outcome:
    steps = len(executed[0])
    return Outcome(
        steps,
        reached=np.array(reached),
        arrival_step=np.full(len(reached), steps),
        collisions=np.array(collisions),
        failed=np.zeros(len(reached), dtype=bool),
        executed=np.array(executed),
        intended=np.array(intended),
    )


@pytest.mark.parametrize(
    ("actions", "kept"),
    [
        ([Action.RIGHT, IDLE, Action.UP, IDLE, IDLE], [Action.RIGHT, IDLE, Action.UP]),
        ([IDLE, IDLE, Action.LEFT], [IDLE, IDLE, Action.LEFT]),
        ([IDLE, IDLE], []),
        ([], []),
    ],
)
def test_trim_idle_drops_only_the_trailing_idle_steps(actions: list[int], kept: list[int]) -> None:
    got = trim_idle(np.array(actions, dtype=np.int8))
    assert got.tolist() == [int(a) for a in kept]
    assert got.dtype == np.int8


def test_an_outcome_holds_read_only_copies_of_its_arrays() -> None:
    executed = np.array([[3, 4]])
    flags = np.array([True])
    outcome = Outcome(2, flags, np.array([2]), np.array([0]), ~flags, executed, executed)
    executed[0, 0] = IDLE
    assert outcome.executed.tolist() == outcome.intended.tolist() == [[3, 4]]
    assert outcome.executed.dtype == np.int8 and outcome.arrival_step.dtype == np.int64
    assert outcome.reached.dtype == bool and outcome.reached.tolist() == [True]
    with pytest.raises(ValueError, match="read-only"):
        outcome.executed[0, 0] = 0
    assert outcome.num_agents == 1


def test_an_outcome_refuses_arrays_that_do_not_fit_its_agents_and_steps() -> None:
    with pytest.raises(ValueError, match=r"intended has shape \(1, 1\), expected \(1, 2\)"):
        _outcome([True], [0], [[3, 4]], intended=[[3]])
    with pytest.raises(ValueError, match=r"collisions has shape \(2,\), expected \(1,\)"):
        _outcome([True], [0, 0], [[3]], [[3]])
