"""Small instances for the planners' tests: maps drawn as text, problems, deadlines, costs."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from mapfbench.grid import Grid
from mapfbench.problem import AtGoal, Problem

__all__ = ["grid_of", "problem_of", "soon", "sum_of_costs"]


def grid_of(rows: list[str]) -> Grid:
    """A grid drawn as text: ``@`` is an obstacle, anything else a free cell.

    Examples
    --------
    >>> grid_of([".@", ".."]).free_count
    3
    """
    return Grid(np.array([[ch == "@" for ch in row] for row in rows]))


def problem_of(
    rows: list[str],
    starts: Sequence[tuple[int, int]],
    goals: Sequence[tuple[int, int]],
    at_goal: AtGoal = "stay",
    max_steps: int = 40,
    seed: int = 0,
) -> Problem:
    """A problem on the grid drawn by ``rows`` (agents stay at their goals by default)."""
    return Problem(
        grid_of(rows), np.array(starts), np.array(goals), max_steps, at_goal=at_goal, seed=seed
    )


def sum_of_costs(paths: Sequence[Sequence[object]]) -> int:
    """Sum of the paths' arrival times (steps)."""
    return sum(len(p) - 1 for p in paths)


def soon(seconds: float = 5.0) -> float:
    """A deadline ``seconds`` from now, as the planners take it."""
    return time.perf_counter() + seconds
