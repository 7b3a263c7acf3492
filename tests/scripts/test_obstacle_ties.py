"""scripts/obstacle_ties.py: obstacle trajectories with random tie-breaking."""

from __future__ import annotations

import itertools

import numpy as np

from mapfbench.grid import Grid
from tests.scripts import load_script

ties = load_script("obstacle_ties")


def test_trajectories_are_shortest_paths_that_avoid_the_other_starts() -> None:
    grid = Grid(np.zeros((6, 6), dtype=bool))
    starts = np.array([grid.cell((0, 0)), grid.cell((0, 3))])
    goals = np.array([grid.cell((0, 5)), grid.cell((5, 3))])
    paths = ties.random_trajectories(grid, starts, goals)
    for path, s, g in zip(paths, starts, goals, strict=True):
        cells = [grid.pos(int(c)) for c in path]
        assert path[0] == s and path[-1] == g
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in itertools.pairwise(cells))
    # obstacle 0 must go round obstacle 1's start: two steps longer than the row
    assert len(paths[0]) - 1 == 5 + 2 and grid.cell((0, 3)) not in paths[0].tolist()
    assert len(paths[1]) - 1 == 5


def test_ties_are_broken_differently_across_seeds() -> None:
    grid = Grid(np.zeros((8, 8), dtype=bool))
    shapes = set()
    for offset in range(6):  # the seed is the sum of the starts
        starts = np.array([grid.cell((0, 0)), grid.cell((7, offset + 1))])
        goals = np.array([grid.cell((7, 7)), grid.cell((0, 7))])
        shapes.add(tuple(ties.random_trajectories(grid, starts, goals)[0].tolist()))
    assert len(shapes) > 1
