"""Small instances for the planners' tests: maps drawn as text, problems, deadlines, costs."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from mapfbench.grid import Grid
from mapfbench.problem import AtGoal, Problem

__all__ = ["crossing_problem", "grid_of", "problem_of", "soon", "sum_of_costs"]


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


def crossing_problem(rng: np.random.Generator, at_goal: AtGoal, extra: int = 0) -> Problem | None:
    """Two agents crossing an open room, one west to east, one north to south, down and
    right, at the same distance from the corner (so that shortest paths meet: rectangle
    reasoning's case), and ``extra`` random ones; None if a random obstacle cuts them off."""
    h, w = int(rng.integers(5, 9)), int(rng.integers(5, 9))
    grid = Grid(rng.random((h, w)) < 0.08)
    a = int(rng.integers(0, min(h, w) - 1))
    ends = [
        (a, 0),
        (0, a),
        (int(rng.integers(a, h)), w - 1),
        (h - 1, int(rng.integers(a, w))),
    ]
    free = np.argwhere(grid.components == 0)
    cells = {tuple(int(v) for v in p) for p in free}
    if not all(e in cells for e in ends) or len(set(ends)) < 4:
        return None
    return _with_extra(rng, grid, cells, ends[:2], ends[2:], extra, at_goal)


def _with_extra(
    rng: np.random.Generator,
    grid: Grid,
    cells: set[tuple[int, ...]],
    starts: list[tuple[int, int]],
    goals: list[tuple[int, int]],
    extra: int,
    at_goal: AtGoal,
) -> Problem | None:
    """The problem of ``starts`` -> ``goals`` and ``extra`` agents between random other cells
    of ``cells``; None if too few are left."""
    rest = [p for p in cells if p not in starts and p not in goals]
    if len(rest) < 2 * extra:
        return None
    picked = [rest[i] for i in rng.choice(len(rest), size=2 * extra, replace=False)]
    return Problem(
        grid,
        np.array([*starts, *picked[:extra]]),
        np.array([*goals, *picked[extra:]]),
        max_steps=24,
        at_goal=at_goal,
    )


def head_on_problem(rng: np.random.Generator, at_goal: AtGoal, extra: int = 0) -> Problem | None:
    """Two agents that swap the ends of row 0 of a strip of 2 or 3 rows, whose shortest paths
    keep to that row (pseudo-corridor reasoning's case), and ``extra`` random ones; None if a
    random obstacle cuts them off."""
    h, w = int(rng.integers(2, 4)), int(rng.integers(4, 8))
    blocked = rng.random((h, w)) < 0.1
    blocked[0, :] = False
    grid = Grid(blocked)
    cells = {tuple(int(v) for v in p) for p in np.argwhere(grid.components == 0)}
    return _with_extra(rng, grid, cells, [(0, 0), (0, w - 1)], [(0, w - 1), (0, 0)], extra, at_goal)
