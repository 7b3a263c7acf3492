"""Tests pinning single-agent A* and random shortest paths on the grid."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapfbench.errors import NoPathError
from mapfbench.grid import Grid, Position
from mapfbench.search import astar, four_connected_lengths, path_cells, random_shortest_path


def _assert_valid_path(
    grid: Grid,
    path: list[Position],
    start: Position,
    goal: Position,
    blocked: np.ndarray | None = None,
) -> None:
    assert path[0] == start and path[-1] == goal
    for (r0, c0), (r1, c1) in itertools.pairwise(path):
        assert abs(r0 - r1) + abs(c0 - c1) == 1
    for p in path:
        assert grid.is_free(p)
        if blocked is not None and p != start:
            assert not blocked[p]


@st.composite
def map_and_pair(draw: st.DrawFn) -> tuple[Grid, Position, Position]:
    """A small random map with two free cells (possibly in different components)."""
    h = draw(st.integers(1, 8))
    w = draw(st.integers(2, 8))
    cells = draw(st.lists(st.booleans(), min_size=h * w, max_size=h * w))
    blocked = np.array(cells, dtype=bool).reshape(h, w)
    free = np.argwhere(~blocked)
    if len(free) < 2:
        blocked[0, 0] = blocked[0, 1] = False
        free = np.argwhere(~blocked)
    i = draw(st.integers(0, len(free) - 1))
    j = draw(st.integers(0, len(free) - 1))
    grid = Grid(blocked)
    return grid, (int(free[i][0]), int(free[i][1])), (int(free[j][0]), int(free[j][1]))


@settings(max_examples=200, deadline=None)
@given(map_and_pair(), st.integers(0, 2**32 - 1))
def test_astar_length_equals_distance_map(case: tuple[Grid, Position, Position], seed: int) -> None:
    grid, start, goal = case
    dist = int(grid.distance_map(goal)[start])
    if dist < 0:
        with pytest.raises(NoPathError):
            astar(grid, start, goal)
        return
    paths = [
        astar(grid, start, goal),
        astar(grid, start, goal, rng=np.random.default_rng(seed)),
        astar(grid, start, goal, heuristic=grid.distance_map(goal)),
    ]
    for path in paths:
        assert len(path) - 1 == dist
        _assert_valid_path(grid, path, start, goal)


@settings(max_examples=150, deadline=None)
@given(map_and_pair(), st.integers(0, 2**32 - 1))
def test_astar_with_blocked_cells_equals_distance_on_reduced_map(
    case: tuple[Grid, Position, Position], seed: int
) -> None:
    grid, start, goal = case
    rng = np.random.default_rng(seed)
    extra = rng.random(grid.shape) < 0.25
    extra[start] = extra[goal] = False
    reduced = Grid(grid.blocked | extra)
    dist = int(reduced.distance_map(goal)[start])
    for blocked in (extra, np.flatnonzero(extra).tolist()):
        if dist < 0:
            with pytest.raises(NoPathError):
                astar(grid, start, goal, blocked=blocked)
            continue
        path = astar(grid, start, goal, blocked=blocked, rng=rng)
        assert len(path) - 1 == dist
        _assert_valid_path(grid, path, start, goal, extra)


def test_blocked_start_is_ignored_and_blocked_goal_has_no_path() -> None:
    grid = Grid(np.zeros((3, 3), dtype=bool))
    mask = np.zeros((3, 3), dtype=bool)
    mask[0, 0] = True  # the start: an agent never blocks itself
    assert len(astar(grid, (0, 0), (2, 2), blocked=mask)) == 5
    mask[2, 2] = True
    with pytest.raises(NoPathError, match="occupied"):
        astar(grid, (0, 0), (2, 2), blocked=mask)
    assert mask[0, 0] and mask[2, 2]  # the caller's mask is left as it was


def test_distance_map_heuristic_prunes_unreachable_start() -> None:
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[:, 1] = True
    grid = Grid(blocked)
    with pytest.raises(NoPathError):
        astar(grid, (0, 0), (0, 2), heuristic=grid.distance_map((0, 2)))


def test_walled_off_goal_raises_no_path() -> None:
    blocked = np.zeros((6, 6), dtype=bool)
    blocked[3:6, 3] = True
    blocked[3, 3:6] = True
    with pytest.raises(NoPathError, match=r"no path from \(0, 0\) to \(5, 5\)"):
        astar(Grid(blocked), (0, 0), (5, 5))


@pytest.mark.parametrize(("start", "goal"), [((0, 1), (2, 2)), ((0, 0), (0, 1)), ((9, 0), (0, 0))])
def test_blocked_or_off_map_endpoint_raises_value_error(start: Position, goal: Position) -> None:
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[0, 1] = True
    with pytest.raises(ValueError, match="not a free cell"):
        astar(Grid(blocked), start, goal)


def test_start_equal_goal_is_a_one_cell_path() -> None:
    assert astar(Grid(np.zeros((2, 2), dtype=bool)), (1, 1), (1, 1)) == [(1, 1)]


def test_random_tie_breaking_varies_across_seeds_and_repeats_per_seed() -> None:
    grid = Grid(np.zeros((8, 8), dtype=bool))
    paths = {tuple(astar(grid, (0, 0), (7, 7), rng=np.random.default_rng(s))) for s in range(20)}
    assert len(paths) > 1
    for path in paths:
        assert len(path) == 15
    same = [astar(grid, (0, 0), (7, 7), rng=np.random.default_rng(5)) for _ in range(3)]
    assert same[0] == same[1] == same[2]
    assert astar(grid, (0, 0), (7, 7)) == astar(grid, (0, 0), (7, 7))


def test_deadline_in_the_past_raises_timeout_on_a_large_map() -> None:
    grid = Grid(np.zeros((300, 300), dtype=bool))
    with pytest.raises(TimeoutError):
        astar(grid, (0, 0), (299, 299), deadline=time.perf_counter() - 1.0)


def test_random_shortest_path_is_always_shortest_and_valid() -> None:
    rng = np.random.default_rng(8)
    blocked = rng.random((20, 20)) < 0.25
    blocked[0, 0] = blocked[19, 19] = False
    grid = Grid(blocked)
    free = grid.free_cells()
    seen = set()
    for k in range(60):
        i, j = rng.choice(len(free), 2, replace=False)
        s, g = (int(free[i][0]), int(free[i][1])), (int(free[j][0]), int(free[j][1]))
        dist = grid.distance_map(g)
        if dist[s] < 0:
            with pytest.raises(NoPathError):
                random_shortest_path(grid, s, g, np.random.default_rng(k))
            continue
        path = random_shortest_path(grid, s, g, np.random.default_rng(k), distance_to_goal=dist)
        assert len(path) - 1 == dist[s]
        _assert_valid_path(grid, path, s, g)
    open_grid = Grid(np.zeros((6, 6), dtype=bool))
    for k in range(20):
        seen.add(tuple(random_shortest_path(open_grid, (0, 0), (5, 5), np.random.default_rng(k))))
    assert len(seen) > 1


def test_path_cells_gives_row_major_ids() -> None:
    grid = Grid(np.zeros((3, 4), dtype=bool))
    ids = path_cells(grid, [(0, 0), (1, 0), (1, 1)])
    assert ids.dtype == np.int64
    assert ids.tolist() == [0, 4, 5]


def test_four_connected_lengths_equal_astar_and_mark_unreachable_pairs() -> None:
    # a wall with one gap at the bottom, and a walled-off cell at (0, 5)
    blocked = np.zeros((4, 6), dtype=bool)
    blocked[:3, 2] = True
    blocked[0, 4] = blocked[1, 5] = True
    grid = Grid(blocked)
    starts = [(0, 0), (3, 5), (0, 5), (2, 3)]
    goals = [(0, 3), (0, 0), (0, 0), (2, 3)]
    lengths = four_connected_lengths(grid, starts, goals)
    assert lengths.dtype == np.int64
    assert lengths.tolist() == [len(astar(grid, (0, 0), (0, 3))) - 1, 8, -1, 0]
    assert lengths[0] == 9  # down to the gap at (3, 2), then up to (0, 3)


def test_four_connected_lengths_beyond_one_chunk_match_pair_by_pair() -> None:
    rng = np.random.default_rng(7)
    grid = Grid(rng.random((12, 12)) < 0.2)
    free = np.argwhere(~grid.blocked)
    pick = rng.integers(len(free), size=(600, 2))  # more pairs than one chunk of 256
    starts, goals = free[pick[:, 0]], free[pick[:, 1]]
    want = [grid.shortest_length(tuple(s), tuple(g)) for s, g in zip(starts, goals, strict=True)]
    assert four_connected_lengths(grid, starts, goals).tolist() == want


def test_four_connected_lengths_need_as_many_starts_as_goals() -> None:
    with pytest.raises(ValueError, match="2 starts but 1 goals"):
        four_connected_lengths(Grid(np.zeros((2, 2), dtype=bool)), [(0, 0), (1, 1)], [(0, 1)])
