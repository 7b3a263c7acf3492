"""The instance as the searches see it: integer cells, moves, distances, and solvability checks."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from functools import cached_property

import numpy as np

from baselines.distances import distance_maps
from mapfbench.grid import Position
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution

__all__ = [
    "Env",
    "check_problem",
    "exhaustive_unsolvable",
    "path_cost",
    "path_ends",
    "to_positions",
    "trimmed_paths",
]


class Env:
    """The static part of one problem, precomputed for the searches.

    Parameters
    ----------
    problem : Problem
        The instance; its grid, starts, goals, ``at_goal`` and ``max_steps`` are used.

    Attributes
    ----------
    cells : int
        Number of grid cells ``N`` (free or not).
    moves : list of list of int
        Successors of each cell: its free neighbours, then the cell itself (wait); made
        on first use (the compiled core reads ``Grid.neighbor_table``).
    dist : numpy.ndarray of int64, shape (n, cells)
        ``dist[i, cell]``: true distance from ``cell`` to agent ``i``'s goal, -1 if none.
    h : list of list of int
        ``dist`` as lists (the Python searches index them), made on first use.
    horizon : int
        ``problem.max_steps``: no path is longer.
    """

    def __init__(self, problem: Problem) -> None:
        grid = problem.grid
        self.problem = problem
        self.n = problem.num_agents
        self.width = grid.width
        self.cells = grid.size
        self.stay = problem.at_goal == "stay"
        self.horizon = int(problem.max_steps)
        w = self.width
        self.starts = [int(r) * w + int(c) for r, c in problem.starts.tolist()]
        self.goals = [int(r) * w + int(c) for r, c in problem.goals.tolist()]
        self.dist = distance_maps(grid, problem.goals)

    @cached_property
    def moves(self) -> list[list[int]]:
        """Each cell's free neighbours, then the cell (the Python searches walk them)."""
        return [[*nb, c] for c, nb in enumerate(self.problem.grid.neighbor_lists)]

    @cached_property
    def h(self) -> list[list[int]]:
        """``dist`` as one list per agent."""
        return [row.tolist() for row in self.dist]

    def pos(self, cell: int) -> Position:
        r, c = divmod(cell, self.width)
        return (r, c)


def path_cost(path: Sequence[int]) -> int:
    """Steps of a path (its arrival time at the goal)."""
    return len(path) - 1


def to_positions(env: Env, paths: Sequence[Sequence[int]]) -> list[list[Position]]:
    """Cell-id paths as lists of ``(row, col)``."""
    if not paths:
        return []
    cells = np.fromiter(itertools.chain.from_iterable(paths), dtype=np.int64)
    rows, cols = np.divmod(cells, env.width)
    pairs = list(zip(rows.tolist(), cols.tolist(), strict=True))
    ends = np.cumsum([len(p) for p in paths]).tolist()
    return [pairs[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def path_ends(visits: np.ndarray) -> np.ndarray:
    """Each agent's path length once cut after its last move (it waits there anyway).

    Parameters
    ----------
    visits : numpy.ndarray of int, shape (T, agents)
        Every agent's cell at each time; -1 once the agent has left (``disappear``).

    Returns
    -------
    numpy.ndarray of int64, shape (agents,)
        The number of cells of each path: 1 + the time of its last move (1 if none).

    Examples
    --------
    >>> path_ends(np.array([[0, 5], [1, 5], [1, 6], [1, -1]])).tolist()
    [2, 3]
    """
    steps = len(visits)
    if steps < 2:
        return np.ones(visits.shape[1], dtype=np.int64)
    moved = (visits[1:] != visits[:-1]) & (visits[1:] >= 0)
    last = steps - 2 - np.argmax(moved[::-1], axis=0)
    return np.where(moved.any(axis=0), last + 2, 1).astype(np.int64)


def trimmed_paths(visits: np.ndarray, width: int) -> list[list[Position]]:
    """One ``(row, col)`` path per agent from its cells at each time, cut by :func:`path_ends`.

    Examples
    --------
    >>> trimmed_paths(np.array([[0, 5], [1, 5], [1, 6], [1, -1]]), width=4)
    [[(0, 0), (0, 1)], [(1, 1), (1, 1), (1, 2)]]
    """
    columns = np.ascontiguousarray(np.asarray(visits).T)
    rows, cols = columns // width, columns % width
    return [
        list(zip(r[:end].tolist(), c[:end].tolist(), strict=True))
        for r, c, end in zip(rows, cols, path_ends(visits).tolist(), strict=True)
    ]


def check_problem(problem: Problem) -> None:
    """Reject instances that no planner can solve, with a message naming the instance.

    Raises
    ------
    ValueError
        If a start or goal is off the map or blocked, or two starts coincide.
    NoSolution
        If some goal is not reachable from its start, two agents share a goal in
        ``stay`` mode, or (tiny instances) an exhaustive search proves it.
    """
    name = problem.name or "instance"
    grid = problem.grid
    starts = [tuple(p) for p in problem.starts.tolist()]
    goals = [tuple(p) for p in problem.goals.tolist()]
    for what, cells in (("start", starts), ("goal", goals)):
        for i, p in enumerate(cells):
            if not grid.is_free((p[0], p[1])):
                raise ValueError(f"{name}: agent {i} {what} {p} is not a free cell")
    seen: dict[tuple[int, ...], int] = {}
    for i, p in enumerate(starts):
        if p in seen:
            raise ValueError(f"{name}: agents {seen[p]} and {i} share the start {p}")
        seen[p] = i
    comp = grid.components
    for i, (s, g) in enumerate(zip(starts, goals, strict=True)):
        if comp[s[0], s[1]] != comp[g[0], g[1]]:
            raise NoSolution(f"{name}: agent {i} cannot reach its goal {g} from {s}")
    if problem.at_goal == "stay":
        seen = {}
        for i, p in enumerate(goals):
            if p in seen:
                raise NoSolution(
                    f"{name}: agents {seen[p]} and {i} share the goal {p}, and agents stay "
                    "at their goals"
                )
            seen[p] = i
    if exhaustive_unsolvable(problem):
        raise NoSolution(
            f"{name}: no joint plan exists (exhaustive search over all configurations)"
        )


def exhaustive_unsolvable(problem: Problem, limit: int = 20_000) -> bool:
    """True if a search of every joint configuration proves the instance unsolvable.

    Only tried when the configurations number at most ``limit`` (tiny instances such as
    a 2x1 corridor with two agents swapping); otherwise returns False without searching.
    Waiting is free, so solvability is reachability of the goal configuration; in
    ``disappear`` mode an agent leaves the configuration on reaching its goal. The time
    limit ``max_steps`` is ignored (this decides plain solvability).
    """
    n = problem.num_agents
    grid = problem.grid
    free = grid.free_count
    if n == 0:
        return False
    states = math.perm(free + (n if problem.at_goal == "disappear" else 0), n)
    if states > limit or 5**n > limit:
        return False
    w = grid.width
    nbrs = grid.neighbor_lists
    stay = problem.at_goal == "stay"
    starts = tuple(int(r) * w + int(c) for r, c in problem.starts.tolist())
    goals = tuple(int(r) * w + int(c) for r, c in problem.goals.tolist())
    gone = -1

    def settle(conf: tuple[int, ...]) -> tuple[int, ...]:
        if stay:
            return conf
        return tuple(gone if c == goals[i] else c for i, c in enumerate(conf))

    first = settle(starts)
    target = goals if stay else tuple(gone for _ in range(n))
    seen = {first}
    frontier = [first]
    while frontier:
        nxt = []
        for conf in frontier:
            if conf == target:
                return False
            options = [[c] if c == gone else [c, *nbrs[c]] for c in conf]
            for move in itertools.product(*options):
                ok = True
                occupied: set[int] = set()
                for c in move:
                    if c == gone:
                        continue
                    if c in occupied:
                        ok = False
                        break
                    occupied.add(c)
                if not ok:
                    continue
                for i in range(n):
                    a, b = conf[i], move[i]
                    if a in (gone, b):
                        continue
                    for j in range(i + 1, n):
                        if conf[j] == b and move[j] == a:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    continue
                state = settle(move)
                if state not in seen:
                    seen.add(state)
                    nxt.append(state)
        frontier = nxt
    return True
